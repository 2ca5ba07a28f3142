"""The deployment, checked offline: the Kubernetes manifests built with `kubectl kustomize` and
validated against the Kubernetes schemas (`kubernetes-validate --strict`), the Dockerfile
linted (hadolint), the compose file checked against the compose schema, and every command
line in them parsed by doomfleet's own parser, so a flag that does not exist fails here, not in
a cluster."""
import json
import os
import re
import shutil
import subprocess
import sys

import pytest
import yaml

from doomfleet.cli import build_parser
from learner.catalogue import catalogue

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
DEPLOY = os.path.join(ROOT, "deploy")
OVERLAYS = ["base", "overlays/dev", "overlays/prod", "overlays/gpu", "overlays/group"]
BIN = os.path.dirname(sys.executable)


def tool(name: str, also: str = BIN, how: str = "kubectl from the machine, the rest with .[test]") -> str:
    """The path of a command on PATH or in the folder `also`; in CI its absence fails the test."""
    path = shutil.which(name) or shutil.which(name, path=also)
    if path is None:
        if os.environ.get("CI"):
            pytest.fail(f"{name} is not installed (CI installs it: {how})")
        pytest.skip(f"{name} is not installed ({how})")
    return path


def run(*cmd) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT)


@pytest.fixture(scope="module", params=OVERLAYS)
def built(request):
    r = run(tool("kubectl"), "kustomize", os.path.join(DEPLOY, "k8s", request.param))
    assert r.returncode == 0, r.stderr
    return request.param, r.stdout, [d for d in yaml.safe_load_all(r.stdout) if d]


def of_kind(docs, kind, name=None):
    found = [d for d in docs if d["kind"] == kind and (name is None or d["metadata"]["name"] == name)]
    assert found, f"no {kind} {name or ''}"
    return found[0] if name else found


def parses(args: list) -> None:
    """doomfleet's parser takes the command line (exits 2 on an unknown flag)."""
    build_parser().parse_args(args)


def test_manifests_are_valid_kubernetes(built, tmp_path):
    name, text, _ = built
    path = tmp_path / "all.yaml"
    path.write_text(text)
    r = run(tool("kubernetes-validate"), "--strict", str(path))
    assert r.returncode == 0 and "ERROR" not in r.stdout + r.stderr, r.stdout + r.stderr


POD_INDEX = "metadata.labels['apps.kubernetes.io/pod-index']"


def args_of(c: dict, pod_index: int = 1) -> list:
    """A container's arguments as the kubelet passes them: $(NAME) replaced by its env value
    (one from the pod's index: that of the pod given)."""
    env = {e["name"]: e["value"] if "value" in e else str(pod_index) for e in c.get("env", [])
           if "value" in e or e["valueFrom"].get("fieldRef", {}).get("fieldPath") == POD_INDEX}
    return [re.sub(r"\$\((\w+)\)", lambda m: env[m[1]], a) for a in c["args"]]


def pods(docs):
    """(kind, pod spec) of every workload."""
    return [(d["kind"], d["spec"]["template"]["spec"]) for d in docs if d["kind"] in ("StatefulSet", "Deployment", "Job")]


def test_the_learner_survives_rescheduling_and_actors_find_it(built):
    name, _, docs = built
    learner = of_kind(docs, "StatefulSet", "doomfleet-learner")
    spec, pod = learner["spec"], learner["spec"]["template"]["spec"]
    assert spec["replicas"] == (2 if name == "overlays/group" else 1)
    headless = of_kind(docs, "Service", spec["serviceName"])
    assert headless["spec"]["clusterIP"] == "None"
    assert [t["metadata"]["name"] for t in spec["volumeClaimTemplates"]] == ["runs"]
    (c,) = pod["containers"]
    args = args_of(c)
    parses(args)
    assert "--run-dir=/runs/main" in args and {"mountPath": "/runs", "name": "runs"} in c["volumeMounts"]
    assert "--dqn.replay_snapshot=true" in args  # rescheduled, it resumes with its replay memory
    assert pod["terminationGracePeriodSeconds"] >= 120  # longer than a final checkpoint
    assert c["readinessProbe"]["httpGet"]["path"] == "/readyz" and c["livenessProbe"]["httpGet"]["path"] == "/healthz"
    # a slow resume (a large replay snapshot) is the startup probe's to wait for, not a fixed delay
    assert c["startupProbe"]["periodSeconds"] * c["startupProbe"]["failureThreshold"] >= 300
    assert "initialDelaySeconds" not in c["livenessProbe"]
    assert "--service.metrics_port=9100" in args
    assert of_kind(docs, "PodDisruptionBudget", "doomfleet-learner")["spec"]["minAvailable"] == spec["replicas"]
    if name in ("overlays/prod", "overlays/gpu", "overlays/group"):  # scheduled first, preempting nothing
        priority = of_kind(docs, "PriorityClass", "doomfleet-learner")
        assert pod["priorityClassName"] == priority["metadata"]["name"] and priority["preemptionPolicy"] == "Never"
    else:  # a cluster-wide object: not in every overlay, where deleting one would take prod's
        assert "priorityClassName" not in pod and not [d for d in docs if d["kind"] == "PriorityClass"]
    actor = of_kind(docs, "Job", "doomfleet-actor")
    (a,) = actor["spec"]["template"]["spec"]["containers"]
    parses(args_of(a))
    learner_at = "doomfleet-learner-0.doomfleet-learner" if name == "overlays/group" else headless["metadata"]["name"]
    assert f"--learner=tcp://{learner_at}:5555" in args_of(a)  # a group's actors are given rank 0, which places them
    # its probes ask the port its supervisor serves, on an address the kubelet reaches
    port = {p["name"]: p["containerPort"] for p in a["ports"]}["health"]
    assert {f"--health-port={port}", "--health-host=0.0.0.0"} <= set(args_of(a))
    assert a["readinessProbe"]["httpGet"] == {"path": "/readyz", "port": "health"}
    assert a["livenessProbe"]["httpGet"] == {"path": "/healthz", "port": "health"}
    assert not [d for d in docs if d["kind"] == "PersistentVolumeClaim"]  # no claim a provisioner cannot give


def test_a_finished_run_stays_finished(built):
    """At its budget the learner stays up serving its final weights (a StatefulSet would start a
    learner that exited again, and each one would write a checkpoint more); actors are a Job,
    whose pods exit 0 when told the run is over, and restart only after a failure."""
    _, _, docs = built
    (c,) = of_kind(docs, "StatefulSet", "doomfleet-learner")["spec"]["template"]["spec"]["containers"]
    assert "--run.when_done=serve" in args_of(c)
    job = of_kind(docs, "Job", "doomfleet-actor")["spec"]
    assert job["template"]["spec"]["restartPolicy"] == "OnFailure" and "completions" not in job
    assert not [d for d in docs if d["kind"] == "Deployment"]


def test_keys_are_secrets_mounted_as_folders_and_pods_are_hardened(built):
    _, _, docs = built
    for kind, pod in pods(docs):
        volumes = {v["name"]: v for v in pod["volumes"]}
        sc = pod["securityContext"]
        assert sc["runAsNonRoot"] and sc["seccompProfile"] == {"type": "RuntimeDefault"}  # Pod Security "restricted"
        assert pod["automountServiceAccountToken"] is False
        for c in pod["containers"]:
            csc = c["securityContext"]
            assert csc["readOnlyRootFilesystem"] and csc["allowPrivilegeEscalation"] is False
            assert csc["capabilities"]["drop"] == ["ALL"]
            assert c["imagePullPolicy"] == "IfNotPresent"  # an image loaded onto the node is used as it is
            for m in c["volumeMounts"]:
                assert "subPath" not in m, "a subPath mount never sees a rotated Secret"
                if m["mountPath"].startswith("/keys"):
                    secret = volumes[m["name"]]["secret"]
                    assert m["readOnly"] and secret["defaultMode"] & 0o007 == 0, "keys readable by others"
                    # root owns a Secret's files, the pod's fsGroup is their group: the user reads them by it
                    assert secret["defaultMode"] & 0o040 and sc["fsGroup"] == sc["runAsGroup"]
                    assert "items" not in secret, "a Secret's key that no list names is never mounted"
                if m["mountPath"] == "/dev/shm":
                    assert volumes[m["name"]]["emptyDir"]["medium"] == "Memory"
            if c["args"][0] in ("learner", "actor"):  # ViZDoom needs a writable working directory
                assert "/home/doomfleet/work" in [m["mountPath"] for m in c["volumeMounts"]]


def test_the_common_labels_reach_the_pods(built):
    _, _, docs = built
    for d in docs:
        if d["kind"] in ("StatefulSet", "Job"):
            labels = d["spec"]["template"]["metadata"]["labels"]
            assert labels["app.kubernetes.io/part-of"] == "doomfleet" and "app.kubernetes.io/component" in labels


def test_only_actors_and_clients_reach_the_learner_each_on_its_ports(built):
    name, _, docs = built
    policy = of_kind(docs, "NetworkPolicy", "doomfleet-learner")
    assert policy["spec"]["podSelector"]["matchLabels"] == {"app.kubernetes.io/component": "learner"}
    rules = {str(p.get("podSelector", p.get("namespaceSelector"))["matchLabels"]):
             sorted(q["port"] for q in r["ports"]) if "ports" in r else "every port"
             for r in policy["spec"]["ingress"] for p in r["from"]}
    expected = {str({"app.kubernetes.io/component": "actor"}): [5555, 5556, 5557],
                str({"doomfleet/client": "true"}): [5555, 5558],
                str({"kubernetes.io/metadata.name": "monitoring"}): [9100]}
    if name == "overlays/group":  # the ranks reach each other (gloo picks its ports)
        expected[str({"app.kubernetes.io/component": "learner"})] = "every port"
    assert rules == expected


def test_overlays_differ_where_they_say(built):
    name, _, docs = built
    actors = of_kind(docs, "Job", "doomfleet-actor")["spec"]["parallelism"]
    pod = of_kind(docs, "StatefulSet", "doomfleet-learner")["spec"]["template"]["spec"]
    (c,) = pod["containers"]
    learner_args = args_of(c)
    config = next(a for a in learner_args if a.startswith("--config=")).split("=", 1)[1]
    assert os.path.isfile(config.replace("/opt/doomfleet", ROOT))
    images = [c["image"] for _, p in pods(docs) for c in p["containers"]]
    assert all(":" in i and not i.endswith(":latest") for i in images), images
    version = re.search(r'^version = "([^"]+)"', open(os.path.join(ROOT, "pyproject.toml")).read(), re.M)[1]
    assert all(i.endswith(f":{version}") for i in images), f"images of another version than {version}: {images}"
    if name == "overlays/dev":
        assert actors == 1 and config.endswith("/configs/basic.toml")
    if name == "overlays/prod":
        assert actors == 32 and "--run.torch_threads=4" in learner_args
        monitor = of_kind(docs, "ServiceMonitor", "doomfleet-learner")
        assert monitor["spec"]["endpoints"][0]["port"] == "metrics"
        assert monitor["metadata"]["labels"]["release"] == "kube-prometheus-stack"  # what its Prometheus selects
    if name == "overlays/gpu":  # prod's run with its learner on a GPU node, in the CUDA image
        assert actors == 60 and c["resources"]["limits"]["nvidia.com/gpu"] == 1
        assert "--run.device=cuda" in learner_args and config.endswith("/configs/deathmatch_gpu.toml")
        assert c["image"].split("/")[-1].startswith("doomfleet-cuda:")
        assert {"key": "nvidia.com/gpu", "operator": "Exists", "effect": "NoSchedule"} in pod["tolerations"]
        (a,) = of_kind(docs, "Job", "doomfleet-actor")["spec"]["template"]["spec"]["containers"]
        assert "cuda" not in a["image"] and "nvidia.com/gpu" not in str(a["resources"])  # actors stay on CPUs
    if name == "overlays/group":  # prod's run with 2 learners that take every update together
        spec = of_kind(docs, "StatefulSet", "doomfleet-learner")["spec"]
        assert spec["podManagementPolicy"] == "Parallel"  # rank 1 need not wait for rank 0 to be ready
        assert of_kind(docs, "Service", "doomfleet-learner")["spec"]["publishNotReadyAddresses"]  # nor to be named
        for rank in (0, 1):
            args = args_of(c, pod_index=rank)
            parses(args)
            assert {"--group.learners=2", f"--group.rank={rank}", "--group.port_stride=0",
                    "--group.rendezvous=tcp://doomfleet-learner-0.doomfleet-learner:29500",
                    "--group.addresses=tcp://doomfleet-learner-{rank}.doomfleet-learner:{port}"} <= set(args)
        assert {"name": "rendezvous", "containerPort": 29500} in c["ports"]
        assert actors == 32 and config.endswith("/configs/deathmatch.toml")
    namespaces = {"overlays/dev": "doomfleet-dev", "overlays/prod": "doomfleet", "overlays/gpu": "doomfleet",
                  "overlays/group": "doomfleet"}
    cluster_wide = ("Namespace", "PriorityClass")
    assert all(d["metadata"].get("namespace", "") == namespaces.get(name, "") for d in docs if d["kind"] not in cluster_wide)


def checkov(path: str, framework: str) -> dict:
    """checkov's results for one file, offline (--skip-download: no guidelines fetched)."""
    exe = tool("checkov", os.path.join(ROOT, ".venv-checkov", "bin"), ".ci/run makes .venv-checkov with it")
    r = subprocess.run([exe, "-f", path, "--framework", framework, "--skip-download", "-o", "json"],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    out = json.loads(r.stdout)
    return (out[0] if isinstance(out, list) else out)["results"]


def no_failed_check_and_every_skip_says_why(results: dict) -> None:
    failed = [(c["check_id"], c["check_name"], c["resource"]) for c in results["failed_checks"]]
    assert not failed, failed
    unexplained = [c["check_id"] for c in results["skipped_checks"] if len(c["check_result"].get("suppress_comment") or "") < 20]
    assert not unexplained, f"skipped without a reason: {unexplained}"
    assert not results["parsing_errors"], results["parsing_errors"]


@pytest.mark.parametrize("overlay", OVERLAYS[1:])
def test_checkov_finds_nothing_in_what_each_overlay_applies(overlay, tmp_path):
    r = run(tool("kubectl"), "kustomize", os.path.join(DEPLOY, "k8s", overlay))
    assert r.returncode == 0, r.stderr
    path = tmp_path / "all.yaml"
    path.write_text(r.stdout)
    no_failed_check_and_every_skip_says_why(checkov(str(path), "kubernetes"))


def test_checkov_finds_nothing_in_the_dockerfile():
    no_failed_check_and_every_skip_says_why(checkov(os.path.join(DEPLOY, "Dockerfile"), "dockerfile"))


def test_the_servicemonitor_fits_its_crd_schema():
    """kubernetes-validate knows no custom resources: the ServiceMonitor is checked against the
    CRD's schema for the fields it uses (servicemonitor.schema.json), as the API server would."""
    import jsonschema

    r = run(tool("kubectl"), "kustomize", os.path.join(DEPLOY, "k8s", "overlays", "prod"))
    monitor = of_kind([d for d in yaml.safe_load_all(r.stdout) if d], "ServiceMonitor", "doomfleet-learner")
    schema = json.load(open(os.path.join(os.path.dirname(__file__), "servicemonitor.schema.json")))
    jsonschema.validate(monitor, schema)
    with pytest.raises(jsonschema.ValidationError):  # a field in the wrong place does not pass
        jsonschema.validate({**monitor, "spec": {**monitor["spec"], "port": "metrics"}}, schema)


def test_the_dockerfile_passes_hadolint():
    r = run(tool("hadolint"), os.path.join(DEPLOY, "Dockerfile"))
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_compose_file_fits_the_compose_schema_and_its_commands_parse():
    path = os.path.join(DEPLOY, "compose.yaml")
    r = run(tool("check-jsonschema"), "--builtin-schema", "vendor.compose-spec", path)
    assert r.returncode == 0, r.stdout + r.stderr
    services = yaml.safe_load(open(path))["services"]
    assert {"learner", "actor", "serve", "tensorboard"} <= set(services)
    for name, s in services.items():
        if "entrypoint" not in s:  # doomfleet's own commands
            parses(s["command"])
    assert "--run-dir" in services["learner"]["command"]
    learner = services["learner"]["command"]
    assert learner[learner.index("--dqn.replay_snapshot") + 1] == "true"  # a restarted learner keeps its replay
    # a finished run stays finished: learner and actors exit 0 at the end and restart only on failure
    assert services["learner"]["restart"] == services["actor"]["restart"] == "on-failure"
    assert services["learner"]["healthcheck"]["test"][1] == "python3"  # the image has no `python` (test_image runs it)
    assert "name" not in yaml.safe_load(open(path)), "docker-compose 1.29 rejects a top-level name:"


def test_docker_compose_1_29_reads_the_compose_file(tmp_path):
    """Debian's docker-compose (1.29) parses the file as it stands (it needs no daemon for that)."""
    r = subprocess.run([tool("docker-compose"), "-p", "doomfleet", "-f", os.path.join(DEPLOY, "compose.yaml"), "config", "-q"],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.parametrize("unit", ["doomfleet-learner.service", "doomfleet-actor.service"])
def test_the_systemd_units_commands_parse_and_a_finished_run_stays_stopped(unit):
    lines = dict(line.split("=", 1) for line in open(os.path.join(DEPLOY, unit)).read().splitlines()
                 if "=" in line and not line.startswith("#"))
    argv = lines["ExecStart"].split()
    assert argv[0].endswith("/doomfleet")
    env = {"${LEARNER}": "tcp://learner:5555", "${WORKERS}": "4", "${KEYS}": "/srv/doomfleet/keys/actor1"}
    parses([env.get(a, a) for a in argv[1:]])
    assert lines["Restart"] == "on-failure"  # exit 0 (the run is over) is not restarted
    if unit == "doomfleet-actor.service":  # the stop reaches the supervisor, which stops its workers
        assert lines["KillMode"] == "mixed"


def validated_like_the_overlays(folder: str, tmp_path) -> list:
    """deploy/k8s/FOLDER built with kustomize, schema-valid (kubernetes-validate --strict) and
    checkov-clean (every skip with its reason); its documents."""
    r = run(tool("kubectl"), "kustomize", os.path.join(DEPLOY, "k8s", folder))
    assert r.returncode == 0, r.stderr
    path = tmp_path / "all.yaml"
    path.write_text(r.stdout)
    v = run(tool("kubernetes-validate"), "--strict", str(path))
    assert v.returncode == 0 and "ERROR" not in v.stdout + v.stderr, v.stdout + v.stderr
    no_failed_check_and_every_skip_says_why(checkov(str(path), "kubernetes"))
    return [d for d in yaml.safe_load_all(r.stdout) if d]


def test_the_study_runs_indexed_workers_against_its_database_validated_like_the_overlays(tmp_path):
    """deploy/k8s/study: N `doomfleet study` workers as an Indexed Job against a PostgreSQL
    StatefulSet, schema-valid, checkov-clean, its command and study file doomfleet's own (the
    study file the one in studies/, with the preset where the image keeps it)."""
    from doomfleet.study.spec import parse, read

    docs = validated_like_the_overlays("study", tmp_path)
    job, db = of_kind(docs, "Job", "doomfleet-study-worker"), of_kind(docs, "StatefulSet", "doomfleet-study-db")
    assert job["spec"]["completionMode"] == "Indexed" and job["spec"]["parallelism"] == job["spec"]["completions"] > 1
    c = job["spec"]["template"]["spec"]["containers"][0]
    parses(c["args"])
    service = of_kind(docs, "Service", "doomfleet-study-db")
    port = service["spec"]["ports"][0]["port"]
    # the URL (and its password) a Secret's file, read by --storage-file; the database's password the same Secret's
    mounts = {m["name"]: m["mountPath"] for m in c["volumeMounts"]}
    secret = next(v for v in job["spec"]["template"]["spec"]["volumes"] if v["name"] == "secret")["secret"]
    assert f"--storage-file={mounts['secret']}/{secret['items'][0]['path']}" in c["args"]
    assert secret["secretName"] == "doomfleet-study-db" and secret["items"][0]["key"] == "url" and "env" not in c
    db_pod = db["spec"]["template"]["spec"]
    pg = {e["name"]: e.get("value") for e in db_pod["containers"][0]["env"]}
    assert (pg["POSTGRES_USER"], pg["POSTGRES_DB"]) == ("doomfleet", "studies")
    db_secret = next(v for v in db_pod["volumes"] if v["name"] == "secret")["secret"]
    assert db_secret["secretName"] == "doomfleet-study-db" and pg["POSTGRES_PASSWORD_FILE"].endswith("/password")
    assert db["spec"]["volumeClaimTemplates"][0]["metadata"]["name"] == "data"
    # the worker reaches the database, and nothing else but DNS
    worker_policy = of_kind(docs, "NetworkPolicy", "doomfleet-study-worker")
    assert worker_policy["spec"]["egress"][0]["ports"] == [{"port": port, "protocol": "TCP"}]
    study = of_kind(docs, "ConfigMap")[0]["data"]["study.toml"]
    assert c["args"][1] == f"{mounts['study']}/study.toml"
    spec = parse(study.replace("/opt/doomfleet/configs/", os.path.join(ROOT, "configs") + "/"), "basic_dqn")
    shipped = read(os.path.join(ROOT, "studies", "basic_dqn.toml"))
    assert spec.space == shipped.space and spec.trials == shipped.trials and spec.objective == shipped.objective
    assert os.path.samefile(spec.preset, shipped.preset)


def test_the_autoscaled_actors_are_prods_in_a_deployment_scaled_on_their_credit_wait(tmp_path):
    """overlays/autoscale: prod's run with its actors' Job replaced by a Deployment of the same pod
    (but for a Deployment's restart policy and --when-done=wait), a HorizontalPodAutoscaler on
    the actors' unblocked share, and what Prometheus needs to read it from each actor's
    /metrics: validated as the overlays are (schemas, the ServiceMonitor's CRD, checkov)."""
    import jsonschema

    docs = validated_like_the_overlays("overlays/autoscale", tmp_path)
    prod = [d for d in yaml.safe_load_all(run(tool("kubectl"), "kustomize",
                                               os.path.join(DEPLOY, "k8s", "overlays", "prod")).stdout) if d]
    assert not [d for d in docs if d["kind"] == "Job"]
    deployment, job = of_kind(docs, "Deployment", "doomfleet-actor"), of_kind(prod, "Job", "doomfleet-actor")
    assert "replicas" not in deployment["spec"]  # the autoscaler's to set
    pod, job_pod = deployment["spec"]["template"], job["spec"]["template"]
    assert deployment["spec"]["selector"]["matchLabels"].items() <= pod["metadata"]["labels"].items()
    c = pod["spec"]["containers"][0]
    assert "--when-done=wait" in c["args"]
    parses(c["args"])
    same = {**pod, "spec": {**pod["spec"], "containers": [{**c, "args": [a for a in c["args"] if a != "--when-done=wait"]}]}}
    assert same == {**job_pod, "spec": {k: v for k, v in job_pod["spec"].items() if k != "restartPolicy"}}
    hpa = of_kind(docs, "HorizontalPodAutoscaler", "doomfleet-actor")
    assert hpa["spec"]["scaleTargetRef"] == {"apiVersion": "apps/v1", "kind": "Deployment", "name": "doomfleet-actor"}
    assert hpa["spec"]["metrics"][0]["pods"]["metric"]["name"] == "doomfleet_actor_unblocked_ratio"
    # the figure it is made from is one an actor serves, on the port the ServiceMonitor scrapes
    assert "doomfleet_actor_credit_wait_seconds_by_worker" in {m.prometheus for m in catalogue().family("actor")}
    health = f"--health-port={c['ports'][0]['containerPort']}"
    assert health in c["args"] and c["ports"][0]["name"] == "health"
    service, monitor = of_kind(docs, "Service", "doomfleet-actor"), of_kind(docs, "ServiceMonitor", "doomfleet-actor")
    assert service["spec"]["selector"].items() <= pod["metadata"]["labels"].items()
    assert service["spec"]["ports"][0]["targetPort"] == "health" and monitor["spec"]["endpoints"][0]["port"] == "health"
    assert monitor["spec"]["selector"]["matchLabels"].items() <= service["metadata"]["labels"].items()
    jsonschema.validate(monitor, json.load(open(os.path.join(os.path.dirname(__file__), "servicemonitor.schema.json"))))
    opened = of_kind(docs, "NetworkPolicy", "doomfleet-actor-metrics")["spec"]["ingress"][0]
    assert opened["ports"] == [{"port": 9101, "protocol": "TCP"}]
    assert opened["from"][0]["namespaceSelector"]["matchLabels"] == {"kubernetes.io/metadata.name": "monitoring"}

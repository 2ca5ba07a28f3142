"""The deployment, checked offline: the Kubernetes manifests built with `kubectl kustomize` and
validated against the Kubernetes schemas (`kubernetes-validate --strict`), the Dockerfile
linted (hadolint), the compose file checked against the compose schema, and every command
line in them parsed by doomfleet's own parser, so a flag that does not exist fails here, not in
a cluster."""
import os
import shutil
import subprocess
import sys

import pytest
import yaml

from doomfleet.cli import build_parser

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
DEPLOY = os.path.join(ROOT, "deploy")
OVERLAYS = ["base", "overlays/dev", "overlays/prod", "overlays/gpu"]
BIN = os.path.dirname(sys.executable)


def tool(name: str) -> str:
    path = shutil.which(name) or shutil.which(name, path=BIN)
    if path is None:
        if os.environ.get("CI"):
            pytest.fail(f"{name} is not installed (CI installs it: kubectl from the machine, the rest with .[test])")
        pytest.skip(f"{name} is not installed")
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


def test_the_learner_survives_rescheduling_and_actors_find_it(built):
    _, _, docs = built
    learner = of_kind(docs, "StatefulSet", "doomfleet-learner")
    spec, pod = learner["spec"], learner["spec"]["template"]["spec"]
    assert spec["replicas"] == 1
    headless = of_kind(docs, "Service", spec["serviceName"])
    assert headless["spec"]["clusterIP"] == "None"
    assert [t["metadata"]["name"] for t in spec["volumeClaimTemplates"]] == ["runs"]
    (c,) = pod["containers"]
    parses(c["args"])
    assert "--run-dir=/runs/main" in c["args"] and {"mountPath": "/runs", "name": "runs"} in c["volumeMounts"]
    assert pod["terminationGracePeriodSeconds"] >= 120  # longer than a final checkpoint
    assert c["readinessProbe"]["httpGet"]["path"] == "/readyz" and c["livenessProbe"]["httpGet"]["path"] == "/healthz"
    assert "--service.metrics_port=9100" in c["args"]
    actor = of_kind(docs, "Deployment", "doomfleet-actor")
    (a,) = actor["spec"]["template"]["spec"]["containers"]
    parses(a["args"])
    assert f"--learner=tcp://{headless['metadata']['name']}:5555" in a["args"]
    policy = of_kind(docs, "Deployment", "doomfleet-policy")
    parses(policy["spec"]["template"]["spec"]["containers"][0]["args"])


def test_keys_are_secrets_mounted_as_folders_and_shm_is_memory(built):
    _, _, docs = built
    for d in docs:
        if d["kind"] not in ("StatefulSet", "Deployment"):
            continue
        pod = d["spec"]["template"]["spec"]
        volumes = {v["name"]: v for v in pod["volumes"]}
        for c in pod["containers"]:
            assert c["securityContext"]["readOnlyRootFilesystem"] and pod["securityContext"]["runAsNonRoot"]
            for m in c["volumeMounts"]:
                assert "subPath" not in m, "a subPath mount never sees a rotated Secret"
                if m["mountPath"].startswith("/keys"):
                    assert "secret" in volumes[m["name"]] and m["readOnly"]
                if m["mountPath"] == "/dev/shm":
                    assert volumes[m["name"]]["emptyDir"]["medium"] == "Memory"
            if c["args"][0] in ("learner", "actor"):  # ViZDoom needs a writable working directory
                assert "/home/doomfleet/work" in [m["mountPath"] for m in c["volumeMounts"]]


def test_only_actors_and_clients_reach_the_learner(built):
    _, _, docs = built
    policy = of_kind(docs, "NetworkPolicy", "doomfleet-learner")
    assert policy["spec"]["podSelector"]["matchLabels"] == {"app.kubernetes.io/component": "learner"}
    rules = policy["spec"]["ingress"]
    peers = [p.get("podSelector", {}).get("matchLabels") for p in rules[0]["from"]]
    assert peers == [{"app.kubernetes.io/component": "actor"}, {"doomfleet/client": "true"}]
    assert sorted(p["port"] for p in rules[0]["ports"]) == [5555, 5556, 5557, 5558]
    assert all(p["port"] == 9100 for r in rules[1:] for p in r["ports"])  # the rest: metrics only


def test_overlays_differ_where_they_say(built):
    name, _, docs = built
    actors = of_kind(docs, "Deployment", "doomfleet-actor")["spec"]["replicas"]
    learner_args = of_kind(docs, "StatefulSet", "doomfleet-learner")["spec"]["template"]["spec"]["containers"][0]["args"]
    if name == "overlays/dev":
        assert actors == 1 and "--config=/opt/doomfleet/configs/basic.toml" in learner_args
    if name == "overlays/prod":
        assert actors == 32 and "--run.torch_threads=4" in learner_args
        assert of_kind(docs, "ServiceMonitor", "doomfleet-learner")["spec"]["endpoints"][0]["port"] == "metrics"
    if name == "overlays/gpu":  # prod's run with its learner on a GPU node, in the CUDA image
        pod = of_kind(docs, "StatefulSet", "doomfleet-learner")["spec"]["template"]["spec"]
        (c,) = pod["containers"]
        assert actors == 60 and c["resources"]["limits"]["nvidia.com/gpu"] == 1
        assert "--run.device=cuda" in learner_args and "--config=/opt/doomfleet/configs/deathmatch_gpu.toml" in learner_args
        assert c["image"].split("/")[-1].startswith("doomfleet-cuda:")
        assert {"key": "nvidia.com/gpu", "operator": "Exists", "effect": "NoSchedule"} in pod["tolerations"]
        (a,) = of_kind(docs, "Deployment", "doomfleet-actor")["spec"]["template"]["spec"]["containers"]
        assert "cuda" not in a["image"] and "nvidia.com/gpu" not in str(a["resources"])  # actors stay on CPUs
        config = c["args"][2].split("=", 1)[1].replace("/opt/doomfleet", ROOT)
        assert os.path.isfile(config)
    namespaces = {"overlays/dev": "doomfleet-dev", "overlays/prod": "doomfleet", "overlays/gpu": "doomfleet"}
    assert all(d["metadata"].get("namespace", "") == namespaces.get(name, "") for d in docs if d["kind"] != "Namespace")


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

"""One meaning per metric name (common/metric_names.py): docs/metrics.md is made from the code's
declarations; every key real learners write is declared; for each family, the names a real
learner's Prometheus endpoint serves are the ones the page lists (the group's family: in
tests/test_learner_group.py, which runs a group); older runs' names are read under today's."""
import glob
import os
import re
import signal
import subprocess
import sys
import urllib.request

import pytest
import zmq
from conftest import hold_ports, wait_until
from prometheus_client.parser import text_string_to_metric_families
from procs import metrics_rows, stop

from common.metric_names import FAMILIES, Catalogue, Metric
from learner.catalogue import catalogue, markdown

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
PAGE = os.path.join(ROOT, "docs", "metrics.md")
# every conditional figure on: prioritized replay with the actors' priorities (replay/priority*),
# decoder threads (wire/intake_failures), the policy service (policy_service/), A3C's clip
# (losses/clip_fraction); no evaluations
RUNS = {"dqn": ["--dqn.prioritized", "true", "--dqn.actor_priorities", "true", "--dqn.learning_starts", "200",
                "--dqn.replay_ratio", "0", "--service.decode_threads", "1"],
        "a3c": ["--run.algo", "a3c", "--a3c.clip", "0.2", "--a3c.passes", "2"]}
SERVED_HERE = [f.prefix for f in FAMILIES if f.rows == "progress" and f.prefix != "group"]


def test_the_page_is_made_from_the_declarations():
    assert open(PAGE).read() == markdown(), "docs/metrics.md is stale: python -m learner.catalogue > docs/metrics.md"


def test_a_name_is_declared_once_in_a_known_family():
    with pytest.raises(ValueError, match="no family"):
        Metric("charts2/x", "?")
    with pytest.raises(ValueError, match="declared twice"):
        Catalogue([Metric("run/x", "a"), Metric("run/x", "b")])
    names = [m.prometheus for m in catalogue()]
    assert len(names) == len(set(names)), "two metrics share a Prometheus name"


def test_every_name_the_code_spells_is_declared():
    """Names written only on some paths (a group's, a run's without a policy service) included:
    every string literal in the code that has a family's prefix is a declared name or, ending in
    the separator of a figure per tag, the start of one."""
    cat, families = catalogue(), "|".join(f.prefix for f in FAMILIES)
    heads = {m.head for m in cat if m.tag}
    olds = {o for m in cat for o in m.old}  # (the declarations name them)
    spelled = set()
    for folder in ("learner", "serving", "actor", "common", "doomfleet"):
        for path in glob.glob(os.path.join(ROOT, folder, "**", "*.py"), recursive=True):
            spelled |= set(re.findall(rf'"((?:{families})/[a-z0-9_]*/?)', open(path).read()))
    undeclared = {n for n in spelled if cat.of(n)[0] is None and n not in heads | olds and not n.endswith("/")}
    assert undeclared == set()


def test_older_runs_names_are_read_under_todays():
    old = {"charts/actors": 2, "rejected/bad_shape": 3, "charts/policy_lag_p90": 1.0, "policy/answered": 7,
           "eval/action_ATTACK": 0.5, "losses/td_loss": 0.1}
    assert catalogue().renamed(old) == {"actors/live": 2, "wire/rejected/bad_shape": 3, "offpolicy/lag_p90": 1.0,
                                        "policy_service/answered": 7, "eval/action_ATTACK": 0.5,
                                        "losses/td_loss": 0.1}


def page_names() -> dict:
    """{family prefix: {(name, Prometheus name)}} of the page's progress-row tables."""
    out, family = {}, None
    for line in open(PAGE):
        head = re.match(r"^### `([a-z_]+)/`", line)
        if head:
            family = head.group(1)
            out.setdefault(family, set())
        row = re.match(r"^\| `([^`]+)` \| (gauge|counter) \| `([a-z0-9_]+?)(?:_total)?(?:\{\w+\})?` \|", line)
        if row and family:
            out[family].add((row.group(1), row.group(3)))
    return out


def _scrape(url: str) -> set:
    with urllib.request.urlopen(url, timeout=5) as r:
        return {f.name for f in text_string_to_metric_families(r.read().decode())}


def _junk(port: int) -> None:
    """A message no codec reads, to the experience port: a rejection to count."""
    ctx = zmq.Context()
    s = ctx.socket(zmq.PUSH)
    s.connect(f"tcp://127.0.0.1:{port}")
    s.send_multipart([b"not a header", b"\x00" * 8])
    s.close(linger=1000)
    ctx.term()


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """{algo: (the Prometheus names served after the run's end, its metrics rows)} of a short real
    run of each built-in algorithm on basic (a learner and an actor process), staying up after
    its budget (--run.when_done serve) so its last row can be read."""
    out = {}
    for algo, flags in RUNS.items():
        root = str(tmp_path_factory.mktemp(algo))
        with hold_ports() as port:
            cmd = [sys.executable, "-m", "doomfleet.cli", "train", "--config", os.path.join(ROOT, "configs", "basic.toml"),
                   "--workers", "1", "--run.total_observations", "1500", "--run.evaluate", "false",
                   "--run.when_done", "serve", "--run.progress_interval_s", "0.5", "--run.run_root", root,
                   "--service.port", str(port), "--service.metrics_port", str(port + 4), *flags]
            p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
            try:
                url = f"http://127.0.0.1:{port + 4}"
                wait_until(lambda: glob.glob(os.path.join(root, "*", "metrics.jsonl")), 120, f"{algo}'s first row")
                _junk(port + 1)
                run_dir = os.path.dirname(glob.glob(os.path.join(root, "*", "metrics.jsonl"))[0])
                wait_until(lambda: any(r.get("run/observations", 0) >= 1500 and r.get("wire/rejected")
                                       for r in metrics_rows(run_dir)), 240, f"{algo}'s run to end")
                out[algo] = (_scrape(url + "/metrics"), metrics_rows(run_dir))
            finally:
                os.killpg(p.pid, signal.SIGTERM)
                stop(p)
    return out


@pytest.mark.slow
def test_every_key_a_learner_writes_is_declared(served):
    cat = catalogue()
    for algo, (_, rows) in served.items():
        keys = {k for r in rows for k in r}
        assert {k for k in keys if cat.of(k)[0] is None} == set(), algo


@pytest.mark.slow
@pytest.mark.parametrize("family", SERVED_HERE)
def test_prometheus_serves_the_names_the_page_lists(family, served):
    """The family's Prometheus names, served by a DQN run or an A3C run, are the page's."""
    listed = page_names()[family]
    assert listed, f"docs/metrics.md lists no {family}/ names"
    by_prometheus = {prom: name for name, prom in listed}
    prefix = f"doomfleet_{family}_"
    got = set().union(*(names for names, _ in served.values()))
    mine = {n for n in got if n.startswith(prefix) or n in by_prometheus}
    assert mine == set(by_prometheus), f"served, not listed: {sorted(mine - set(by_prometheus))}; " \
                                       f"listed, not served: {sorted(set(by_prometheus) - mine)}"

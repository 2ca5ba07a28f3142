"""A learner group of 2 ranks, each a process of its own, on loopback (gloo): one update of the
group, each rank on its own batch, is one update of a single learner on the union of the
batches; the ranks end with the same weights, input statistics and update count, bit for bit.
The rounds (group_ranks.py) split each union unevenly (3 and 5); two leave one rank without a
batch (its idle step), and one leaves both without (nobody steps)."""
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

import group_ranks

HERE = os.path.dirname(os.path.abspath(__file__))


def run_group(algo: str, tmp_path, size: int = 2) -> list:
    env = {**os.environ, "GLOO_SOCKET_IFNAME": "lo", "OMP_NUM_THREADS": "1"}
    rendezvous = str(tmp_path / "rendezvous")
    outs = [str(tmp_path / f"rank{r}.npz") for r in range(size)]
    procs = [subprocess.Popen([sys.executable, os.path.join(HERE, "group_ranks.py"), algo, str(r), str(size),
                               rendezvous, outs[r]], env=env) for r in range(size)]
    try:
        codes = [p.wait(timeout=180) for p in procs]
    finally:
        for p in procs:
            p.kill()
    assert codes == [0] * size, codes
    return [dict(np.load(o)) for o in outs]


def single(algo: str) -> dict:
    """The same rounds on one learner, each on the round's union."""
    torch.set_num_threads(1)
    learner = group_ranks.build(algo)
    before = group_ranks.state_of(learner, algo)
    for k, shares in enumerate(group_ranks.SHARES):
        if sum(shares):
            learner.update(group_ranks.dqn_round(k) if algo == "dqn" else group_ranks.a3c_round(k), observations=0)
    return before, group_ranks.state_of(learner, algo)


@pytest.mark.parametrize("algo", ["dqn", "a3c"])
def test_a_group_update_is_a_single_learners_update_on_the_union(algo, tmp_path):
    ranks = run_group(algo, tmp_path)
    before, want = single(algo)
    a, b = ranks
    assert set(a) == set(want) | {"collectives"}
    for key in want:  # the ranks agree exactly: each applied the same reduced gradient
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert int(a["updates"]) == int(want["updates"]) == group_ranks.ROUNDS  # the round of no batches: no step
    assert int(a["collectives"]) == int(b["collectives"])
    grads = {key for key in want if key.startswith("g/")}
    assert grads
    for key in grads:  # the last round's gradient is the union's: its scale too (a mean where A3C sums is half)
        scale = float(np.abs(want[key]).max())
        assert scale > 0 and float(np.abs(a[key] - want[key]).max()) <= 1e-3 * scale, key
    for key in set(want) - {"updates"} - grads:
        # the group against the single learner: float rounding only (the sums go in another
        # order), under a hundredth of how far the rounds moved each tensor (about 4e-3; the
        # rounding here stayed under 5e-6). Unweighted means of the ranks' means would be off by
        # a part of the move itself.
        moved = float(np.abs(want[key] - before[key]).max())
        assert moved > 0, key  # every tensor moved: the comparison means something
        assert float(np.abs(a[key] - want[key]).max()) <= 0.01 * moved, key

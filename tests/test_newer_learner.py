"""A newer learner does not stop older actors: a real learner whose welcome carries a field, an
actor setting and a game setting that this actor does not know, and a real actor process that
joins it, says what it ignored, streams experience and takes trained weights."""
import glob
import os
import sys
import textwrap

import pytest
from procs import learner_and_actors_to_the_end, metrics_rows

pytestmark = pytest.mark.slow

# The learner of a later release, made here by extending what its welcome says.
NEWER_LEARNER = textwrap.dedent("""
    import sys
    from learner import wire
    from learner.cli import main

    reply = wire.Wire.reply

    def newer_reply(self, ident, kind, meta, **kw):
        if kind == "welcome":
            meta = dict(meta, compression="zstd")  # a new top-level field
            s = dict(meta["settings"], frame_budget=7)  # a new actor setting
            s["env"] = dict(s["env"], crop_top=12)  # a new game setting
            meta["settings"] = s
        return reply(self, ident, kind, meta, **kw)

    wire.Wire.reply = newer_reply
    sys.exit(main(sys.argv[1:]))
""")


def test_an_actor_joins_a_learner_whose_welcome_has_fields_it_does_not_know(tmp_path, base_port):
    root = str(tmp_path)
    (rc, out), (actor_rc, actor_out) = learner_and_actors_to_the_end(
        [sys.executable, "-c", NEWER_LEARNER, "--env.scenario", "basic", "--env.max_episode_frames", "0",
         "--env.frame_skip", "4", "--dqn.learning_starts", "200", "--dqn.batch_size", "16", "--dqn.replay_ratio", "0",
         "--run.total_observations", "800", "--run.publish_interval_s", "0.2", "--run.progress_interval_s", "0.5",
         "--run.run_root", root, "--service.port", str(base_port)],
        [sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{base_port}", "--workers", "1"])
    assert rc == 0, out[-3000:]
    assert actor_rc == 0, actor_out[-3000:]  # it leaves when told the run is over
    assert "does not know (ignored): frame_budget, env.crop_top" in actor_out, actor_out[-3000:]
    (run_dir,) = glob.glob(os.path.join(root, "basic__dqn__*"))
    rows = metrics_rows(run_dir)
    assert rows[-1]["run/observations"] >= 800 and rows[-1]["wire/rejected"] == 0
    assert any((r["actors/version_max"] or 0) > 1 for r in rows), "the actor never took trained weights"
    assert os.path.isfile(os.path.join(run_dir, "checkpoints", "latest.json"))

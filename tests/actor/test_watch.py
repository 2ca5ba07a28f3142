"""`watch` records every rendered frame of an episode into a video that opens again."""
import json

import numpy as np
import pytest
import torch

from actor.watch import watch
from common import checkpoint
from common.config import Config, EnvConfig
from common.networks import build_network


@pytest.fixture
def run_dir(tmp_path):
    cfg = Config()
    cfg.env = EnvConfig(scenario="basic", max_episode_frames=0, frame_skip=4)
    (tmp_path / "config.json").write_text(json.dumps(cfg.to_dict()))
    net = {"arch": "mnih2013", "head": "q", "history": 6, "height": 60, "width": 80, "n_actions": 3}
    torch.manual_seed(0)
    model = build_network(net)
    path = checkpoint.save(str(tmp_path / "checkpoints"), "ckpt_1.pt",
                           {"algo": {"online": model.state_dict()}, "algo_name": "dqn", "net": net, "policy_key": "online"})
    return tmp_path, path


def expected_frames(episode):
    # the first screen, then one per frame played, except the one that ended the game
    return 1 + episode["frames"] - int(not episode["truncated"])


@pytest.mark.parametrize("ext", ["gif", "mp4"])
def test_watch_writes_a_video_with_every_frame_of_the_episode(run_dir, ext):
    folder, ckpt = run_dir
    out = str(folder / f"episode.{ext}")
    r = watch(ckpt, out, episodes=1)
    (episode,) = r["episodes"]
    assert r["frames"] == expected_frames(episode)
    if ext == "gif":
        from PIL import Image

        with Image.open(out) as im:
            assert im.n_frames == r["frames"] and im.size == (160, 120)
    else:
        import imageio.v2 as imageio

        reader = imageio.get_reader(out)
        frames = [f for f in reader]
        reader.close()
        assert len(frames) == r["frames"] and frames[0].shape == (120, 160, 3)
        assert np.mean(frames[len(frames) // 2]) > 5  # a picture, not a black screen


def test_watch_refuses_an_unknown_video_format(run_dir):
    from common.config import ConfigError

    folder, ckpt = run_dir
    with pytest.raises(ConfigError, match="mp4 or .gif"):
        watch(ckpt, str(folder / "episode.xyz"))

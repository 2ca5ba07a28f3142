"""`doomfleet watch CHECKPOINT --out episode.mp4` (or .gif): play episodes with a checkpoint's
policy and record every rendered frame at the game's screen resolution, with the chosen action
and the running score drawn on it. Prints each episode's score."""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from actor.env import DoomEnv
from actor.evaluate import make_eval_policy, play
from common.config import Config, ConfigError, load_json
from common.flags import add_options, read_options
from common.options import WatchOptions


def run_config_of(checkpoint: str) -> str:
    """RUN/checkpoints/x.pt -> RUN/config.json."""
    return os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(checkpoint))), "config.json")


def to_rgb(screen: np.ndarray) -> np.ndarray:
    """A ViZDoom screen buffer (CRCGCB (3, h, w) or GRAY8 (h, w)) as (h, w, 3) uint8."""
    if screen.ndim == 2:
        return np.repeat(screen[:, :, None], 3, axis=2)
    return np.ascontiguousarray(screen.transpose(1, 2, 0))


class VideoSink:
    """Frames to a video file: .mp4 (and .mkv/.avi/.webm) stream through imageio's ffmpeg; a .gif
    is held in memory and written at close (keep GIFs short)."""

    def __init__(self, out: str, fps: float):
        self.out, self.fps, self.count = out, fps, 0
        self.ext = os.path.splitext(out)[1].lower()
        self._gif: list = []
        self._writer = None
        if self.ext in (".mp4", ".mkv", ".avi", ".webm"):
            try:
                import imageio.v2 as imageio
            except ImportError:
                raise ConfigError("writing video needs imageio and imageio-ffmpeg (pip install imageio "
                                  "imageio-ffmpeg); or write a .gif") from None
            self._writer = imageio.get_writer(out, fps=fps, macro_block_size=8)
        elif self.ext != ".gif":
            raise ConfigError(f"cannot write {out!r}: use .mp4 or .gif")

    def append(self, frame: np.ndarray) -> None:
        self.count += 1
        if self._writer is not None:
            self._writer.append_data(frame)
        else:
            self._gif.append(frame)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
        elif self._gif:
            from PIL import Image

            imgs = [Image.fromarray(f) for f in self._gif]
            imgs[0].save(self.out, save_all=True, append_images=imgs[1:],
                         duration=max(20, round(1000 / self.fps)), loop=0)


class Recorder:
    """Annotates the screens of each step with its action and the running score."""

    def __init__(self, action_names: list, sink: VideoSink, scale: int = 1):
        from PIL import Image, ImageDraw

        self._image, self._draw = Image, ImageDraw
        self.names, self.sink, self.scale = action_names, sink, scale
        self.score = 0.0

    def add(self, screen: np.ndarray, caption: str) -> None:
        img = self._image.fromarray(to_rgb(screen))
        if self.scale > 1:
            img = img.resize((img.width * self.scale, img.height * self.scale), self._image.NEAREST)
        d = self._draw.Draw(img)
        d.rectangle([0, 0, img.width, 11], fill=(0, 0, 0))
        d.text((2, 0), caption, fill=(255, 255, 0))
        self.sink.append(np.asarray(img))

    def on_reset(self, env: DoomEnv) -> None:
        self.score = 0.0
        for s in env.screens:
            self.add(s, "start")

    def on_step(self, env: DoomEnv, action: int, r) -> None:
        self.score += r.reward
        for s in env.screens:
            self.add(s, f"{self.names[action]}  score {self.score:g}")


def watch(checkpoint: str, out: str, episodes: int = 1, config: str | None = None, seed: int = 7,
          epsilon: float | None = None, scale: int = 1) -> dict:
    from common.acting import rule_of
    from common.checkpoint import load_file, network_weights

    algo, net, weights = network_weights(load_file(checkpoint))
    cfg = Config.from_dict(load_json(config or run_config_of(checkpoint)), only_known=True)
    fps = 35.0 / cfg.env.frame_skip  # Doom runs 35 tics per second
    sink = VideoSink(out, fps)
    env = DoomEnv(cfg.env, seed, evaluation=True)
    env.keep_screens = True
    try:
        exploration = rule_of(net).eval_epsilon(cfg) if epsilon is None else epsilon  # the run's, as its head reads it
        policy = make_eval_policy(net, weights, exploration, seed)
        rec = Recorder(env.action_names, sink, scale)
        eps, _ = play(env, policy, episodes=episodes, on_step=rec.on_step, on_reset=rec.on_reset)
    finally:
        env.close()
        sink.close()
    return {"episodes": eps, "frames": sink.count, "fps": fps, "out": out, "algo": algo}


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", help="a checkpoint file (RUN/checkpoints/*.pt)")
    add_options(p, WatchOptions)


def run(args) -> int:
    from common.checkpoint import CheckpointError

    try:
        o = read_options(args, WatchOptions)
        r = watch(args.checkpoint, o.out, o.episodes, o.config or None, o.seed, None if o.epsilon < 0 else o.epsilon,
                  o.scale)
    except (CheckpointError, ConfigError, OSError, ValueError) as e:
        print(f"cannot watch: {e}", file=sys.stderr)
        return 2
    for i, e in enumerate(r["episodes"]):
        print(f"episode {i + 1}: score {e['score']:g} (raw {e['raw_score']:g}), {e['steps']} steps, "
              f"kills {e['kills']:g}")
    print(f"wrote {r['out']}: {r['frames']} frames at {r['fps']:g} fps")
    return 0

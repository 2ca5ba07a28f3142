"""The experience an actor's games make for the learner: each step of a game recorded into its
chunk (actor/game.py), and a chunk sent over the link (actor/link.py) when it is full or its
episode ends, with its header (protos/PROTOCOL.md: the episode, its sequence number, the
policy version it was acted with, the frames played, the episode's summary at its end) and,
when the learner asks for them, its Ape-X priorities; the frames and episodes played counted."""
from __future__ import annotations

import numpy as np

from actor.env import StepResult
from actor.game import Game, one_step_priorities


class Experience:
    """Fills and sends each game's chunks. arrays: the names each chunk carries
    (settings.arrays, as the policy resolved them); frame_shape: a frame's (height, width);
    several: the actor plays more than one game (each chunk then names its game)."""

    def __init__(self, actor_id: str, link, policy, arrays: tuple, frame_shape: tuple, priority_gamma: float,
                 several: bool):
        self.actor_id, self.link, self.policy = actor_id, link, policy
        self.arrays, self.frame_shape, self.priority_gamma = arrays, frame_shape, priority_gamma
        self.several = several
        self.frames = self.episodes = 0

    def begin(self, game: Game, first: np.ndarray) -> None:
        """A new episode of one game (its first stack played, its recurrent state zeroed)."""
        self.policy.begin_episode(game.index)
        game.begin(first, self.policy.state_arrays(game.index))  # the state before the chunk's first step

    def record(self, game: Game, state: np.ndarray, action: int, logp, q, r: StepResult, version: int,
               chunk_steps: int) -> None:
        """One decision of one game played (`r`, from `state`); its chunk is sent when full or
        when the episode ends. q: the Q-values of `state` (when the learner asks for priorities)."""
        env, audit = game.env, game.audit
        game.logps.append(logp)
        if q is not None:
            game.q_taken.append(float(q[action]))
            game.q_max.append(float(q.max()))
        if audit is not None:
            audit.record(game.episode_id, game.steps, state, action, r.reward, r.terminal, r.truncated,
                         state if r.terminal else env.stack)
        game.steps += 1
        game.score += r.reward
        game.frames.append(r.frames)
        game.actions.append(action)
        game.rewards.append(r.reward)
        game.raw.append(r.raw_reward)
        done = r.terminal or r.truncated
        if done or len(game.actions) >= chunk_steps:
            self._send(game, r, version, q is not None)
        if done:
            self.episodes += 1
            game.episode_id = None  # the next decision begins a new episode

    def _send(self, game: Game, r: StepResult, version: int, priorities: bool) -> None:
        env = game.env
        meta = {"actor_id": self.actor_id, "episode_id": game.episode_id, "seq": game.seq, "first": game.seq == 0,
                "terminal": r.terminal, "truncated": r.truncated, "n_steps": len(game.actions),
                "policy_version": version, "frames_played": env.frames_played - game.played}
        if self.several:
            meta["game"] = game.index
        self.frames += env.frames_played - game.played
        game.played = env.frames_played
        if r.terminal or r.truncated:
            meta["episode"] = {"score": game.score, "raw_score": float(env.episode_raw_score),
                               "steps": game.steps, "frames": env.frames_played, "kills": env.kills()}
        if priorities:
            boot = 0.0 if r.terminal else self.policy.state_value(env.stack)
            game.priorities = one_step_priorities(game.q_taken, game.q_max, game.rewards, r.terminal, boot,
                                                  self.priority_gamma)
        arrays = game.chunk_arrays(self.arrays, self.frame_shape)  # what the learner's algorithm asks for
        audit = game.audit
        self.link.send(meta, arrays, before_send=None if audit is None else audit.flush)
        game.next_chunk(self.policy.state_arrays(game.index))

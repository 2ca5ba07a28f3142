"""The policy server: answers `act` requests with a policy's actions, on a ROUTER socket.

It runs beside the learner (port P+3, the latest weights, swapped in at every broadcast; see
serving/hook.py) or alone from a checkpoint (`doomfleet serve`). Requests that arrive together are answered by one
forward pass (dynamic batching, as SEED RL and TorchBeast do): the server takes every request
already queued, then waits for the other clients active in the last second, at most
`max_wait_ms` after the first request and up to `max_batch` observations. A lone client never
waits.

Sessions (named by the client) keep what a policy needs between calls: the LSTM state of a
recurrent policy, and for raw screens the preprocessing state and history stack, exactly as an
actor keeps them. Idle sessions are freed after `session_timeout_s`; at most `max_sessions`
are kept (the longest idle goes first). A malformed request gets an `error` reply.

The server composes parts that each keep their own state: the weights and the model built from
them (serving/weights.py), the sessions (serving/sessions.py), each request's checks and
immediate answers (serving/requests.py) and the gathering of a batch (serving/batcher.py); it
keeps the acting rule, the forward pass over a batch and the loop.
"""
from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np
import torch
import zmq

from common.acting import acting_for
from common.config import EnvConfig, PolicyConfig
from common.logs import Rejections
from common.scenario import obs_spec
from protos import encode
from protos.messages import Limits
from serving.batcher import Batcher, send
from serving.requests import Requests
from serving.sessions import Sessions
from serving.weights import Weights

log = logging.getLogger("policy")


class PolicyServer:
    def __init__(self, env: EnvConfig, algo: str, net: dict, action_names: list, cfg: PolicyConfig | None = None,
                 seed: int = 0, device: torch.device | None = None):
        """device: where the forward passes run (the learner's --run.device beside a learner,
        `doomfleet serve --device` alone); the CPU by default."""
        cfg = cfg or PolicyConfig()
        self.device = torch.device("cpu") if device is None else device
        self.env, self.algo, self.net, self.action_names = env, algo, dict(net), list(action_names)
        self.spec = obs_spec(env)
        self.max_batch, self.max_wait = cfg.max_batch, cfg.max_wait_ms / 1000.0
        self.dynamic_batching = cfg.batching
        self.acting = acting_for(self.net, seed)  # one rule, one random stream; models swap under it
        self.weights = Weights(self.net, self.device, self.acting)
        self.sessions = Sessions(cfg.session_timeout_s, cfg.max_sessions)
        self.rejected = Rejections(log, "policy request")
        self.answered = self.batches = 0
        self.limits = Limits(max_message_bytes=cfg.max_message_mb << 20, max_array_bytes=cfg.max_message_mb << 20)
        self.requests = Requests(env, self.spec, self.max_batch, self.limits, self.sessions, self.weights.ready,
                                 self.info, self.rejected)

    version = property(lambda self: self.weights.version)  # the newest weights handed in

    def set_weights(self, version: int, state_dict: dict) -> None:
        """New weights, from any thread (serving/weights.py): in use from the next request."""
        self.weights.set(version, state_dict)

    def info(self) -> dict:
        s = self.spec
        return {"algo": self.algo, "version": self.version, "net": self.net, "action_names": self.action_names,
                "spec": {"history": s.history, "height": s.height, "width": s.width,
                         "frames_per_step": s.frames_per_step, "n_actions": s.n_actions,
                         "screen_height": s.height * self.env.downsample, "screen_width": s.width * self.env.downsample},
                "env": dataclasses.asdict(self.env), "max_batch": self.max_batch}

    # -- the batched forward pass -----------------------------------------------------------
    def forward(self, items: list, now: float) -> list:
        """One forward pass for all items; returns (ident, reply frames) per request."""
        _, version = self.weights.current()
        stacks = np.stack([it.stack for it in items])
        names = [it.session for it in items]
        state = None
        with torch.inference_mode():
            if self.acting.recurrent:  # each session's LSTM state; a fresh one for the rest
                state = self.acting.initial_state(len(items))
                self.sessions.load_states(names, state)
            step = self.acting.step(stacks, state, epsilon=np.array([it.epsilon for it in items]),
                                    greedy=np.array([it.greedy for it in items]))
            if step.state is not None:
                self.sessions.keep_states(names, step.state)
        out = {"actions": step.actions.astype(np.int32), **step.outputs}
        self.batches += 1
        self.answered += len(items)
        replies, start = [], 0
        while start < len(items):  # consecutive items of one request go back together
            end = start + 1
            while end < len(items) and items[end].ident == items[start].ident and \
                    items[end].request_id == items[start].request_id:
                end += 1
            arrays = {k: v[start:end] for k, v in out.items()}
            replies.append((items[start].ident, encode("act_result", {
                "request_id": items[start].request_id, "version": version, "algo": self.algo,
                "batch": len(items)}, arrays, compress=False, version=items[start].version)))  # lz4 costs more than it saves here
            start = end
        return replies

    # -- the loop -------------------------------------------------------------------------
    def serve(self, sock: zmq.Socket, should_stop=lambda: False, tick=None) -> None:
        """Answer requests until should_stop(); tick(now), if given, is called about once a
        second between requests (`doomfleet serve` looks for a newer checkpoint there)."""
        batcher = Batcher(self.max_batch, self.max_wait, self.dynamic_batching, self.rejected)
        poller = zmq.Poller()
        poller.register(sock, zmq.POLLIN)
        last_expiry = time.monotonic()
        while not should_stop():
            now = time.monotonic()
            if now - last_expiry > 1.0:
                self.sessions.expire(now)
                if tick is not None:
                    tick(now)
                last_expiry = now
            if not poller.poll(100):
                continue
            items = batcher.gather(sock, self.requests.parse)
            if items:
                for ident, body in self.forward(items, time.monotonic()):
                    send(sock, ident, body)

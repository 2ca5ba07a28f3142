"""The policy service beside a learner: its own socket, thread and model copy, plugged into the
learner's loop as a hook (it implements learner/hooks.py's Hook). The learner hands it each
weights broadcast; the hook answers clients on port P+3 meanwhile."""
from __future__ import annotations

import threading

import zmq

from common.metric_names import Metric
from common.security import CLIENTS
from common.sockets import bound
from serving.server import PolicyServer


METRICS = (
    Metric("policy_service/answered", "observations the policy service answered (present when it runs)", "counter",
           old=("policy/answered",)),
    Metric("wire/rejected_by_policy_service", "requests the policy service rejected (0 when it is off)", "counter",
           old=("policy/rejected",)),
)


class PolicyHook:
    def __init__(self, server: PolicyServer, port: int):
        self.server, self.port = server, port
        self.sock = None
        self._stop = False
        self.thread = threading.Thread(target=self._run, name="policy-service", daemon=True)

    def bind(self, ctx: zmq.Context, host: str, curve=None) -> None:
        """Bind on the learner's context (its CURVE authenticator guards this socket too)."""
        self.sock = bound(ctx, zmq.ROUTER, host, self.port, max_bytes=self.server.limits.max_message_bytes + (1 << 20),
                          curve=curve, domain=CLIENTS)

    def _run(self) -> None:
        try:  # (torch's thread count is the learner's: set_num_threads would change it process-wide)
            self.server.serve(self.sock, lambda: self._stop)
        finally:
            self.sock.close(linger=0)

    def start(self) -> None:
        self.thread.start()

    def on_weights(self, version: int, model) -> None:
        self.server.set_weights(version, model.state_dict())

    def metrics(self) -> dict:
        return {"wire/rejected_by_policy_service": self.server.rejected.total,
                "policy_service/answered": self.server.answered}

    def stop(self) -> None:
        self._stop = True
        if self.thread.is_alive():
            self.thread.join(5)
        elif self.sock is not None:
            self.sock.close(linger=0)

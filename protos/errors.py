"""The one error of the wire: a message that does not follow the protocol, with the reason tag
(protos/messages.py REASONS) and what can be said of what it answers."""
from __future__ import annotations

from protos.messages import ACCEPTED_VERSIONS, MAX_ID_BYTES, PROTOCOL_VERSION

_U64 = 2**64


class ProtocolError(ValueError):
    """A message that does not follow the protocol. `reason` is a short stable tag (REASONS in
    protos/messages.py), `detail` says more. When the message's header could be read, `header`
    holds it as sent (unvalidated: use `field`)."""

    def __init__(self, reason: str, detail: str = "", kind: str | None = None):
        self.reason, self.detail = reason, detail
        self.header: dict | None = None
        self._kind = kind
        super().__init__(f"{reason}: {detail}" if detail else reason)

    @property
    def kind(self) -> str | None:
        """The rejected message's kind, when known (given, or read from its header)."""
        if self._kind is None and self.header is not None and type(self.header.get("kind")) is str:
            return self.header["kind"][:64]
        return self._kind

    @kind.setter
    def kind(self, value: str) -> None:
        self._kind = value

    @property
    def version(self) -> int:
        """The version to answer in: the sender's, if it is one this side speaks."""
        v = (self.header or {}).get("v")
        return v if type(v) is int and v in ACCEPTED_VERSIONS else PROTOCOL_VERSION

    def answer(self, **named) -> dict:
        """The fields of the `error` that answers the rejected message: the tag, the detail, its
        kind when known, and `named` (request_id, chunk, episode_id, seq) where not None."""
        meta = {"reason": self.reason, "detail": (self.detail or self.reason)[:400]}
        if self.kind is not None:
            meta["kind"] = self.kind
        meta.update({k: v for k, v in named.items() if v is not None})
        return meta

    def field(self, name: str, kind: str):
        """A field of the rejected message's meta if it was readable and of the type `kind`
        ("uint", "id" or "str"), else None: what an error reply can say about what it answers."""
        meta = (self.header or {}).get("meta")
        value = meta.get(name) if isinstance(meta, dict) else None
        if kind == "uint":
            return value if type(value) is int and 0 <= value < _U64 else None
        if kind == "id":  # a ZeroMQ identity: what a reply can be routed to, else no one
            return value if type(value) is str and 1 <= len(value.encode("utf-8", "replace")) <= MAX_ID_BYTES else None
        return value[:128] if type(value) is str else None

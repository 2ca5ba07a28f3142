"""The doomfleet wire contract: message kinds, their fields, and the codec.

Everything that crosses a socket is defined here and nowhere else; see PROTOCOL.md.
"""
from protos.codec import Message, ProtocolError, decode, encode
from protos.messages import KINDS, PROTOCOL_VERSION, Limits

__all__ = ["KINDS", "PROTOCOL_VERSION", "Limits", "Message", "ProtocolError", "decode", "encode"]

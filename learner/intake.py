"""Experience read and decoded off the learner's loop (`--service.decode_threads N`).

With N = 0 (the default) the loop reads and decodes each chunk itself (learner/wire.py). With
N >= 1 a receiver thread owns the experience socket: with N = 1 it decodes each message too;
with more, it hands each to one of N decoder threads chosen by the sender's actor id, so one
actor's chunks are decoded by one thread, in the order they came, and the gate sees them in
that order (a chunk number below one already read is refused, PROTOCOL.md). Decoded messages
wait in one bounded queue: when the loop stops taking them (a paced trainer says no), the
queue fills, the threads stop reading, and the socket's high-water mark makes the actors wait,
as without threads. lz4 and the copy of the frames release the GIL; the msgpack header and the
schema checks do not (tests/bench/bench_pipeline.py --decode-threads measures what that buys).
"""
from __future__ import annotations

import logging
import queue
import threading
import zlib

import zmq

from common.sockets import recv_with_peer
from protos.codec import sender_of
from protos.messages import Limits

log = logging.getLogger("learner")


class Intake:
    def __init__(self, sock: zmq.Socket, limits: Limits, threads: int, decode, depth: int = 16):
        """decode(frames, key) -> the loop's event for one message; depth: decoded messages
        waiting at most (and per decoder thread, raw ones)."""
        self.sock, self.limits, self.decode = sock, limits, decode
        self.out: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._inboxes = [queue.Queue(maxsize=depth) for _ in range(threads)] if threads > 1 else []
        self._threads = [threading.Thread(target=self._receive, name="experience-receive", daemon=True)]
        self._threads += [threading.Thread(target=self._decode, args=(box,), name=f"experience-decode-{i}", daemon=True)
                          for i, box in enumerate(self._inboxes)]
        self.failures = 0  # messages that could not be read or decoded for a defect (wire/intake_failures)

    def start(self) -> None:
        for t in self._threads:
            t.start()

    def stop(self) -> None:
        """Stop the threads (before the socket's context is destroyed)."""
        self._stop.set()
        for t in self._threads:
            t.join(5)
            if t.is_alive():
                log.warning("%s did not stop within 5 s", t.name)

    def take(self):
        """(the next decoded event, its bytes), or None if none is waiting."""
        try:
            return self.out.get_nowait()
        except queue.Empty:
            return None

    @property
    def waiting(self) -> bool:
        return not self.out.empty()

    def _put(self, box: queue.Queue, item) -> bool:
        while not self._stop.is_set():
            try:
                box.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _receive(self) -> None:
        while not self._stop.is_set():
            try:
                if not self.sock.poll(100, zmq.POLLIN):
                    continue
                frames, key = recv_with_peer(self.sock)
            except zmq.ZMQError as e:  # the context going away ends it; anything else is tried again
                if e.errno == zmq.ETERM or self._stop.is_set():
                    return
                self.failures += 1
                log.error("reading experience failed (%s); trying again", e)
                self._stop.wait(0.1)
                continue
            size = sum(len(f) for f in frames)
            if not self._inboxes:
                self._hand_on(frames, key, size)
                continue
            sender = sender_of(frames[0], self.limits) if frames else ""
            box = self._inboxes[zlib.crc32(sender.encode()) % len(self._inboxes)]
            self._put(box, (frames, key, size))

    def _decode(self, box: queue.Queue) -> None:
        while not self._stop.is_set():
            try:
                frames, key, size = box.get(timeout=0.1)
            except queue.Empty:
                continue
            self._hand_on(frames, key, size)

    def _hand_on(self, frames: list, key, size: int) -> None:
        try:
            event = self.decode(frames, key)  # a malformed message is an event too (the codec's refusal)
        except Exception as e:  # noqa: BLE001 - a defect in decoding must not stop the intake
            self.failures += 1
            log.error("a message could not be decoded (%s: %s); dropped", type(e).__name__, str(e)[:200])
            return
        self._put(self.out, (event, size))

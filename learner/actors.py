"""The learner's table of actors: who registered (hello), who is alive (heartbeats and
experience), what each reported, the credits it was given, and `actors.json` for people and
tools. With CURVE, an actor id belongs to the key that registered it."""
from __future__ import annotations

import hashlib
import logging
import time

from common.files import write_json
from common.metric_names import Metric

log = logging.getLogger("learner")

MAX_ACTORS = 4096  # table entries; the longest-silent one goes first
FORGET_AFTER = 10  # actor timeouts of silence before an entry is dropped (restarted actors get new ids)
SHOWN = ("host", "pid", "joined", "seed", "frames", "version", "restarts", "blocked_s", "dropped", "rejected",
         "credits", "credit_upto", "over_window", "protocol")



METRICS = (
    Metric("actors/live", "how many actors are alive", old=("charts/actors",)),
    Metric("actors/version_min", "the oldest weights version the live actors report acting with",
           old=("charts/actor_version_min",)),
    Metric("actors/version_max", "the newest weights version the live actors report acting with",
           old=("charts/actor_version_max",)),
    Metric("actors/game_restarts", "games the live actors restarted (a game engine that crashed or hung, "
           "--run.game_timeout_s)", "counter", old=("charts/game_restarts",)),
    Metric("actors/blocked_s", "seconds the live actors waited for credit, summed (a slow learner, or one that "
           "paces them)", "counter"),
    Metric("actors/dropped", "messages the live actors dropped", "counter"),
    Metric("wire/rejected_by_actors", "messages from the learner's side the live actors refused", "counter",
           old=("actors/rejected",)),
)

class ActorSeeds:
    """A seed of its own for each actor a learner welcomes, so that no two actors of a run play
    the same games: not the first process of each of two hosts, nor a process its supervisor
    started again, nor the actors of a learner started again. Each is drawn from the run's
    seed, the learner's rank in its group, how many times this learner has started in its run
    directory, and how many seeds it has given since; below 2**62."""

    def __init__(self, run_seed: int, rank: int, start: int):
        self.origin, self.given = f"{run_seed}/{rank}/{start}", 0

    def __call__(self) -> int:
        self.given += 1
        digest = hashlib.blake2b(f"{self.origin}/{self.given}".encode(), digest_size=8).digest()
        return int.from_bytes(digest, "big") >> 2


class ActorTable:
    def __init__(self, timeout_s: float, bind_keys: bool = False, max_actors: int = MAX_ACTORS):
        self.timeout_s, self.bind_keys, self.max_actors = timeout_s, bind_keys, max_actors
        self.actors: dict = {}

    def __contains__(self, actor_id: str) -> bool:
        return actor_id in self.actors

    def __len__(self) -> int:
        return len(self.actors)

    def get(self, actor_id: str) -> dict | None:
        return self.actors.get(actor_id)

    def owns(self, actor_id: str, key: str | None) -> bool:
        """Whether `key` may speak for this actor: a registered actor's, by anyone without
        CURVE; with it, only by the key that registered it."""
        a = self.actors.get(actor_id)
        return a is not None and (not self.bind_keys or a.get("key") == key)

    def hello(self, actor_id: str, host: str, pid: int, key: str | None, next_chunk: int | None = None,
              window: int = 1, protocol: int = 3) -> str | None:
        """Register (or re-register) an actor; returns a rejection reason, or None. Its credit
        grant becomes next_chunk + window, never less than a grant it already had (a hello
        that waited in a queue says an older next_chunk)."""
        old = self.actors.get(actor_id)
        if self.bind_keys and old is not None and old.get("key") != key:
            return "wrong_peer"
        if old is None:
            log.info("actor %s joined from %s (pid %d)", actor_id, host, pid)
        upto = None if next_chunk is None else max(next_chunk + window, (old or {}).get("credit_upto") or 0)
        # chunks numbered below next_chunk were sent before this hello: none may come again
        last_before = (old or {}).get("last_read")
        last = None if next_chunk is None else max(next_chunk - 1, -1 if last_before is None else last_before)
        self.actors[actor_id] = {"seen": time.monotonic(), "host": host, "pid": pid, "frames": 0, "version": 0,
                                 "joined": (old or {}).get("joined", time.time()), "key": key, "credits": 0,
                                 "credit_upto": upto, "last_read": last, "window": window, "over_window": 0,
                                 "protocol": protocol, "seed": (old or {}).get("seed")}
        if len(self.actors) > self.max_actors:
            del self.actors[min(self.actors, key=lambda k: self.actors[k]["seen"])]
        return None

    def upto(self, actor_id: str) -> int:
        """The actor's credit grant: it may send chunks numbered below this (0: none)."""
        return (self.actors.get(actor_id) or {}).get("credit_upto") or 0

    def in_window(self, actor_id: str, chunk: int | None) -> bool:
        """Whether a chunk of this (registered) actor is inside its grant; one that is not is
        counted. A version-2 actor numbers no chunks: its window is not checked."""
        a = self.actors[actor_id]
        if chunk is None or a["credit_upto"] is None:
            return True
        if chunk < a["credit_upto"]:
            return True
        a["over_window"] += 1
        return False

    def read_before(self, actor_id: str, chunk: int | None) -> bool:
        """Whether a chunk of this number, or a higher one, was already read from the actor
        (numbers are never reused)."""
        last = self.actors[actor_id].get("last_read")
        return chunk is not None and last is not None and chunk <= last

    def protocol(self, actor_id: str) -> int:
        """The protocol version the actor's hello spoke (its chunks must speak it too)."""
        return self.actors[actor_id]["protocol"]

    def last_read(self, actor_id: str) -> int | None:
        return self.actors[actor_id].get("last_read")

    def grant(self, actor_id: str, chunk: int | None) -> None:
        """A chunk in the window was read: the grant moves to chunk + 1 + window."""
        a = self.actors[actor_id]
        if chunk is not None and a["credit_upto"] is not None:
            a["credit_upto"] = max(a["credit_upto"], chunk + 1 + a["window"])
            a["last_read"] = max(a["last_read"], chunk)

    def heartbeat(self, actor_id: str, meta: dict, key: str | None) -> bool:
        """Record a heartbeat; returns whether the actor is registered (to this key)."""
        if not self.owns(actor_id, key):
            return False
        self.actors[actor_id].update(seen=time.monotonic(), frames=meta["frames"], version=meta["version"],
                                     restarts=meta.get("restarts", 0), dropped=meta["dropped"],
                                     blocked_s=float(meta.get("blocked_s", 0.0)), rejected=meta.get("rejected", 0))
        self.actors[actor_id].pop("sent_away", None)  # it stayed
        return True

    def credited(self, actor_id: str, alive: bool = True, version: int | None = None) -> None:
        """A credit went back for a chunk of this actor's; one it sent validly shows it alive, and
        acting with at least the weights `version` it was acted with (heartbeats say it only
        once a second)."""
        a = self.actors.get(actor_id)
        if a is not None:
            a["credits"] += 1
            if version is not None:
                a["version"] = max(a.get("version") or 0, version)
            if alive:
                a["seen"] = time.monotonic()
                a.pop("sent_away", None)

    def sent_away(self, actor_id: str) -> None:
        """A learner group's rank 0 sent this actor to another rank: not counted as staying
        (`staying`) unless it is heard from again."""
        a = self.actors.get(actor_id)
        if a is not None:
            a["sent_away"] = True

    def staying(self) -> list:
        """Live actors, less those sent to another rank and not heard from since."""
        return [a for a in self.live() if not a.get("sent_away")]

    def live(self) -> list:
        now = time.monotonic()
        return [a for a in self.actors.values() if now - a["seen"] < self.timeout_s]

    def prune(self) -> int:
        """Forget actors silent for long; returns how many."""
        now = time.monotonic()
        old = [k for k, a in self.actors.items() if now - a["seen"] > FORGET_AFTER * self.timeout_s]
        for k in old:
            del self.actors[k]
        return len(old)

    def figures(self) -> dict:
        """The live actors' figures for a metrics row (those sent to another rank not among them)."""
        live = self.staying()
        return {
            "actors/live": len(live),
            "actors/version_min": min((a["version"] for a in live), default=None),
            "actors/version_max": max((a["version"] for a in live), default=None),
            "actors/game_restarts": sum(a.get("restarts", 0) for a in live),
            # a slow learner: what the live actors waited for credit, and what they dropped
            "actors/blocked_s": round(sum(a.get("blocked_s", 0.0) for a in live), 3),
            "actors/dropped": sum(a.get("dropped", 0) for a in live),
            "wire/rejected_by_actors": sum(a.get("rejected", 0) for a in live),  # bad messages from the learner's side
        }

    def write(self, path: str, weights_version: int) -> None:
        """Every actor the table knows, alive or silent, to `path` (replaced atomically)."""
        now = time.monotonic()
        table = [{"actor_id": k, "alive": now - a["seen"] < self.timeout_s, "silent_s": round(now - a["seen"], 1),
                  **{f: a.get(f) for f in SHOWN}} for k, a in sorted(self.actors.items())]
        try:
            write_json(path, {"time": time.time(), "weights_version": weights_version, "actors": table}, indent=1)
        except OSError as e:
            log.debug("cannot write %s: %s", path, e)

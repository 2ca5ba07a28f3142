"""The actor settings a `welcome` carries: exactly what an actor needs to play and stream, and
nothing of the learner's own configuration.

    {"version": 1,
     "env": {...},                  # the game and its preprocessing (EnvConfig's fields)
     "steps_per_message": 8,        # agent steps per experience chunk (A3C: the rollout length)
     "send_window": 2,              # experience chunks in flight before a credit comes back
     "seed": 1,                     # the run's seed; actor i plays with seed + 1000 * (i + 1) ...
     "actor_seed": 2718281828,      # ... unless the learner gave this actor a seed of its own (optional)
     "game_timeout_s": 30.0,        # a game step that takes this long is killed and restarted
     "games": 1,                    # games each actor process plays side by side (optional, default 1)
     "priority_gamma": 0.99,        # the discount of the priorities an actor computes (optional)
     "arrays": ["frames", ...]}     # the arrays each chunk carries (optional: absent, by the network)

The welcome's `net` field (beside `settings`) describes the network to act with.

Compatibility: a reader takes the fields it knows and ignores the others, so a learner may
add a field without stopping older actors; a field whose absence an older actor could not
honour comes with a new `version`, which such an actor refuses with a clear message (and its
supervisor does not restart it). The same holds inside `env`: an actor keeps the EnvConfig
fields it knows and reports the rest.
"""
from __future__ import annotations

from dataclasses import dataclass

from protos.codec import ProtocolError
from protos.messages import KINDS

SETTINGS_VERSION = 1

# name -> (python type, lowest, highest)
FIELDS = {
    "steps_per_message": (int, 1, 1024),
    "send_window": (int, 1, 1024),
    "seed": (int, -(2**62), 2**62),
    "game_timeout_s": (float, 0.0, 1e6),
}
MAX_GAMES = 64
# Optional fields: name -> (python type, lowest, highest, the value when absent). An older
# actor that does not know one does what the default says.
OPTIONAL = {
    "games": (int, 1, MAX_GAMES, 1),
    "priority_gamma": (float, 0.0, 1.0, 0.99),  # used only when settings.arrays lists priorities
    # this actor's own seed, one the learner gives no other actor of the run; absent (an older
    # learner): seed + 1000 * (i + 1), which repeats across hosts and restarted processes
    "actor_seed": (int, 0, 2**62, None),
}


# the arrays an experience chunk may carry (its schema, protos/messages.py): the required ones
# (frames, actions, rewards, raw_rewards) first
_SCHEMA = KINDS["experience"].arrays
CHUNK_ARRAYS = tuple(sorted(_SCHEMA, key=lambda name: not _SCHEMA[name].required))
REQUIRED_ARRAYS = tuple(name for name in CHUNK_ARRAYS if _SCHEMA[name].required)


def _read_arrays(value) -> tuple | None:
    if value is None:
        return None
    if (type(value) is not list or not all(type(v) is str for v in value) or len(set(value)) != len(value)
            or not set(REQUIRED_ARRAYS) <= set(value) <= set(CHUNK_ARRAYS)):
        raise ProtocolError("bad_settings", f"settings.arrays must list {', '.join(REQUIRED_ARRAYS)}, and may add "
                            f"any of {', '.join(CHUNK_ARRAYS[len(REQUIRED_ARRAYS):])}, each once; got {value!r:.200}")
    return tuple(value)


@dataclass(frozen=True)
class ActorSettings:
    env: dict
    steps_per_message: int
    send_window: int
    seed: int
    game_timeout_s: float
    games: int = 1
    arrays: tuple | None = None  # None: as the network's head implies (protocol 3's first actors did so)
    priority_gamma: float = 0.99  # the discount of the priorities an actor computes (arrays lists "priorities")
    actor_seed: int | None = None  # the seed the learner gave this actor (None: by the process's index)
    version: int = SETTINGS_VERSION

    def to_wire(self) -> dict:
        out = {"version": self.version, "env": dict(self.env), "steps_per_message": self.steps_per_message,
               "send_window": self.send_window, "seed": self.seed, "game_timeout_s": float(self.game_timeout_s),
               "games": self.games, "priority_gamma": float(self.priority_gamma)}
        if self.arrays is not None:
            out["arrays"] = list(self.arrays)
        if self.actor_seed is not None:
            out["actor_seed"] = self.actor_seed
        return out

    def seed_of(self, index: int) -> int:
        """The seed actor process `index` of a supervisor plays with (its game j: that plus
        1000003 * j): the one the learner gave it, or, from an older learner, one by its index."""
        return self.seed + 1000 * (index + 1) if self.actor_seed is None else self.actor_seed


def read_settings(data) -> tuple[ActorSettings, list]:
    """(settings, names of the fields ignored) of a welcome's `settings` map; raises
    ProtocolError("bad_settings") for a map this reader cannot act on."""
    if not isinstance(data, dict):
        raise ProtocolError("bad_settings", "settings must be a map")
    version = data.get("version")
    if type(version) is not int or version != SETTINGS_VERSION:
        raise ProtocolError("bad_settings", f"settings version {version!r}; this actor reads version "
                            f"{SETTINGS_VERSION}: upgrade it to join this learner")
    if not isinstance(data.get("env"), dict):
        raise ProtocolError("bad_settings", "settings.env must be a map")
    values = {}
    fields = {**{k: (*v, None) for k, v in FIELDS.items()}, **OPTIONAL}
    for name, (kind, lo, hi, default) in fields.items():
        v = data.get(name, default)
        if v is None and name in OPTIONAL and default is None:  # absent, and no default stands in for it
            values[name] = None
            continue
        if kind is float and type(v) is int:
            v = float(v)
        if type(v) is not kind or not lo <= v <= hi:
            raise ProtocolError("bad_settings", f"settings.{name} must be a {kind.__name__} in [{lo}, {hi}], got {v!r:.80}")
        values[name] = v
    values["arrays"] = _read_arrays(data.get("arrays"))
    ignored = sorted(str(k)[:64] for k in data if k not in fields and k not in ("version", "env", "arrays"))
    return ActorSettings(env=dict(data["env"]), version=version, **values), ignored

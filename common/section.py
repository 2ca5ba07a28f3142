"""The machinery every config section is made of: a field with its help, bounds and choices
(opt), the Section base class whose values can be set until its Config is frozen, the list a
frozen section's list fields become, and a section's values as a plain dict. What a setting that
cannot be used raises is a ConfigError, whose message says what to change."""
from __future__ import annotations

from dataclasses import field, fields


class ConfigError(ValueError):
    """A config file or flag that cannot be used; the message says what to change."""


def opt(default, help: str, choices=None, min=None, max=None, required: bool = False):
    kw = {"default_factory": lambda: list(default)} if isinstance(default, list) else {"default": default}
    return field(metadata={"help": help, "choices": choices, "min": min, "max": max, "required": required}, **kw)


READ_ONLY = "settings are read-only once the learner is composed"


class Section:
    """What every config section derives from: a dataclass of opt(...) fields, whose values
    can be set until the Config holding it is frozen (Config.freeze); then every setattr is a
    ConfigError, and so is changing a list field in place."""

    _frozen = ""  # the section's name once its Config is frozen

    def __setattr__(self, name: str, value) -> None:
        if self._frozen:
            raise ConfigError(f"{READ_ONLY}: {self._frozen}.{name} cannot be set (change a copy, "
                              "Config.thawed_copy(), before composing)")
        object.__setattr__(self, name, value)

    def __delattr__(self, name: str) -> None:
        if self._frozen:
            raise ConfigError(f"{READ_ONLY}: {self._frozen}.{name} cannot be deleted")
        object.__delattr__(self, name)


class FrozenList(list):
    """A list field of a frozen section: read as a list, changed by nothing."""

    def _refuse(self, *args, **kwargs):
        raise ConfigError(f"{READ_ONLY}: a list setting cannot change in place")

    append = extend = insert = remove = pop = clear = sort = reverse = _refuse
    __setitem__ = __delitem__ = __iadd__ = __imul__ = _refuse

    def __reduce_ex__(self, protocol):  # copy.deepcopy: a frozen list again, made without appending
        return FrozenList, (list(self),)



def values_of(section) -> dict:
    """A section's values as a plain dict (lists as new lists, also of a frozen section)."""
    return {f.name: list(v) if isinstance(v := getattr(section, f.name), list) else v
            for f in fields(section)}

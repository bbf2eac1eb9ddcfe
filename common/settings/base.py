"""What every settings section is: strict types, no unknown keys, ranges in the annotations.

msgspec Structs, converted with strict=True: a config value that only looks like a number
(`watchdog_s: 0,5`, `"2"`) or a boolean (`yes`) is a mistake to name, not a value to guess at; an
integer is still a number. A Struct's constructor does not check its values: settings come from
`common.config` (load, section, validate), which converts and checks them.
"""
from __future__ import annotations

from typing import Annotated

import msgspec
from msgspec import Meta


class Section(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """A settings section: every field has a type, a unit in its name or description, and a range."""


class Mismatch(ValueError):
    """A rule between settings broken (raised in __post_init__); `key` is the setting it names first,
    relative to the section that checks it."""

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(f"{key}|{message}")  # msgspec keeps only the text: the key rides along in it


Positive = Annotated[float, Meta(gt=0)]
SpeedLimits = tuple[Positive, Positive, Positive, Positive]

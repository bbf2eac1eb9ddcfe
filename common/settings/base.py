"""What every settings section is: strict types, no unknown keys, finite numbers.

Strict, because a config value that only looks like a number (`watchdog_s: 0,5`, `"2"`) or a
boolean (`yes`) is a mistake to name, not a value to guess at; an integer is still a number.
"""
from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field


class Section(BaseModel):
    """A settings section: every field has a type, a unit in its name or description, and a range."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True,
                              validate_default=False)


def setting(default: Any, description: str, **limits: Any) -> Any:
    """A field: its default, what it means with its unit, and its range (gt, ge, lt, le)."""
    return Field(default, description=description, **limits)


def _listed_as_tuple(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value  # YAML and JSON have lists, not tuples


Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Fraction = Annotated[float, Field(ge=0, le=1)]
SpeedLimits = Annotated[tuple[Positive, Positive, Positive, Positive], BeforeValidator(_listed_as_tuple)]

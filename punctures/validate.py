"""Small checks shared by every configuration dataclass.

They raise `InvalidInput` naming the field and the allowed range, so each config class
validates itself in `__post_init__` and a YAML loader gets the same messages for free.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from punctures.errors import InvalidInput

T = TypeVar("T")


def check_range(
    field: str,
    value: float,
    low: float,
    high: float,
    *,
    low_inclusive: bool = True,
    unit: str = "",
) -> float:
    """Return `value` as a float if it lies in the range, else raise naming the range."""
    if isinstance(value, bool):  # float(True) is 1.0: a YAML `true` is never a quantity
        raise InvalidInput(field, f"expected a number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InvalidInput(field, f"expected a number, got {value!r}") from None
    above_low = x >= low if low_inclusive else x > low
    if not (math.isfinite(x) and above_low and x <= high):
        bracket = "[" if low_inclusive else "("
        suffix = f" {unit}" if unit else ""
        raise InvalidInput(
            field, f"{value!r} is outside the allowed range {bracket}{low:g}, {high:g}]{suffix}"
        )
    return x


def check_int(field: str, value: Any, low: int, high: int) -> int:
    """Return `value` as an int if it is a whole number in [low, high]."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value:
        raise InvalidInput(field, f"expected a whole number in [{low}, {high}], got {value!r}")
    if not low <= int(value) <= high:
        raise InvalidInput(field, f"{value!r} is outside the allowed range [{low}, {high}]")
    return int(value)


def from_mapping(cls: type[T], data: Any, where: str) -> T:
    """Build dataclass `cls` from a mapping, refusing fields it does not have.

    `where` prefixes field names in errors (for example `protocol`), so a YAML file's
    mistake is reported as `protocol.delay_msec: unknown field; known fields: ...`.
    """
    if not isinstance(data, Mapping):
        raise InvalidInput(where, f"expected a mapping of fields, got {type(data).__name__}")
    known = [f.name for f in dataclasses.fields(cls) if f.init]  # type: ignore[arg-type]
    for key in data:
        if key not in known:
            raise InvalidInput(f"{where}.{key}", f"unknown field; known fields: {', '.join(known)}")
    try:
        return cls(**data)
    except InvalidInput as err:
        if err.field.startswith(f"{where}."):
            raise
        raise InvalidInput(f"{where}.{err.field}", err.message) from None


def check_output_dir(option: str, path: Path) -> Path:
    """Check, before any work is done, that a command can write the folder `path`: new or
    empty (so nothing earlier is overwritten) and creatable. Nothing is created here, so
    a command refused later leaves nothing behind."""
    if path.exists() and not path.is_dir():
        raise InvalidInput(option, f"{path} is a file; give a new or empty folder")
    if path.is_dir() and any(path.iterdir()):
        raise InvalidInput(option, f"{path} is not empty; give a new or empty folder")
    parent = path.absolute()
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise InvalidInput(option, f"cannot create {path}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InvalidInput(option, f"cannot create {path}: {parent} is not writable")
    return path

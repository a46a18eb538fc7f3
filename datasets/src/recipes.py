"""Recipes: which episodes a dataset holds, the window kept, and how it is split.

A recipe is a YAML file or a built-in name (`dataset1`, `dataset2`, `dataset3`,
`severity`, in `datasets/builtin/`). Every field is validated and unknown fields are
refused with the list of known ones, because a misspelt field that is silently ignored
would build a different dataset than the one asked for. The format is documented in
docs/datasets.md.

    name: dataset1
    description: ...
    license: cc-by-4.0
    select:    {protocols: [localisation], chambers: [1, 2, 3, 4, 5, 6, 7],
                labels: [working, punctured], contact: false, other_failed: []}
    window:    {anchor: inflate_start, before_ms: 100, length_ms: 1000}
    splits:    {ratios: {train: 0.7, test: 0.3}, stratify: [chamber, label], seed: 0}
    require:   {min_per_class: {working: 682, punctured: 706}}
    parameters: {paper_thresh: 0.4}   # free-form, carried to the catalog and the split files
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from punctures.errors import InvalidInput
from punctures.recorder.kinds import MAX_CHAMBERS
from punctures.validate import check_int, check_range, from_mapping
from punctures.yamlio import load_yaml

BUILTIN_RECIPES = ("dataset1", "dataset2", "dataset3", "severity")
ANCHORS = ("inflate_start", "episode_start")
STRATIFY_KEYS = ("chamber", "label", "diameter_mm", "contact", "protocol", "campaign")
NAME_RE = re.compile(r"^[a-z0-9][a-z0-9._-]{0,63}$")
SPLIT_RE = re.compile(r"^[a-z][a-z0-9_]{0,31}$")
MAX_WINDOW_MS = 60_000.0


def _tuple(field_name: str, value: Any, kind: type, allowed: tuple | None = None) -> tuple:
    items = value if isinstance(value, (list, tuple)) else [value]
    out = []
    for item in items:
        if kind is float and isinstance(item, int) and not isinstance(item, bool):
            item = float(item)
        if not isinstance(item, kind) or (isinstance(item, bool) and kind is not bool):
            raise InvalidInput(field_name, f"{item!r} is not a {kind.__name__}")
        if allowed is not None and item not in allowed:
            raise InvalidInput(field_name, f"{item!r} is not one of {', '.join(map(str, allowed))}")
        out.append(item)
    return tuple(out)


def _nonempty(field_name: str, value: Any, kind: type, allowed: tuple | None = None) -> tuple:
    """A selection list; `[]` would select no episode at all, which is always a mistake."""
    out = _tuple(field_name, value, kind, allowed)
    if not out:
        raise InvalidInput(field_name, "an empty list selects no episode; omit it to select any")
    return out


@dataclass(frozen=True)
class Selection:
    """Which episodes, by their labels. An omitted or null field selects any value; an
    empty list is refused (it would select nothing), except `other_failed: []`, which
    means "no other chamber punctured"."""

    protocols: tuple[str, ...] | None = ()  # () or null: any
    chambers: tuple[int, ...] | None = None  # null: any chamber of the recording's actuator
    labels: tuple[str, ...] | None = ("working", "punctured")
    contact: bool | None = None
    # chambers punctured besides the one under test: [] none, [3, 5] exactly these,
    # null any
    other_failed: tuple[int, ...] | None = None
    diameters_mm: tuple[float, ...] | None = None
    campaigns: tuple[str, ...] | None = None
    imu_rate_hz: float | None = None  # null: every episode must share one rate

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if self.protocols is None:
            set_(self, "protocols", ())
        elif self.protocols != ():
            set_(self, "protocols", _nonempty("protocols", self.protocols, str))
        if self.chambers is not None:
            chambers = _nonempty("chambers", self.chambers, int)
            for c in chambers:
                check_int("chambers", c, 1, MAX_CHAMBERS)
            set_(self, "chambers", chambers)
        labels = ("working", "punctured")
        if self.labels is not None:
            labels = _nonempty("labels", self.labels, str, labels)
        set_(self, "labels", labels)
        if self.contact is not None and not isinstance(self.contact, bool):
            raise InvalidInput("contact", f"expected true, false or null, got {self.contact!r}")
        if self.other_failed is not None:
            other = _tuple("other_failed", self.other_failed, int)
            for c in other:
                check_int("other_failed", c, 1, MAX_CHAMBERS)
            set_(self, "other_failed", tuple(sorted(other)))
        if self.diameters_mm is not None:
            ds = _nonempty("diameters_mm", self.diameters_mm, float)
            for d in ds:
                check_range("diameters_mm", d, 0.0, 5.0, unit="mm")
            set_(self, "diameters_mm", ds)
        if self.campaigns is not None:
            set_(self, "campaigns", _nonempty("campaigns", self.campaigns, str))
        if self.imu_rate_hz is not None:
            check_range("imu_rate_hz", self.imu_rate_hz, 0.0, 100_000.0, low_inclusive=False)

    def matches(self, labels: dict[str, Any], rate_hz: float) -> bool:
        assert self.labels is not None  # set by __post_init__
        chamber = int(labels["chamber"])
        if self.protocols and labels["protocol"] not in self.protocols:
            return False
        if self.chambers is not None and chamber not in self.chambers:
            return False
        if labels["state"] not in self.labels:
            return False
        if self.contact is not None and bool(labels["contact"]) != self.contact:
            return False
        if self.other_failed is not None:
            other = tuple(sorted(int(c) for c in labels["failed_chambers"] if c != chamber))
            if other != self.other_failed:
                return False
        if self.diameters_mm is not None and not any(
            math.isclose(float(labels["puncture_diameter_mm"]), d, abs_tol=1e-6)
            for d in self.diameters_mm
        ):
            return False
        if self.campaigns is not None and labels["campaign"] not in self.campaigns:
            return False
        return self.imu_rate_hz is None or math.isclose(rate_hz, self.imu_rate_hz)


@dataclass(frozen=True)
class Window:
    """The part of each episode kept: `length_ms` from `before_ms` ahead of the anchor.

    `inflate_start` is the chamber under test's first inlet opening as the rig executed
    it (its valve event), so the window follows the perturbation, not a nominal schedule.
    """

    anchor: str = "inflate_start"
    before_ms: float = 100.0
    length_ms: float = 1000.0

    def __post_init__(self) -> None:
        if self.anchor not in ANCHORS:
            raise InvalidInput("anchor", f"{self.anchor!r} is not one of {', '.join(ANCHORS)}")
        check_range("before_ms", self.before_ms, -MAX_WINDOW_MS, MAX_WINDOW_MS, unit="ms")
        check_range("length_ms", self.length_ms, 0, MAX_WINDOW_MS, low_inclusive=False, unit="ms")
        object.__setattr__(self, "before_ms", float(self.before_ms))
        object.__setattr__(self, "length_ms", float(self.length_ms))

    def samples(self, rate_hz: float) -> int:
        """L, the IMU samples of every window at `rate_hz`: `length_ms` worth, at least one.
        A window is a count of samples, not a span of time, so every row of a split has
        the same length (a dropped sample moves the window's end, never its length)."""
        return max(1, round(self.length_ms * rate_hz / 1000.0))


@dataclass(frozen=True)
class SplitPolicy:
    """Split ratios, stratified by label fields, seeded (see `splits.assign`)."""

    ratios: dict[str, float] = field(default_factory=lambda: {"train": 0.7, "test": 0.3})
    stratify: tuple[str, ...] = ("chamber", "label")
    seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.ratios, dict) or not self.ratios:
            raise InvalidInput("ratios", "expected a mapping of split name to fraction")
        clean: dict[str, float] = {}
        for name, value in self.ratios.items():
            if not isinstance(name, str) or not SPLIT_RE.fullmatch(name):
                raise InvalidInput("ratios", f"{name!r} is not a split name (a-z, 0-9, _)")
            clean[name] = check_range(f"ratios.{name}", value, 0.0, 1.0, low_inclusive=False)
        if not math.isclose(sum(clean.values()), 1.0, abs_tol=1e-9):
            raise InvalidInput("ratios", f"fractions add up to {sum(clean.values()):g}, not 1")
        object.__setattr__(self, "ratios", clean)
        object.__setattr__(
            self, "stratify", _tuple("stratify", self.stratify or (), str, STRATIFY_KEYS)
        )
        object.__setattr__(self, "seed", check_int("seed", self.seed, 0, 2**63 - 1))


@dataclass(frozen=True)
class Requirements:
    """What the built dataset must hold, else the build fails (exit 1) and says so."""

    min_episodes: int = 1
    min_per_class: dict[str, int] = field(default_factory=dict)
    max_dropped_samples: int | None = None  # per episode; more and it is left out

    def __post_init__(self) -> None:
        check_int("min_episodes", self.min_episodes, 0, 10**9)
        if not isinstance(self.min_per_class, dict):
            raise InvalidInput("min_per_class", "expected a mapping of label to count")
        for k, v in self.min_per_class.items():
            if k not in ("working", "punctured"):
                raise InvalidInput("min_per_class", f"{k!r} is not working or punctured")
            check_int(f"min_per_class.{k}", v, 0, 10**9)
        if self.max_dropped_samples is not None:
            check_int("max_dropped_samples", self.max_dropped_samples, 0, 10**9)


@dataclass(frozen=True)
class Recipe:
    name: str
    description: str = ""
    license: str = "other"
    select: Selection = field(default_factory=Selection)
    window: Window = field(default_factory=Window)
    splits: SplitPolicy = field(default_factory=SplitPolicy)
    require: Requirements = field(default_factory=Requirements)
    parameters: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_name("name", self.name)
        for key in ("description", "license"):
            if not isinstance(getattr(self, key), str):
                raise InvalidInput(key, f"expected text, got {getattr(self, key)!r}")
        if not isinstance(self.parameters, dict):
            raise InvalidInput("parameters", "expected a mapping")
        try:
            json.dumps(self.parameters, sort_keys=True)
        except (TypeError, ValueError):
            raise InvalidInput(
                "parameters", "values must be plain numbers, text, lists or mappings"
            ) from None

    def to_dict(self) -> dict[str, Any]:
        """The recipe with every default filled in, as plain data (lists, not tuples)."""
        return json.loads(json.dumps(asdict(self)))

    def sha256(self) -> str:
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def check_name(field_name: str, name: Any) -> str:
    if not isinstance(name, str) or not NAME_RE.fullmatch(name):
        raise InvalidInput(
            field_name,
            f"{name!r} is not a dataset name: lower-case letters, digits, '.', '_' or '-', "
            "starting with a letter or digit, at most 64",
        )
    return name


_PARTS = {"select": Selection, "window": Window, "splits": SplitPolicy, "require": Requirements}


def parse_recipe(data: Any, source: str = "recipe") -> Recipe:
    """Validate a recipe's content (a YAML mapping); errors name `source` and the field."""
    if not isinstance(data, dict):
        raise InvalidInput(source, "expected a mapping with name, select, window, splits")
    known = ("name", "description", "license", *_PARTS, "parameters")
    for key in data:
        if key not in known:
            raise InvalidInput(
                f"{source}: {key}", f"unknown field; known fields: {', '.join(known)}"
            )
    if "name" not in data:
        raise InvalidInput(f"{source}: name", "missing; give the recipe a name")
    kwargs = dict(data)
    try:
        for key, cls in _PARTS.items():
            if key in kwargs:
                kwargs[key] = from_mapping(cls, kwargs[key] if kwargs[key] is not None else {}, key)
        return Recipe(**kwargs)
    except InvalidInput as err:
        raise InvalidInput(f"{source}: {err.field}", err.message) from None


def builtin_recipe_text(name: str) -> str:
    return (resources.files("punctures.datasets") / "builtin" / f"{name}.yaml").read_text("utf-8")


def load_recipe(spec: str | Path) -> Recipe:
    """A recipe from a built-in name or a YAML file."""
    spec = str(spec)
    if spec in BUILTIN_RECIPES:
        import yaml

        return parse_recipe(yaml.safe_load(builtin_recipe_text(spec)), spec)
    path = Path(spec)
    if not path.exists() and not spec.endswith((".yaml", ".yml")):
        raise InvalidInput(
            "RECIPE",
            f"{spec!r} is neither a built-in recipe ({', '.join(BUILTIN_RECIPES)}) nor a YAML file",
        )
    return parse_recipe(load_yaml(path), str(path))

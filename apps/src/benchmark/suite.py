"""Benchmark suites: the conditions a robustness benchmark scores, read from YAML.

A suite is a YAML file (or the built-in name `robustness`, in `benchmark/builtin/`):

    name: my-suite
    description: ...
    rig: sim:profile=paper-calibrated   # every campaign's rig unless a condition says
    seeds: [0, 1, 2]                    # or "0-2"; --seeds overrides
    fraction: 1.0                       # scale every campaign (like `reproduce --quick`)
    detectors: [ocsvm, autoencoder]     # default: every DetectorKind
    train_config: {folds: 5}            # TrainConfig fields besides detectors and seed
    training:                           # the nominal, Dataset 1-style training data
      plan: paper-dataset1              # built-in name, file, or an inline plan mapping
      recipe: dataset1                  # its `train` split is what every detector fits
      rig: sim:profile=paper-calibrated
    test_recipe: ...                    # how a condition's test split is built (default:
                                        # every localisation episode, one `test` split)
    conditions:
      - name: neighbours-punctured
        description: chambers 3 and 5 punctured, chamber 4 perturbed
        plan: paper-dataset2            # built-in name, file, or an inline plan mapping
        rig: sim:profile=paper-calibrated
        recipe: ...                     # default: the suite's test_recipe
        split: test
    timing: {...}                       # handed to punctures.apps.benchmark.timing

Every mistake is reported, each naming its field (`conditions[2].plan.blocks[0].chambers`),
in one line; nothing is recorded before the whole suite is valid. Files a suite names
(plans, recipes) are found beside the suite file.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

from punctures.datasets.recipes import BUILTIN_RECIPES, Recipe, load_recipe, parse_recipe
from punctures.errors import InvalidInput
from punctures.pipeline.kinds import DetectorKind
from punctures.pipeline.training import TrainConfig
from punctures.recorder.plans import BUILTIN_PLANS, Plan, load_plan, parse_plan
from punctures.recorder.rigs import is_simulated, rig_profile
from punctures.recorder.sweep import parse_seeds
from punctures.validate import check_range, from_mapping
from punctures.yamlio import load_yaml, parse_yaml

BUILTIN_SUITES = ("robustness",)
DEFAULT_RIG = "sim:profile=paper-calibrated"
SUITE_FIELDS = (
    "name",
    "description",
    "rig",
    "seeds",
    "fraction",
    "detectors",
    "train_config",
    "training",
    "test_recipe",
    "conditions",
    "timing",
)
CONDITION_FIELDS = ("name", "description", "plan", "rig", "recipe", "split")
TRAINING_FIELDS = ("plan", "recipe", "rig")
_NAME = re.compile(r"[a-z0-9][a-z0-9_-]{0,39}")
# The test split of a condition unless the suite says otherwise: every localisation
# episode of its campaign, whatever else is punctured and wherever the tip rests, with
# Dataset 1's window, all in one `test` split.
DEFAULT_TEST_RECIPE: dict[str, Any] = {
    "name": "benchmark-test",
    "description": "Every localisation episode of a benchmark condition's campaign.",
    "select": {"protocols": ["localisation"], "contact": None, "other_failed": None},
    "window": {"anchor": "inflate_start", "before_ms": 100, "length_ms": 1000},
    "splits": {"ratios": {"test": 1.0}, "stratify": ["chamber", "label"], "seed": 0},
    "require": {"min_episodes": 1},
}


class SuiteError(InvalidInput):
    """Every mistake found in a suite, reported together as one line."""

    def __init__(self, source: str, problems: list[str]) -> None:
        self.problems = problems
        count = f"{len(problems)} mistakes: " if len(problems) > 1 else ""
        super().__init__(source, count + "; ".join(problems) + " (fix the suite and run again)")


@dataclass(frozen=True)
class Campaign:
    """One campaign: a plan on a rig. The seed comes from the suite's seeds."""

    plan: Plan
    rig: str

    def key(self, seed: int) -> str:
        """The campaign's folder name: the same plan content, rig and seed, the same folder,
        so a benchmark reuses what any earlier one recorded."""
        profile = rig_profile(self.rig)
        text = json.dumps(
            {
                "plan": self.plan.sha256(),
                "rig": self.rig,
                "profile_sha256": profile.sha256 if profile else "",
                "seed": seed,
            },
            sort_keys=True,
        )
        digest = hashlib.sha256(text.encode()).hexdigest()[:12]
        slug = re.sub(r"[^a-z0-9]+", "-", self.plan.name.lower()).strip("-")[:40] or "plan"
        return f"{slug}-{digest}-seed{seed:04d}"

    def scaled(self, fraction: float) -> Campaign:
        if fraction >= 1.0:
            return self
        from punctures.apps.reproduce import scaled

        return replace(self, plan=scaled(self.plan, fraction))


@dataclass(frozen=True)
class Condition:
    """A named condition of the suite: its campaign and how its test split is built."""

    name: str
    description: str
    campaign: Campaign
    recipe: Recipe
    split: str = "test"


@dataclass(frozen=True)
class Training:
    """The nominal training data: a campaign and the recipe whose `train` split is fitted."""

    campaign: Campaign
    recipe: Recipe


@dataclass(frozen=True)
class Suite:
    name: str
    description: str
    seeds: tuple[int, ...]
    fraction: float
    train_config: TrainConfig  # seed 0; each run replaces it with its seed
    training: Training
    conditions: tuple[Condition, ...]
    timing: dict[str, Any] | None = None
    source: str = field(default="", compare=False)

    @property
    def detectors(self) -> tuple[str, ...]:
        return tuple(self.train_config.detectors)

    def to_dict(self) -> dict[str, Any]:
        """What the suite is, every default filled in: stored with the leaderboard."""

        def campaign(c: Campaign) -> dict[str, Any]:
            return {"plan": c.plan.name, "plan_sha256": c.plan.sha256(), "rig": c.rig}

        return {
            "name": self.name,
            "description": self.description,
            "seeds": list(self.seeds),
            "fraction": self.fraction,
            "detectors": [str(d) for d in self.detectors],
            "train_config": json.loads(json.dumps(replace(self.train_config, seed=0).to_dict())),
            "training": campaign(self.training.campaign)
            | {"recipe": self.training.recipe.name, "recipe_sha256": self.training.recipe.sha256()},
            "conditions": [
                {"name": c.name, "description": c.description}
                | campaign(c.campaign)
                | {"recipe": c.recipe.name, "recipe_sha256": c.recipe.sha256(), "split": c.split}
                for c in self.conditions
            ],
            "timing": self.timing,
        }


def _guard(problems: list[str], fn: Callable[..., Any], *args: Any) -> Any:
    """Run one check; a mistake is noted and None returned, so checking goes on."""
    try:
        return fn(*args)
    except InvalidInput as err:
        problems.append(str(err))
        return None


def _fraction(value: Any, where: str) -> float:
    return check_range(where, value, 0.0, 1.0, low_inclusive=False)


def _file(value: str, builtin: tuple[str, ...], base: Path | None) -> str:
    """A built-in name as it is; a file name relative to the suite's folder."""
    if value in builtin or base is None or Path(value).is_absolute():
        return value
    return str(base / value)


def _plan(value: Any, where: str, base: Path | None) -> Plan:
    """A built-in plan name, a plan file (beside the suite) or an inline plan mapping."""
    if isinstance(value, Mapping):
        try:
            return parse_plan(value, where).with_condition(None)
        except InvalidInput as err:
            raise InvalidInput(where, err.message) from None
    if not isinstance(value, str) or not value:
        raise InvalidInput(where, "expected a built-in plan name, a plan file or a plan mapping")
    try:
        return load_plan(_file(value, BUILTIN_PLANS, base)).with_condition(None)
    except InvalidInput as err:
        raise InvalidInput(where, str(err)) from None


def _recipe(value: Any, where: str, base: Path | None) -> Recipe:
    if isinstance(value, Mapping):
        try:
            return parse_recipe(dict(value), where)
        except InvalidInput as err:
            raise InvalidInput(err.field, err.message) from None
    if not isinstance(value, str) or not value:
        raise InvalidInput(where, "expected a built-in recipe name, a recipe file or a mapping")
    try:
        return load_recipe(_file(value, BUILTIN_RECIPES, base))
    except InvalidInput as err:
        raise InvalidInput(where, str(err)) from None


def _rig(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value:
        raise InvalidInput(where, f"expected a rig spec such as {DEFAULT_RIG}, got {value!r}")
    try:
        simulated = is_simulated(value)
        if simulated:
            rig_profile(value)
    except InvalidInput as err:
        raise InvalidInput(where, err.message) from None
    if not simulated:
        raise InvalidInput(
            where,
            f"{value!r} is not a simulated rig: a benchmark records its campaigns on "
            "simulated rigs (sim or sim:profile=NAME|FILE)",
        )
    return value


def _seeds(value: Any, where: str) -> tuple[int, ...]:
    if isinstance(value, bool):
        raise InvalidInput(where, f"expected seeds such as [0, 1] or '0-2', got {value!r}")
    if isinstance(value, int):
        value = str(value)
    elif isinstance(value, list) and all(
        isinstance(v, int) and not isinstance(v, bool) for v in value
    ):
        value = ",".join(str(v) for v in value)
    if not isinstance(value, str) or not value:
        raise InvalidInput(where, f"expected seeds such as [0, 1] or '0-2', got {value!r}")
    try:
        return parse_seeds(value)
    except InvalidInput as err:
        raise InvalidInput(where, err.message) from None


def _name(value: Any, where: str) -> str:
    if not isinstance(value, str) or not _NAME.fullmatch(value):
        raise InvalidInput(
            where, f"{value!r} is not a name: lower-case letters, digits, _ and -, at most 40"
        )
    return value


def _text(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise InvalidInput(where, f"expected text, got {value!r}")
    return value


def _train_config(value: Any, detectors: Any, where: str) -> TrainConfig:
    from punctures.apps.train_runs import train_config_from

    fields = dict(value) if isinstance(value, Mapping) else value
    if isinstance(fields, dict):
        for key in ("detectors", "seed"):
            if key in fields:
                fix = "the suite's `detectors`" if key == "detectors" else "the suite's `seeds`"
                raise InvalidInput(f"{where}.{key}", f"give it with {fix}, not here")
        fields["detectors"] = list(detectors)
    return train_config_from(fields, where)  # refuses `deployable: false` itself


def _detectors(value: Any, where: str) -> tuple[str, ...]:
    if value is None:
        return tuple(str(k) for k in DetectorKind)  # a kind added later joins by itself
    known = [str(k) for k in DetectorKind]
    if not isinstance(value, list) or not value:
        raise InvalidInput(where, f"expected a list of detector kinds from {', '.join(known)}")
    for v in value:
        if v not in known:
            raise InvalidInput(where, f"unknown detector {v!r}; known: {', '.join(known)}")
    if len(set(value)) < len(value):
        raise InvalidInput(where, "a detector is listed twice")
    return tuple(value)


def _unknown(
    data: Mapping[str, Any], known: tuple[str, ...], where: str, problems: list[str]
) -> None:
    for key in data:
        if key not in known:
            at = f"{where}.{key}" if where else str(key)
            problems.append(f"{at}: unknown field; known fields: {', '.join(known)}")


def parse_suite(data: Any, source: str = "suite", base: Path | None = None) -> Suite:
    """Validate a suite's content (a YAML mapping) and build it; `base` is the folder
    relative file names are found in."""
    if not isinstance(data, Mapping):
        raise SuiteError(source, [f"expected a mapping with {', '.join(SUITE_FIELDS)}"])
    problems: list[str] = []
    _unknown(data, SUITE_FIELDS, "", problems)
    name = None
    if "name" not in data:
        problems.append("name: missing; give the suite a name")
    else:
        name = _guard(problems, _name, data["name"], "name")
    description = _guard(problems, _text, data.get("description", ""), "description")
    rig = _guard(problems, _rig, data.get("rig", DEFAULT_RIG), "rig") or DEFAULT_RIG
    seeds = _guard(problems, _seeds, data.get("seeds", [0]), "seeds")
    fraction = _guard(problems, _fraction, data.get("fraction", 1.0), "fraction")
    detectors = _guard(problems, _detectors, data.get("detectors"), "detectors")
    config = None
    if detectors is not None:
        config = _guard(
            problems, _train_config, data.get("train_config"), detectors, "train_config"
        )

    raw_training = data.get("training", {})
    training = None
    if not isinstance(raw_training, Mapping):
        problems.append(f"training: expected a mapping with {', '.join(TRAINING_FIELDS)}")
    else:
        _unknown(raw_training, TRAINING_FIELDS, "training", problems)
        t_plan = _guard(
            problems, _plan, raw_training.get("plan", "paper-dataset1"), "training.plan", base
        )
        t_recipe = _guard(
            problems, _recipe, raw_training.get("recipe", "dataset1"), "training.recipe", base
        )
        t_rig = _guard(problems, _rig, raw_training.get("rig", rig), "training.rig")
        if t_recipe is not None and "train" not in t_recipe.splits.ratios:
            problems.append(
                f"training.recipe: {t_recipe.name} makes no `train` split; the detectors "
                "fit the train split of the training data"
            )
        elif None not in (t_plan, t_recipe, t_rig):
            training = Training(Campaign(t_plan, t_rig), t_recipe)

    test_recipe = _guard(
        problems, _recipe, data.get("test_recipe", DEFAULT_TEST_RECIPE), "test_recipe", base
    )
    conditions: list[Condition] = []
    raw_conditions = data.get("conditions")
    if not isinstance(raw_conditions, list) or not raw_conditions:
        problems.append("conditions: expected a list of at least one condition")
        raw_conditions = []
    for i, raw in enumerate(raw_conditions):
        where = f"conditions[{i}]"
        if not isinstance(raw, Mapping):
            problems.append(f"{where}: expected a mapping with {', '.join(CONDITION_FIELDS)}")
            continue
        before = len(problems)
        _unknown(raw, CONDITION_FIELDS, where, problems)
        c_name = None
        if "name" not in raw:
            problems.append(f"{where}.name: missing; give the condition a name")
        else:
            c_name = _guard(problems, _name, raw["name"], f"{where}.name")
        c_text = _guard(problems, _text, raw.get("description", ""), f"{where}.description")
        c_plan = None
        if "plan" not in raw:
            problems.append(
                f"{where}.plan: missing; give a built-in plan, a plan file or a mapping"
            )
        else:
            c_plan = _guard(problems, _plan, raw["plan"], f"{where}.plan", base)
        c_rig = _guard(problems, _rig, raw.get("rig", rig), f"{where}.rig")
        c_recipe = (
            _guard(problems, _recipe, raw["recipe"], f"{where}.recipe", base)
            if "recipe" in raw
            else test_recipe
        )
        split = _guard(problems, _text, raw.get("split", "test"), f"{where}.split")
        if c_recipe is not None and split is not None and split not in c_recipe.splits.ratios:
            problems.append(
                f"{where}.split: the recipe {c_recipe.name} makes no {split!r} split; "
                f"it makes {', '.join(c_recipe.splits.ratios)}"
            )
        if len(problems) == before:
            conditions.append(
                Condition(c_name, c_text, Campaign(c_plan, c_rig), c_recipe, split)  # type: ignore[arg-type]
            )
    names = [c.name for c in conditions]
    for dup in sorted({n for n in names if names.count(n) > 1}):
        problems.append(f"conditions: the name {dup!r} is used by more than one condition")
    timing = data.get("timing")
    if timing is not None:
        _guard(problems, timing_settings, timing)
    if problems:
        raise SuiteError(source, problems)
    assert training is not None and config is not None and seeds is not None
    return Suite(
        str(name),
        str(description),
        seeds,
        float(fraction),
        config,
        training,
        tuple(conditions),
        dict(timing) if timing is not None else None,
        source,
    )


TIMING_MODULE = "punctures.apps.benchmark.timing"


def timing_settings(data: Any) -> Any:
    """The sweep-timing study's settings (`timing.TimingSettings`) from a suite's
    `timing:` mapping; refused, naming the section, when this version has no study."""
    import importlib
    import importlib.util

    if not isinstance(data, Mapping):
        raise InvalidInput("timing", "expected a mapping of the sweep-timing study's settings")
    if importlib.util.find_spec(TIMING_MODULE) is None:
        raise InvalidInput(
            "timing",
            f"the sweep-timing study ({TIMING_MODULE}) is not in this version of the "
            "toolkit; remove the suite's `timing:` section",
        )
    module = importlib.import_module(TIMING_MODULE)
    fields = {k: tuple(map(_tuple, v)) if k == "groups" else _tuple(v) for k, v in data.items()}
    return from_mapping(module.TimingSettings, fields, "timing")


def _tuple(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def builtin_suite_text(name: str) -> str:
    return (resources.files("punctures.apps.benchmark") / "builtin" / f"{name}.yaml").read_text(
        "utf-8"
    )


def load_suite(spec: str | Path) -> Suite:
    """A suite from a built-in name or a YAML file, validated."""
    spec = str(spec)
    if spec in BUILTIN_SUITES:
        return parse_suite(parse_yaml(builtin_suite_text(spec), spec), spec)
    path = Path(spec)
    if not path.exists() and not spec.endswith((".yaml", ".yml")):
        raise InvalidInput(
            "SUITE",
            f"{spec!r} is neither a built-in suite ({', '.join(BUILTIN_SUITES)}) nor a YAML file",
        )
    return parse_suite(load_yaml(path), str(path), path.parent)

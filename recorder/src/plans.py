"""Campaign plans: which episodes to record, under which conditions, in which order.

A plan is a YAML file (or a built-in name) with blocks. A block is one physical condition
of the actuator (punctured chambers and their hole diameters, tip contact) set up once by
a person on a real rig, with the prompt that tells them how; inside a block the listed
chambers are perturbed `repetitions` times each. The order inside a block is
`interleaved` (1, 2, ..., 7, 1, 2, ...), `shuffled` (a seeded permutation) or `sequential`
(all of chamber 1, then 2, ...). Interleaving or shuffling keeps slow drift (temperature,
sensor bias, silicone creep) from lining up with the chamber label. Blocks run in the
listed order, because a puncture cannot be undone.

    name: my-campaign
    protocol: localisation        # built-in name, or a mapping (`base:` plus overrides)
    order: interleaved            # default for every block
    shuffle_seed: 0               # seeds `shuffled`; part of the plan, so resume is exact
    blocks:
      - name: punctured-3
        condition: {punctures: {3: 1.06}, contact: false}   # omitted: --puncture/--contact
                                   # simulated rig only: elastomer, puncture_growth,
                                   # tip_load, contact_motion, temperature, imu_mount
                                   # (recorder/src/conditions.py, docs/simulator.md)
        chambers: [3]              # or a single number
        repetitions: 50            # or {chamber: count}
        prompt: "Puncture chamber 3 with the 1.06 mm needle, then press Enter"

Validation happens before anything runs and reports every mistake found, each naming its
field (`blocks[2].chambers`) and what is allowed.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from punctures.errors import InvalidInput
from punctures.recorder.conditions import Condition
from punctures.recorder.kinds import MAX_CHAMBERS
from punctures.recorder.protocols import Protocol, get_protocol
from punctures.validate import check_int
from punctures.yamlio import dump_yaml, load_yaml

BUILTIN_PLANS = (
    "paper-dataset1",
    "paper-dataset2",
    "paper-dataset3",
    "paper-severity",
    "calibration",
)
ORDERS = ("interleaved", "shuffled", "sequential")
MAX_REPETITIONS = 100_000
MAX_EPISODES = 1_000_000  # a plan beyond this is a typo, not a campaign (> 2 weeks of rig time)
PLAN_FIELDS = ("name", "description", "protocol", "order", "shuffle_seed", "blocks")
BLOCK_FIELDS = ("name", "condition", "chambers", "repetitions", "protocol", "order", "prompt")


class PlanError(InvalidInput):
    """Every mistake found in a plan, reported together as one line."""

    def __init__(self, source: str, problems: list[str]) -> None:
        self.problems = problems
        count = f"{len(problems)} mistakes: " if len(problems) > 1 else ""
        super().__init__(source, count + "; ".join(problems) + " (fix the plan and run again)")


@dataclass(frozen=True)
class Block:
    """One condition of the actuator and the episodes recorded under it."""

    name: str
    condition: Condition | None  # None: the condition given on the command line
    chambers: tuple[int, ...]
    repetitions: dict[int, int]  # chamber -> episodes
    protocol: Protocol
    order: str
    prompt: str

    @property
    def count(self) -> int:
        return sum(self.repetitions.values())


@dataclass(frozen=True)
class PlannedEpisode:
    """One episode of the plan with every label it will be recorded with."""

    episode_id: int  # position in the campaign, 0-based; also the simulator's episode key
    block: int  # 0-based block index
    block_name: str
    protocol: Protocol
    chamber: int
    condition: Condition
    repetition: int  # 1-based: the k-th episode of this chamber in this block

    @property
    def diameter_mm(self) -> float:
        return self.condition.diameter_mm(self.chamber)

    @property
    def state(self) -> str:
        """'punctured' when the chamber under test has a hole, else 'working'."""
        return "punctured" if self.diameter_mm > 0 else "working"


@dataclass(frozen=True)
class Plan:
    """A validated campaign plan (see the module docstring for the file format)."""

    name: str
    description: str
    order: str
    shuffle_seed: int
    blocks: tuple[Block, ...]
    source: str = field(default="", compare=False)

    @property
    def count(self) -> int:
        return sum(b.count for b in self.blocks)

    def with_condition(self, condition: Condition | None) -> Plan:
        """Fill blocks that set no condition with `condition` (the CLI's), or intact."""
        blocks = tuple(
            b if b.condition is not None else _replace_condition(b, condition or Condition())
            for b in self.blocks
        )
        return Plan(self.name, self.description, self.order, self.shuffle_seed, blocks, self.source)

    def check_actuator(self, n_chambers: int, rig: str) -> Plan:
        """This plan, when every chamber it perturbs or punctures is one of the
        `n_chambers` of the rig `rig` it is about to run on; else `PlanError` naming the
        block and the rig's count, before anything is recorded."""
        problems = []
        for i, block in enumerate(self.blocks):
            punctured = block.condition.failed_chambers if block.condition else ()
            for field_name, chambers in (("chambers", block.chambers), ("condition", punctured)):
                missing = [str(c) for c in chambers if c > n_chambers]
                if missing:
                    problems.append(
                        f"blocks[{i}].{field_name}: chamber {', '.join(missing)} does not exist "
                        f"on the rig {rig}, whose actuator has {n_chambers} chambers "
                        f"(1 to {n_chambers})"
                    )
        if problems:
            raise PlanError(self.source or self.name, problems)
        return self

    @property
    def open_conditions(self) -> int:
        """How many blocks take their condition from the command line."""
        return sum(b.condition is None for b in self.blocks)

    def episodes(self) -> list[PlannedEpisode]:
        """Every planned episode, in recording order; ids are positions in this list."""
        out: list[PlannedEpisode] = []
        for bi, block in enumerate(self.blocks):
            condition = block.condition or Condition()
            items = [
                (chamber, rep)
                for chamber in block.chambers
                for rep in range(1, block.repetitions[chamber] + 1)
            ]
            if block.order != "sequential":
                # round robin: repetition 1 of every chamber, then repetition 2, ...
                items.sort(key=lambda cr: (cr[1], block.chambers.index(cr[0])))
            if block.order == "shuffled":
                import numpy as np  # here: `punctures record --help` needs the plan names only

                rng = np.random.default_rng([self.shuffle_seed, bi])
                items = [items[i] for i in rng.permutation(len(items))]
            for position, (chamber, rep) in enumerate(items):
                applied = condition.at(position, len(items))
                out.append(
                    PlannedEpisode(len(out), bi, block.name, block.protocol, chamber, applied, rep)
                )
        return out

    def simulator_only(self) -> list[str]:
        """`blocks[i].condition.NAME` for every option only the simulated rig can apply."""
        return [
            f"blocks[{i}].condition.{name}"
            for i, b in enumerate(self.blocks)
            if b.condition is not None
            for name in b.condition.simulator_only
        ]

    def to_dict(self) -> dict[str, Any]:
        """The plan with every default filled in: what is saved beside the recordings."""
        return {
            "name": self.name,
            "description": self.description,
            "order": self.order,
            "shuffle_seed": self.shuffle_seed,
            "blocks": [
                {
                    "name": b.name,
                    **({"condition": b.condition.to_dict()} if b.condition is not None else {}),
                    "chambers": list(b.chambers),
                    "repetitions": dict(b.repetitions),
                    "protocol": b.protocol.to_dict(),
                    "order": b.order,
                    "prompt": b.prompt,
                }
                for b in self.blocks
            ],
        }

    def to_yaml(self) -> str:
        return dump_yaml(self.to_dict())

    def sha256(self) -> str:
        """Identity of the plan's content (not of its file's formatting)."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def _replace_condition(block: Block, condition: Condition) -> Block:
    prompt = block.prompt or default_prompt(condition)
    return Block(
        block.name,
        condition,
        block.chambers,
        block.repetitions,
        block.protocol,
        block.order,
        prompt,
    )


def default_prompt(condition: Condition) -> str:
    """What a person must do to set `condition` up, said plainly."""
    steps = [
        f"puncture chamber {c} with the {d:.2f} mm needle" for c, d in condition.punctures.items()
    ]
    if not steps:
        steps.append("make sure every chamber is intact")
    steps.append("rest the tip on the fixed object" if condition.contact else "keep the tip free")
    text = ", ".join(steps)
    return text[0].upper() + text[1:] + ", then press Enter"


def _chambers(value: Any, where: str) -> tuple[int, ...]:
    items = value if isinstance(value, list) else [value]
    if not items:
        raise InvalidInput(where, f"expected at least one chamber, 1 to {MAX_CHAMBERS}")
    out: list[int] = []
    for item in items:
        if isinstance(item, bool) or not isinstance(item, int):
            raise InvalidInput(where, f"{item!r} is not a chamber number (1 to {MAX_CHAMBERS})")
        if not 1 <= item <= MAX_CHAMBERS:
            raise InvalidInput(
                where, f"chamber {item} does not exist; an actuator has at most {MAX_CHAMBERS}"
            )
        if item in out:
            raise InvalidInput(where, f"chamber {item} is listed twice")
        out.append(item)
    return tuple(out)


def _repetitions(value: Any, chambers: tuple[int, ...], where: str) -> dict[int, int]:
    def count(v: Any, at: str) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise InvalidInput(at, f"expected a whole number of episodes, got {v!r}")
        if not 1 <= v <= MAX_REPETITIONS:
            raise InvalidInput(at, f"{v} episodes is impossible; expected 1 to {MAX_REPETITIONS:,}")
        return v

    if isinstance(value, Mapping):
        out: dict[int, int] = {}
        for key, v in value.items():
            if key not in chambers:
                raise InvalidInput(
                    f"{where}.{key}",
                    f"chamber {key!r} is not in this block's chambers {list(chambers)}",
                )
            out[int(key)] = count(v, f"{where}.{key}")
        missing = [c for c in chambers if c not in out]
        if missing:
            raise InvalidInput(where, f"no count for chamber(s) {missing}")
        return out
    n = count(value, where)
    return dict.fromkeys(chambers, n)


def _order(value: Any, where: str) -> str:
    if value not in ORDERS:
        raise InvalidInput(where, f"{value!r} is not one of {', '.join(ORDERS)}")
    return str(value)


def _text(value: Any, where: str, empty_ok: bool = True) -> str:
    if not isinstance(value, str) or (not empty_ok and not value.strip()):
        raise InvalidInput(
            where, f"expected {'a' if empty_ok else 'a non-empty'} text, got {value!r}"
        )
    return value


def _guard(problems: list[str], fn: Any, *args: Any) -> Any:
    """Run one check; a mistake is noted and None returned, so checking goes on."""
    try:
        return fn(*args)
    except InvalidInput as err:
        problems.append(str(err))
        return None


def parse_plan(data: Any, source: str = "plan") -> Plan:
    """Validate a plan's content (a YAML file's mapping) and build it."""
    if not isinstance(data, Mapping):
        raise PlanError(source, [f"expected a mapping with {', '.join(PLAN_FIELDS)}"])
    problems: list[str] = []
    for key in data:
        if key not in PLAN_FIELDS:
            problems.append(f"{key}: unknown field; known fields: {', '.join(PLAN_FIELDS)}")
    name = _guard(problems, _text, data.get("name"), "name", False) if "name" in data else None
    if "name" not in data:
        problems.append("name: missing; give the campaign a name")
    description = _guard(problems, _text, data.get("description", ""), "description")
    order = _guard(problems, _order, data.get("order", "interleaved"), "order")
    seed = _guard(problems, check_int, "shuffle_seed", data.get("shuffle_seed", 0), 0, 2**63 - 1)
    default_protocol = None
    if "protocol" in data:
        default_protocol = _guard(problems, _protocol, data["protocol"], "protocol")
    raw_blocks = data.get("blocks")
    blocks: list[Block] = []
    if not isinstance(raw_blocks, list) or not raw_blocks:
        problems.append("blocks: expected a list of at least one block")
        raw_blocks = []
    for i, raw in enumerate(raw_blocks):
        block = _block(raw, f"blocks[{i}]", default_protocol, order or "interleaved", problems)
        if block is not None:
            blocks.append(block)
    names = [b.name for b in blocks]
    for dup in sorted({n for n in names if names.count(n) > 1}):
        problems.append(f"blocks: the name {dup!r} is used by more than one block")
    total = sum(b.count for b in blocks)
    if total > MAX_EPISODES:
        problems.append(
            f"blocks: {total:,} episodes in all is impossible; at most {MAX_EPISODES:,}"
        )
    if problems:
        raise PlanError(source, problems)
    return Plan(str(name), str(description), str(order), int(seed), tuple(blocks), source)


def _protocol(value: Any, where: str) -> Protocol:
    try:
        return get_protocol(value)
    except InvalidInput as err:
        field_name = err.field if err.field.startswith("protocol") else f"protocol.{err.field}"
        raise InvalidInput(where + field_name[len("protocol") :], err.message) from None


def _block(
    raw: Any, where: str, default_protocol: Protocol | None, default_order: str, problems: list[str]
) -> Block | None:
    if not isinstance(raw, Mapping):
        problems.append(f"{where}: expected a mapping with {', '.join(BLOCK_FIELDS)}")
        return None
    before = len(problems)
    for key in raw:
        if key not in BLOCK_FIELDS:
            problems.append(
                f"{where}.{key}: unknown field; known fields: {', '.join(BLOCK_FIELDS)}"
            )
    name = _guard(problems, _text, raw.get("name", where), f"{where}.name", False)
    condition = None
    if "condition" in raw:
        condition = _guard(problems, Condition.from_dict, raw["condition"], f"{where}.condition")
    chambers = None
    if "chambers" not in raw:
        problems.append(
            f"{where}.chambers: missing; list the chambers to perturb (1 to {MAX_CHAMBERS})"
        )
    else:
        chambers = _guard(problems, _chambers, raw["chambers"], f"{where}.chambers")
    repetitions = None
    if "repetitions" not in raw:
        problems.append(f"{where}.repetitions: missing; give the episodes per chamber")
    elif chambers is not None:
        repetitions = _guard(
            problems, _repetitions, raw["repetitions"], chambers, f"{where}.repetitions"
        )
    if "protocol" in raw:
        protocol = _guard(problems, _protocol, raw["protocol"], f"{where}.protocol")
    elif default_protocol is not None:
        protocol = default_protocol
    else:
        protocol = _guard(problems, _protocol, "localisation", f"{where}.protocol")
    order = _guard(problems, _order, raw.get("order", default_order), f"{where}.order")
    prompt = _guard(problems, _text, raw.get("prompt", ""), f"{where}.prompt")
    if len(problems) > before:
        return None
    if not prompt and condition is not None:
        prompt = default_prompt(condition)
    return Block(str(name), condition, chambers, repetitions, protocol, order, prompt)  # type: ignore[arg-type]


def builtin_plan_text(name: str) -> str:
    return (resources.files("punctures.recorder") / "builtin" / f"{name}.yaml").read_text("utf-8")


def load_plan(spec: str | Path) -> Plan:
    """A plan from a built-in name or a YAML file, validated."""
    spec = str(spec)
    if spec in BUILTIN_PLANS:
        import yaml

        return parse_plan(yaml.safe_load(builtin_plan_text(spec)), spec)
    path = Path(spec)
    if not path.exists() and not spec.endswith((".yaml", ".yml")):
        raise InvalidInput(
            "PLAN",
            f"{spec!r} is neither a built-in plan ({', '.join(BUILTIN_PLANS)}) nor a YAML file",
        )
    return parse_plan(load_yaml(path), str(path))

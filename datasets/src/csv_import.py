"""`datasets import-csv`: data recorded elsewhere, as a campaign folder of MCAP files.

Another lab's logger or the paper's published CSV files enter the same path as our own
recordings: this writes a campaign folder (`session-0001.mcap`, `campaign.yaml`,
`plan.yaml` holding the mapping) through the recorder's `SessionWriter`, so the dataset
build, the viewer and `recordings check` read it like any recording. The mapping YAML
(docs/datasets.md) says which files, which columns and units, the time base, and where
each label comes from:

    campaign: other-lab-2024
    rig_id: other-lab
    files: "**/*.csv"              # glob below the mapping file's folder (or `root`)
    episodes: per_file             # or {column: trial}: one file, many episodes
    time: {column: time_ms, unit: ms}   # or rate_hz: 500 with no time column
    columns:
      accel_x: {column: ax, unit: g}    # m/s^2 | g | mg
      gyro_x: {column: gx, unit: deg/s} # rad/s | deg/s
      ...
    labels:
      chamber: {path: 'chamber(\\d+)'}  # or {column: ch} or {value: 3}
      state: {path: '(working|punctured)'}
      diameter_mm: {value: 1.06}       # of punctured episodes; 0 for working ones
      contact: {value: false}
    protocol: localisation         # for the protocol label and nominal valve events
    valves: nominal                # or {inlet: COLUMN, exhaust: COLUMN} (0/1 states)

Signals are stored as integer counts with a fixed fine scale (1e-5 m/s^2, 1e-6 rad/s per
count), so the SI values round-trip to that resolution.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from punctures.errors import InvalidInput
from punctures.recorder.conditions import Condition
from punctures.recorder.kinds import N_CHAMBERS, VALVE_LABELS, Valve
from punctures.recorder.plans import PlannedEpisode
from punctures.recorder.protocols import Protocol, get_protocol
from punctures.recorder.rig import ImuConfig, RigDescription
from punctures.recorder.session import SessionInfo, SessionWriter
from punctures.recorder.streams import EpisodeStream, ImuSamples, ValveEvents
from punctures.validate import check_output_dir
from punctures.yamlio import dump_yaml, load_yaml

ACCEL_SCALE = 1e-5  # m/s^2 per count
GYRO_SCALE = 1e-6  # rad/s per count
G = 9.80665
UNITS = {
    "accel": {"m/s^2": 1.0, "g": G, "mg": G * 1e-3},
    "gyro": {"rad/s": 1.0, "deg/s": np.pi / 180.0, "mrad/s": 1e-3},
}
TIME_UNITS = {"s": 1e9, "ms": 1e6, "us": 1e3, "ns": 1.0}
SIGNALS = ("accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z")
LABELS = ("chamber", "state", "diameter_mm", "contact", "repetition")
MAPPING_FIELDS = (
    "campaign", "rig_id", "root", "files", "episodes", "time", "rate_hz", "columns",
    "labels", "protocol", "valves", "description",
)  # fmt: skip
EPISODE_GAP_NS = 1_000_000_000


class _ImportedImu(ImuConfig):
    """An IMU of another lab: any output rate, not only the MPU-6050's 1 kHz / N."""

    def __post_init__(self) -> None:
        if not self.rate_hz or self.rate_hz <= 0:
            raise InvalidInput("rate_hz", f"{self.rate_hz!r} is not a positive rate in Hz")


@dataclass(frozen=True)
class LabelRule:
    """Where one label comes from: a constant, a column, or a regex on the file path."""

    value: Any = None
    column: str | None = None
    path: str | None = None
    map: dict[str, Any] | None = None


@dataclass(frozen=True)
class Mapping:
    source: Path  # the mapping file
    text: str
    campaign: str
    rig_id: str
    root: Path
    files: str
    episodes_column: str | None
    time_column: str | None
    time_scale_ns: float
    rate_hz: float | None
    columns: dict[str, tuple[str, float]]  # signal -> (CSV column, factor to SI)
    labels: dict[str, LabelRule]
    protocol: Protocol
    valves: dict[str, str] | None  # None: nominal from the protocol


def _need(data: dict, key: str, where: str) -> Any:
    if key not in data:
        raise InvalidInput(f"{where}.{key}", "missing")
    return data[key]


def load_mapping(path: Path) -> Mapping:
    """Read and validate a mapping YAML (see the module docstring)."""
    data = load_yaml(path)
    where = str(path)
    if not isinstance(data, dict):
        raise InvalidInput(where, "expected a mapping with campaign, files, columns, labels")
    for key in data:
        if key not in MAPPING_FIELDS:
            raise InvalidInput(
                f"{where}: {key}", f"unknown field; known fields: {', '.join(MAPPING_FIELDS)}"
            )
    columns: dict[str, tuple[str, float]] = {}
    raw_cols = _need(data, "columns", where)
    if not isinstance(raw_cols, dict):
        raise InvalidInput(f"{where}: columns", "expected signal: {column, unit}")
    for sig, spec in raw_cols.items():
        if sig not in SIGNALS:
            raise InvalidInput(
                f"{where}: columns.{sig}", f"unknown signal; known: {', '.join(SIGNALS)}"
            )
        if not isinstance(spec, dict) or "column" not in spec:
            raise InvalidInput(f"{where}: columns.{sig}", "expected {column: NAME, unit: UNIT}")
        kind = sig.split("_")[0]
        unit = spec.get("unit", "m/s^2" if kind == "accel" else "rad/s")
        if unit not in UNITS[kind]:
            raise InvalidInput(
                f"{where}: columns.{sig}.unit", f"{unit!r} is not one of {', '.join(UNITS[kind])}"
            )
        columns[sig] = (str(spec["column"]), UNITS[kind][unit])
    missing = [s for s in SIGNALS if s not in columns]
    if missing:
        raise InvalidInput(f"{where}: columns", f"no column for {', '.join(missing)}")
    time = data.get("time")
    rate = data.get("rate_hz")
    if (time is None) == (rate is None):
        raise InvalidInput(f"{where}: time", "give either time: {column, unit} or rate_hz")
    time_col, scale = None, 1e9
    if time is not None:
        if not isinstance(time, dict) or "column" not in time:
            raise InvalidInput(f"{where}: time", "expected {column: NAME, unit: s|ms|us|ns}")
        unit = time.get("unit", "s")
        if unit not in TIME_UNITS:
            raise InvalidInput(
                f"{where}: time.unit", f"{unit!r} is not one of {', '.join(TIME_UNITS)}"
            )
        time_col, scale = str(time["column"]), TIME_UNITS[unit]
    if rate is not None and (
        isinstance(rate, bool) or not isinstance(rate, (int, float)) or rate <= 0
    ):
        raise InvalidInput(f"{where}: rate_hz", f"{rate!r} is not a positive rate in Hz")
    labels: dict[str, LabelRule] = {}
    raw_labels = _need(data, "labels", where)
    if not isinstance(raw_labels, dict):
        raise InvalidInput(f"{where}: labels", "expected label: {value|column|path}")
    for key, spec in raw_labels.items():
        if key not in LABELS:
            raise InvalidInput(
                f"{where}: labels.{key}", f"unknown label; known: {', '.join(LABELS)}"
            )
        if not isinstance(spec, dict) or not spec or set(spec) - {"value", "column", "path", "map"}:
            raise InvalidInput(
                f"{where}: labels.{key}",
                "expected one of {value: X}, {column: NAME}, {path: REGEX} (plus map)",
            )
        if spec.get("path") is not None:
            try:
                re.compile(spec["path"])
            except re.error as err:
                raise InvalidInput(
                    f"{where}: labels.{key}.path", f"not a regular expression: {err}"
                ) from None
        labels[key] = LabelRule(**spec)
    for key in ("chamber", "state"):
        if key not in labels:
            raise InvalidInput(
                f"{where}: labels.{key}", "missing; every episode needs a chamber and a state"
            )
    episodes = data.get("episodes", "per_file")
    ep_col = None
    if episodes != "per_file":
        if not isinstance(episodes, dict) or "column" not in episodes:
            raise InvalidInput(f"{where}: episodes", "expected per_file or {column: NAME}")
        ep_col = str(episodes["column"])
    valves = data.get("valves", "nominal")
    if valves != "nominal" and (not isinstance(valves, dict) or set(valves) != set(VALVE_LABELS)):
        raise InvalidInput(
            f"{where}: valves", "expected nominal or {inlet: COLUMN, exhaust: COLUMN}"
        )
    try:
        protocol = get_protocol(data.get("protocol", "localisation"))
    except InvalidInput as err:
        raise InvalidInput(f"{where}: {err.field}", err.message) from None
    campaign = _need(data, "campaign", where)
    if not isinstance(campaign, str) or not re.match(r"^[A-Za-z0-9][A-Za-z0-9._-]*$", campaign):
        raise InvalidInput(
            f"{where}: campaign", f"{campaign!r} is not a name (letters, digits, . _ -)"
        )
    root = path.parent / str(data.get("root", "."))
    return Mapping(
        source=path,
        text=path.read_text("utf-8"),
        campaign=campaign,
        rig_id=str(data.get("rig_id", "imported")),
        root=root,
        files=str(_need(data, "files", where)),
        episodes_column=ep_col,
        time_column=time_col,
        time_scale_ns=scale,
        rate_hz=float(rate) if rate is not None else None,
        columns=columns,
        labels=labels,
        protocol=protocol,
        valves=None if valves == "nominal" else {k: str(v) for k, v in valves.items()},
    )


@dataclass
class ImportResult:
    out: Path
    files: int
    episodes: int
    by_label: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "out": str(self.out),
            "files": self.files,
            "episodes": self.episodes,
            "by_label": self.by_label,
        }


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    import pyarrow.csv as pacsv

    try:
        table = pacsv.read_csv(path)
    except Exception as err:  # pyarrow raises ArrowInvalid and others for a bad CSV
        raise InvalidInput(
            str(path), f"not a readable CSV file: {str(err).splitlines()[0]}"
        ) from None
    return {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}


def _column(table: dict[str, np.ndarray], name: str, path: Path) -> np.ndarray:
    if name not in table:
        raise InvalidInput(str(path), f"column {name!r} not found; the file has {', '.join(table)}")
    return table[name]


def _numeric(values: np.ndarray, name: str, path: Path) -> np.ndarray:
    try:
        out = values.astype(np.float64)
    except (TypeError, ValueError):
        raise InvalidInput(str(path), f"column {name!r} is not numeric") from None
    if not np.all(np.isfinite(out)):
        raise InvalidInput(str(path), f"column {name!r} has empty or non-finite values")
    return out


def _label(
    rule: LabelRule, key: str, table: dict[str, np.ndarray], rows: np.ndarray, rel: str, path: Path
) -> Any:
    if rule.column is not None:
        values = _column(table, rule.column, path)[rows]
        first = values[0]
        if np.any(values != first):
            raise InvalidInput(
                str(path), f"label column {rule.column!r} changes within one episode"
            )
        value: Any = first.item() if hasattr(first, "item") else first
    elif rule.path is not None:
        m = re.search(rule.path, rel)
        if not m:
            raise InvalidInput(
                str(path), f"labels.{key}: the path {rel!r} does not match {rule.path!r}"
            )
        value = m.group(1) if m.groups() else m.group(0)
    else:
        value = rule.value
    if rule.map is not None:
        if str(value) not in {str(k) for k in rule.map}:
            raise InvalidInput(
                str(path),
                f"labels.{key}: {value!r} is not in its map ({', '.join(map(str, rule.map))})",
            )
        value = {str(k): v for k, v in rule.map.items()}[str(value)]
    return value


def _episodes_of(mapping: Mapping, path: Path, rel: str) -> list[dict[str, Any]]:
    table = _read_csv(path)
    n = len(next(iter(table.values()))) if table else 0
    if n == 0:
        raise InvalidInput(str(path), "the CSV file has no rows")
    if mapping.episodes_column is None:
        groups = [np.arange(n)]
    else:
        col = _column(table, mapping.episodes_column, path)
        _, first = np.unique(col, return_index=True)
        groups = [np.flatnonzero(col == col[i]) for i in sorted(first)]
    out = []
    for rows in groups:
        labels = {k: _label(r, k, table, rows, rel, path) for k, r in mapping.labels.items()}
        signals = {
            s: _numeric(_column(table, c, path)[rows], c, path) * f
            for s, (c, f) in mapping.columns.items()
        }
        if mapping.time_column is not None:
            t = _numeric(_column(table, mapping.time_column, path)[rows], mapping.time_column, path)
            t_ns = np.rint((t - t[0]) * mapping.time_scale_ns).astype(np.int64)
        else:
            t_ns = np.rint(np.arange(len(rows)) * (1e9 / mapping.rate_hz)).astype(np.int64)
        valves = None
        if mapping.valves is not None:
            valves = {
                k: _numeric(_column(table, c, path)[rows], c, path) > 0.5
                for k, c in mapping.valves.items()
            }
        out.append(
            {"labels": labels, "signals": signals, "t_ns": t_ns, "valves": valves, "file": rel}
        )
    return out


def _condition(labels: dict[str, Any], where: str) -> tuple[int, Condition]:
    try:
        chamber = int(labels["chamber"])
    except (TypeError, ValueError):
        raise InvalidInput(
            where, f"chamber {labels['chamber']!r} is not a number 1-{N_CHAMBERS}"
        ) from None
    state = str(labels["state"]).strip().lower()
    if state not in ("working", "punctured"):
        raise InvalidInput(
            where, f"state {labels['state']!r} is not working or punctured (use labels.state.map)"
        )
    contact = labels.get("contact", False)
    if isinstance(contact, str):
        contact = contact.strip().lower() in ("1", "true", "yes")
    if state == "punctured":
        if "diameter_mm" not in labels:
            raise InvalidInput(
                where, "a punctured episode needs labels.diameter_mm (the hole size)"
            )
        d = float(labels["diameter_mm"])
        return chamber, Condition(punctures={chamber: d}, contact=bool(contact))
    return chamber, Condition(punctures={}, contact=bool(contact))


def import_csv(mapping: Mapping, out: Path) -> ImportResult:
    """Convert the mapping's CSV files into the campaign folder `out` (must be new)."""
    check_output_dir("--out", out)
    files = sorted(p for p in mapping.root.glob(mapping.files) if p.is_file())
    if not files:
        raise InvalidInput(
            f"{mapping.source}: files", f"no file matches {mapping.files!r} in {mapping.root}"
        )
    episodes = []
    for path in files:
        episodes += _episodes_of(mapping, path, path.relative_to(mapping.root).as_posix())
    digest = hashlib.sha256(mapping.text.encode())
    for path in files:
        digest.update(path.read_bytes())
    rates = []
    for ep in episodes:
        dt = np.diff(ep["t_ns"])
        if len(dt) == 0 or np.any(dt <= 0):
            raise InvalidInput(ep["file"], "the time column is not strictly increasing")
        rates.append(1e9 / float(np.median(dt)))
    rate = mapping.rate_hz or float(np.round(np.median(rates), 3))
    rig = RigDescription(
        rig_id=mapping.rig_id,
        kind="import",
        version=f"import-csv mapping {mapping.source.name}",
        imu=_ImportedImu(rate_hz=rate),
        parameters={
            "accel_scale": ACCEL_SCALE,
            "gyro_scale": GYRO_SCALE,
            "mapping": mapping.source.name,
        },
    )
    campaign_id = digest.hexdigest()[:16]
    info = SessionInfo(
        campaign=mapping.campaign,
        campaign_id=campaign_id,
        plan_sha256=hashlib.sha256(mapping.text.encode()).hexdigest(),
        plan_yaml=mapping.text,
        session=1,
        first_episode=0,
        planned_episodes=len(episodes),
        seed=0,
        rig=f"import:{mapping.rig_id}",
        realtime=False,
        software_version=_version(),
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.import-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    by_label: dict[str, int] = {}
    try:
        writer = SessionWriter(
            tmp / "session-0001.mcap", info, rig, with_pressure=False, with_force=False
        )
        clock = 0
        reps: dict[tuple[int, str], int] = {}
        try:
            for i, ep in enumerate(episodes):
                chamber, cond = _condition(ep["labels"], f"{ep['file']}")
                state = "punctured" if cond.diameter_mm(chamber) > 0 else "working"
                rep = reps[(chamber, state)] = reps.get((chamber, state), 0) + 1
                if "repetition" in ep["labels"]:
                    rep = int(ep["labels"]["repetition"])
                stream = _stream(mapping, ep, chamber, cond, clock)
                planned = PlannedEpisode(
                    i, 0, mapping.campaign, mapping.protocol, chamber, cond, rep
                )
                writer.write_episode(stream, planned)
                clock = stream.end_ns + EPISODE_GAP_NS
                by_label[state] = by_label.get(state, 0) + 1
        except BaseException:
            writer.abandon()
            raise
        writer.close()
        (tmp / "plan.yaml").write_text(mapping.text, encoding="utf-8")
        manifest = {
            "format": "punctures-campaign/1",
            "plan": f"import-csv:{mapping.source.name}",
            "plan_sha256": info.plan_sha256,
            "seed": 0,
            "rig": info.rig,
            "episodes": len(episodes),
            "campaign_id": campaign_id,
        }
        (tmp / "campaign.yaml").write_text(dump_yaml(manifest), encoding="utf-8")
        if out.exists():
            out.rmdir()
        os.rename(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return ImportResult(out, len(files), len(episodes), by_label)


def _stream(
    mapping: Mapping, ep: dict[str, Any], chamber: int, cond: Condition, clock: int
) -> EpisodeStream:
    t_ns = ep["t_ns"] + clock
    sig = ep["signals"]
    accel = np.column_stack([sig[f"accel_{a}"] for a in "xyz"])
    gyro = np.column_stack([sig[f"gyro_{a}"] for a in "xyz"])
    n = len(t_ns)
    imu = ImuSamples(
        t_ns=t_ns,
        seq=np.arange(n, dtype=np.uint32),
        accel_counts=np.rint(accel / ACCEL_SCALE).astype(np.int32),
        gyro_counts=np.rint(gyro / GYRO_SCALE).astype(np.int32),
        accel_scale=ACCEL_SCALE,
        gyro_scale=GYRO_SCALE,
    )
    if ep["valves"] is None:
        times, kinds, opens = [], [], []
        for cmd in mapping.protocol.commands:
            for at, is_open in ((cmd.start_ms, True), (cmd.start_ms + cmd.duration_ms, False)):
                times.append(clock + round(at * 1e6))
                kinds.append(cmd.valve)
                opens.append(is_open)
    else:
        times, kinds, opens = [], [], []
        for kind in Valve:
            state = ep["valves"][kind.label]
            change = np.flatnonzero(np.diff(state.astype(np.int8)) != 0) + 1
            if state[0]:
                change = np.concatenate(([0], change))
            for k in change:
                times.append(int(t_ns[k]))
                kinds.append(kind)
                opens.append(bool(state[k]))
    order = np.argsort(np.asarray(times, np.int64), kind="stable")
    valves = ValveEvents(
        t_ns=np.asarray(times, np.int64)[order],
        chamber=np.full(len(times), chamber, np.uint8),
        valve=np.asarray(kinds, np.uint8)[order],
        is_open=np.asarray(opens, bool)[order],
    )
    end = max(int(t_ns[-1]), clock + round(mapping.protocol.duration_ms * 1e6))
    return EpisodeStream(mapping.protocol, chamber, cond, clock, end, valves, imu)


def _version() -> str:
    from punctures import __version__

    return __version__

"""What a fit reads of recorded campaigns: the intact, free-hanging episodes as arrays.

A fit compares the simulator with the rig on the same protocol and conditions, so it
takes the episodes of one protocol with every chamber intact and the tip free (the
`calibration` plan records only those; a paper campaign's punctured and contact
episodes, and those under the simulator's options of docs/simulator.md section 12, are
left out and counted). Their IMU samples become SI traces of one length, their pressure
samples (when recorded) kPa gauge of every chamber. Everything that makes
the episodes incomparable is refused here, before any simulation: another protocol or
IMU configuration, episodes without their samples, too few repetitions of a chamber to
estimate a spread.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from punctures.errors import InvalidInput
from punctures.recorder import mcap_format as fmt
from punctures.recorder import messages as msg
from punctures.recorder.campaign_dir import session_files
from punctures.recorder.payloads import decode_fixed
from punctures.recorder.protocols import Protocol
from punctures.recorder.rig import ImuConfig
from punctures.recorder.session_reader import SessionRead, read_session

# The fewest repetitions of each chamber a fit accepts: the spread across repetitions is
# what the episode-to-episode variation is estimated from, and a variance from fewer
# than four values is too rough to tell one source of variation from another.
MIN_REPETITIONS = 4


@dataclass(frozen=True)
class Recorded:
    """The intact, free-hanging episodes of one protocol, in recording order."""

    protocol: Protocol
    imu: ImuConfig
    n_chambers: int
    nominal_pressure_kpa: float
    chamber: np.ndarray  # (E,) 1-based chamber under test
    start_s: np.ndarray  # (E,) episode start on the rig clock
    imu_si: np.ndarray  # (E, T, 6): accel x y z (m/s^2), gyro x y z (rad/s), sensor frame
    pressure_rate_hz: float | None  # None: no pressure recorded
    pressure_kpa: np.ndarray | None  # (E, P, K) gauge, every chamber
    sources: tuple[str, ...]  # the files read
    left_out: int  # punctured, contact or simulator-option episodes (not the fit's condition)
    incomplete: int = 0  # episodes left out for missing samples

    @property
    def episodes(self) -> int:
        return len(self.chamber)

    @property
    def has_pressure(self) -> bool:
        return self.pressure_kpa is not None

    @property
    def chambers_recorded(self) -> tuple[int, ...]:
        """The chambers tested in the recordings, in order."""
        return tuple(int(c) for c in np.unique(self.chamber))

    def repetitions(self) -> dict[int, int]:
        """Episodes per recorded chamber."""
        return {c: int(np.sum(self.chamber == c)) for c in self.chambers_recorded}


def read_recordings(paths: Sequence[str | Path]) -> Recorded:
    """Read campaign folders and session files into one `Recorded` (module docstring)."""
    if not paths:
        raise InvalidInput("RECORDINGS", "give at least one campaign folder or session file")
    files: list[Path] = []
    for given in paths:
        files += _session_files(Path(given))
    episodes: list[_Episode] = []
    left_out = 0
    for path in files:
        found, skipped = _read_file(path)
        episodes += found
        left_out += skipped
    if not episodes:
        raise InvalidInput(
            "RECORDINGS",
            f"no complete episode with every chamber intact and the tip free in "
            f"{len(files)} file(s) ({left_out} of other conditions); record the "
            "`calibration` plan",
        )
    return _assemble(episodes, tuple(str(f) for f in files), left_out)


@dataclass(frozen=True)
class _Episode:
    source: str
    protocol: Protocol
    imu: ImuConfig
    n_chambers: int
    nominal_pressure_kpa: float
    pressure_rate_hz: float | None
    chamber: int
    start_s: float
    imu_si: np.ndarray  # (T, 6)
    pressure_kpa: np.ndarray | None  # (P, K)


def _session_files(path: Path) -> list[Path]:
    if path.is_dir():
        files = session_files(path)
        if not files:
            raise InvalidInput(
                str(path), "holds no session files (session-NNNN.mcap); give a campaign folder"
            )
        return files
    if path.is_file():
        return [path]
    raise InvalidInput(str(path), "no such file or folder; give a campaign folder or .mcap file")


def _read_file(path: Path) -> tuple[list[_Episode], int]:
    try:
        session = read_session(path)
    except (OSError, ValueError) as err:
        raise InvalidInput(str(path), f"cannot be read ({err}); check the file") from err
    if not session.scan.is_mcap or fmt.METADATA_RIG not in session.scan.metadata:
        raise InvalidInput(
            str(path), "is not a recording of this toolkit (no rig description); check the file"
        )
    rig = json.loads(session.scan.metadata[fmt.METADATA_RIG]["description_json"])
    imu = ImuConfig(**rig["imu"])
    n_chambers = int(rig["n_chambers"])
    samples = _Samples(session, n_chambers)
    found: list[_Episode] = []
    skipped = 0
    for ep in session.episodes:
        if not ep.complete:
            continue
        labels = ep.labels
        applied = json.loads(labels.get("condition_json") or "{}")
        options = set(applied) - {"punctures", "contact"}  # the simulator's (section 12)
        if labels["failed_chambers"] or labels["contact"] or options:
            skipped += 1
            continue
        protocol = Protocol.from_dict(json.loads(labels["protocol_json"]))
        start, end = int(labels["start_ns"]), int(labels["end_ns"])
        found.append(
            _Episode(
                source=str(path),
                protocol=protocol,
                imu=imu,
                n_chambers=n_chambers,
                nominal_pressure_kpa=float(rig["nominal_pressure_kpa"]),
                pressure_rate_hz=rig["pressure_rate_hz"] if protocol.record_pressure else None,
                chamber=int(labels["chamber"]),
                start_s=start * 1e-9,
                imu_si=samples.imu(start, end),
                pressure_kpa=samples.pressure(start, end) if protocol.record_pressure else None,
            )
        )
    return found, skipped


class _Samples:
    """A file's IMU and pressure samples, decoded once, cut by episode."""

    def __init__(self, session: SessionRead, n_chambers: int) -> None:
        imu = session.channel(fmt.TOPIC_IMU)
        self.imu_t = imu.log_time if imu is not None else np.zeros(0, np.int64)
        dec = decode_fixed(imu, msg.IMU).values  # episodes with undecodable rows are skipped
        accel = np.stack([dec[f"accel_{a}"] for a in "xyz"], axis=-1) * dec["accel_scale"][:, None]
        gyro = np.stack([dec[f"gyro_{a}"] for a in "xyz"], axis=-1) * dec["gyro_scale"][:, None]
        self.imu_values = np.concatenate([accel, gyro], axis=-1)
        pressure = session.channel(fmt.TOPIC_PRESSURE)
        self.p_t = pressure.log_time if pressure is not None else np.zeros(0, np.int64)
        dec_p = decode_fixed(pressure, msg.pressure_layout(n_chambers)).values
        self.p_values = (dec_p["counts"] - dec_p["offset_counts"][:, None]) * dec_p["scale_kpa"][
            :, None
        ]

    def imu(self, start: int, end: int) -> np.ndarray:
        lo, hi = np.searchsorted(self.imu_t, [start, end], side="left")
        return np.asarray(self.imu_values[lo:hi], dtype=float)

    def pressure(self, start: int, end: int) -> np.ndarray:
        lo, hi = np.searchsorted(self.p_t, [start, end], side="left")
        return np.asarray(self.p_values[lo:hi], dtype=float)


def _assemble(episodes: list[_Episode], sources: tuple[str, ...], left_out: int) -> Recorded:
    first = episodes[0]
    for ep in episodes[1:]:
        _same("protocol", first.protocol, ep.protocol, first.source, ep.source)
        _same("IMU configuration", first.imu, ep.imu, first.source, ep.source)
        _same("chamber count", first.n_chambers, ep.n_chambers, first.source, ep.source)
        _same(
            "pre-inflation pressure",
            first.nominal_pressure_kpa,
            ep.nominal_pressure_kpa,
            first.source,
            ep.source,
        )
        _same(
            "pressure sensors", first.pressure_rate_hz, ep.pressure_rate_hz, first.source, ep.source
        )
    # An episode that lost samples (a serial link's dropped frame) is left out, counted.
    n_imu = round(first.protocol.duration_ms * 1e-3 * first.imu.rate_hz)
    n_p = 0
    if first.pressure_rate_hz is not None:
        n_p = int(first.protocol.duration_ms * 1e-3 * first.pressure_rate_hz)
    whole = [
        ep
        for ep in episodes
        if len(ep.imu_si) == n_imu
        and (ep.pressure_kpa is None or len(ep.pressure_kpa) == n_p)
        and (ep.pressure_kpa is not None) == (first.pressure_rate_hz is not None)
    ]
    if not whole:
        raise InvalidInput(
            "RECORDINGS",
            f"no episode holds its {n_imu} IMU samples ({first.protocol.duration_ms:g} ms at "
            f"{first.imu.rate_hz:g} Hz); run `punctures recordings check`",
        )
    pressure: np.ndarray | None = None
    if first.pressure_rate_hz is not None:
        pressure = np.stack([ep.pressure_kpa for ep in whole if ep.pressure_kpa is not None])
    rec = Recorded(
        protocol=first.protocol,
        imu=first.imu,
        n_chambers=first.n_chambers,
        nominal_pressure_kpa=first.nominal_pressure_kpa,
        chamber=np.array([ep.chamber for ep in whole]),
        start_s=np.array([ep.start_s for ep in whole]),
        imu_si=np.stack([ep.imu_si for ep in whole]),
        pressure_rate_hz=first.pressure_rate_hz,
        pressure_kpa=pressure,
        sources=sources,
        left_out=left_out,
        incomplete=len(episodes) - len(whole),
    )
    few = {c: n for c, n in rec.repetitions().items() if n < MIN_REPETITIONS}
    if few:
        listed = ", ".join(f"chamber {c}: {n}" for c, n in few.items())
        raise InvalidInput(
            "RECORDINGS",
            f"too few repetitions to estimate a spread ({listed}; at least {MIN_REPETITIONS} "
            "per chamber); record the `calibration` plan",
        )
    return rec


def _same(what: str, a: Any, b: Any, source_a: str, source_b: str) -> None:
    if a != b:
        raise InvalidInput(
            "RECORDINGS",
            f"recordings of another {what}: {source_a} has {_show(a)}, {source_b} has "
            f"{_show(b)}; fit the recordings of one protocol and rig setting at a time",
        )


def _show(value: Any) -> str:
    if isinstance(value, Protocol):
        return f"protocol {value.name!r}"
    if isinstance(value, ImuConfig):
        return f"IMU {value.rate_hz:g} Hz, DLPF {value.dlpf_hz} Hz"
    return repr(value)

"""Episodes out of MCAP session files, with the recorder's own reader.

Only complete episodes are shown (closed by their END boundary, every announced message
present and decodable): a fragment cut by a crash is either superseded by a later
session's copy or is not an episode at all (docs/recording-format.md). An episode complete
in two files (a campaign recorded twice into one folder) is shown from neither: which copy
is right is not the viewer's to guess; the notes say so. Values are converted to SI with the
scales each message carries by `recorder.units`, the conversion the datasets stage uses.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from punctures.errors import InvalidInput
from punctures.recorder import mcap_format as fmt
from punctures.recorder import messages as msg
from punctures.recorder import units
from punctures.recorder.campaign_dir import session_files
from punctures.recorder.payloads import decode_fixed, layout_of
from punctures.recorder.session_reader import SessionRead, read_session, recording_chambers
from punctures.viewer.model import Episode

VALVE_KIND_OF_ENUM = {n: v.label for v, n in msg.VALVE_PROTO.items()}


def recording_files(folder: Path) -> list[Path]:
    """A campaign folder's session files in recording order, else the folder's MCAP files,
    else the session files of every campaign folder inside it (the `recordings/` folder
    of `punctures reproduce`)."""
    files = session_files(folder) or sorted(folder.glob("*.mcap"))
    return files or session_files(folder, depth=1)


def read_recordings(paths: list[Path]) -> tuple[list[Episode], list[str]]:
    """Complete episodes of the files, and notes on what is not shown and why."""
    by_key: dict[tuple[str, int], Episode] = {}
    found_in: dict[tuple[str, int], list[str]] = {}
    notes: list[str] = []
    for path in paths:
        try:
            session = read_session(path)
        except InvalidInput:
            raise
        except Exception as err:  # the MCAP reader raises several kinds on a non-MCAP file
            raise InvalidInput(str(path), f"not a readable MCAP recording ({err})") from None
        if not session.scan.is_mcap:
            why = "; ".join(p.text for p in session.scan.problems)
            raise InvalidInput(str(path), f"{why}; give an MCAP recording")
        if session.version is not None:
            raise InvalidInput(str(path), session.version.text)
        episodes, skipped = _episodes(session)
        if skipped:
            notes.append(f"{path.name}: {len(skipped)} incomplete episode(s) not shown")
            notes += [f"{path.name}: episode {i} not shown: {why}" for i, why in skipped[:5]]
        for ep in episodes:
            key = (ep.labels.get("campaign", ""), int(ep.labels["episode_id"]))
            by_key[key] = ep
            found_in.setdefault(key, []).append(path.name)
    for key, names in sorted(found_in.items()):
        if len(names) > 1:
            del by_key[key]
            notes.append(
                f"episode {key[1]} of {key[0]!r} not shown: it is complete in "
                f"{len(names)} files ({', '.join(names)}); `punctures recordings check` "
                "the folder"
            )
    return [by_key[k] for k in sorted(by_key, key=lambda k: (k[0], k[1]))], notes


def _window(t: np.ndarray, start: int, end: int) -> slice:
    return slice(int(np.searchsorted(t, start, "left")), int(np.searchsorted(t, end, "right")))


def _sorted(
    session: SessionRead, topic: str, layout: msg.FixedLayout
) -> tuple[np.ndarray, np.ndarray] | None:
    """(log times, decoded messages) of a channel in log-time order; None when empty."""
    ch = session.channel(topic)
    if ch is None or not len(ch):
        return None
    t = np.asarray(ch.log_time, dtype=np.int64)
    decoded = decode_fixed(ch, layout).values  # undecodable rows: their episodes are skipped
    order = np.argsort(t, kind="stable")
    return t[order], decoded[order]


def _channel_meta(session: SessionRead, topic: str) -> dict[str, str]:
    ch = session.scan.channel_of(topic)
    return dict(ch.metadata) if ch is not None else {}


def _episodes(session: SessionRead) -> tuple[list[Episode], list[tuple[int, str]]]:
    """The complete episodes, and (id, why) of the others."""
    imu_ch = _sorted(session, fmt.TOPIC_IMU, msg.IMU)
    if imu_ch is None:
        return [], [(e.episode_id, "no IMU messages") for e in session.episodes]
    t_imu, imu = imu_ch
    si = units.imu_si(imu)
    accel, gyro = np.ascontiguousarray(si[:3].T), np.ascontiguousarray(si[3:].T)
    valves = _sorted(session, fmt.TOPIC_VALVES, msg.VALVE)
    n_ch = recording_chambers(session.scan.metadata)
    layout = layout_of(fmt.TOPIC_PRESSURE, _channel_meta(session, fmt.TOPIC_PRESSURE))
    assert layout is not None  # the pressure topic has a fixed layout
    pressure = _sorted(session, fmt.TOPIC_PRESSURE, layout)
    kpa = None if pressure is None else units.pressure_kpa(pressure[1])
    force = _sorted(session, fmt.TOPIC_FORCE, msg.FORCE)
    newton = None if force is None else units.force_n(force[1])

    out: list[Episode] = []
    skipped: list[tuple[int, str]] = []
    stem = session.path.stem
    for er in session.episodes:
        if not er.complete:
            why = "; ".join(er.problems) or "no closing boundary (cut while recording)"
            skipped.append((er.episode_id, why))
            continue
        lab = er.labels
        start, end = int(lab["start_ns"]), int(lab["end_ns"])
        w = _window(t_imu, start, end)
        ep = Episode(
            key=f"{lab['campaign']}/{stem}/{er.episode_id}",
            chamber=int(lab["chamber"]),
            label=str(lab["state"]),
            diameter_mm=float(lab["puncture_diameter_mm"]),
            contact=bool(lab["contact"]),
            protocol=str(lab["protocol"]),
            start_ns=start,
            imu_t_ns=t_imu[w],
            accel=accel[w],
            gyro=gyro[w],
            valve_t_ns=np.zeros(0, np.int64),
            valve_chamber=np.zeros(0, int),
            valve_kind=np.zeros(0, object),
            valve_open=np.zeros(0, bool),
            labels={
                **lab,
                "session": session.path.name,
                "rig_kind": session.session.get("rig_kind", ""),
                "rig_chambers": n_ch,
            },
        )
        if valves is not None:
            t_v, v = valves
            wv = _window(t_v, start, end)
            ep.valve_t_ns = t_v[wv]
            ep.valve_chamber = v["chamber"][wv].astype(int)
            ep.valve_kind = np.array(
                [VALVE_KIND_OF_ENUM.get(int(k), "?") for k in v["valve"][wv]], dtype=object
            )
            ep.valve_open = v["open"][wv].astype(bool)
        if pressure is not None and kpa is not None:
            wp = _window(pressure[0], start, end)
            if wp.stop > wp.start:
                ep.pressure_t_ns, ep.pressure_kpa = pressure[0][wp], kpa[wp]
        if force is not None and newton is not None:
            wf = _window(force[0], start, end)
            if wf.stop > wf.start:
                ep.force_t_ns, ep.force_n = force[0][wf], newton[wf]
        out.append(ep)
    return out, skipped

"""Viewer: saving a view of the paper's full campaign, columns against one `rr.log` per sample.

Records the four built-in plans with the simulator (about 1,840 episodes) into a
temporary folder, saves `punctures view` of all of them to an `.rrd`, and times the
per-sample path (`set_time` + one `rr.log` per series and sample) on a subset of the
episodes, extrapolated by sample count to the whole campaign (it is far too slow to run
in full in a benchmark), so the ratio is stated for the same data.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

PLANS = ("paper-dataset1", "paper-dataset2", "paper-dataset3", "paper-severity")
PER_SAMPLE_EPISODES = 20


def _record(out: Path) -> None:
    from punctures.cli.main import main

    for plan in PLANS:
        try:
            main(["record", plan, "--out", str(out / plan)])
        except SystemExit as err:
            if err.code:
                raise RuntimeError(f"recording {plan} failed") from None


def _per_sample(episodes, path: Path) -> float:
    """The same entities, one `log` call per sample and series."""
    import rerun as rr

    from punctures.viewer import paths as vp

    rec = rr.RecordingStream("punctures-bench")
    rec.save(path)
    start = time.perf_counter()
    for ep in episodes:
        rel = ep.imu_t_ns - ep.start_ns
        for j in range(len(rel)):
            rec.set_time(vp.EPISODE_TIME, duration=np.timedelta64(int(rel[j]), "ns"))
            rec.set_time(vp.RIG_TIME, duration=np.timedelta64(int(ep.imu_t_ns[j]), "ns"))
            for i, axis in enumerate(vp.AXES):
                rec.log(vp.accel(ep.key, axis), rr.Scalars(ep.accel[j, i]))
                rec.log(vp.gyro(ep.key, axis), rr.Scalars(ep.gyro[j, i]))
        for t, c, k, o in zip(
            ep.valve_t_ns, ep.valve_chamber, ep.valve_kind, ep.valve_open, strict=True
        ):
            rec.set_time(vp.EPISODE_TIME, duration=np.timedelta64(int(t - ep.start_ns), "ns"))
            rec.set_time(vp.RIG_TIME, duration=np.timedelta64(int(t), "ns"))
            rec.log(vp.valve(ep.key, int(c), str(k)), rr.Scalars(float(o)))
        if ep.pressure_t_ns is not None:
            for j in range(len(ep.pressure_t_ns)):
                rec.set_time(
                    vp.EPISODE_TIME,
                    duration=np.timedelta64(int(ep.pressure_t_ns[j] - ep.start_ns), "ns"),
                )
                rec.set_time(vp.RIG_TIME, duration=np.timedelta64(int(ep.pressure_t_ns[j]), "ns"))
                for c in range(ep.pressure_kpa.shape[1]):
                    rec.log(vp.pressure(ep.key, c + 1), rr.Scalars(ep.pressure_kpa[j, c]))
    rec.flush()
    rec.disconnect()
    return time.perf_counter() - start


def main() -> bool:
    os.environ.setdefault("TELEMETRY_ENABLED", "false")
    from punctures.viewer.filters import EpisodeFilter
    from punctures.viewer.sources import load_source
    from punctures.viewer.view import save_view

    with tempfile.TemporaryDirectory(prefix="bench-viewer-") as tmp:
        root = Path(tmp)
        t0 = time.perf_counter()
        _record(root / "campaign")
        print(f"   recorded {', '.join(PLANS)} in {time.perf_counter() - t0:.1f} s", flush=True)
        t0 = time.perf_counter()
        view = load_source(str(root / "campaign"), EpisodeFilter())
        t_read = time.perf_counter() - t0
        n_ep = len(view.episodes)
        samples = sum(len(e.imu_t_ns) for e in view.episodes)
        t0 = time.perf_counter()
        out = save_view(view, root / "campaign.rrd")
        t_cols = time.perf_counter() - t0
        size = out.stat().st_size
        # per-sample path on a subset spread over the campaign, extrapolated by samples
        pick = view.episodes[:: max(1, n_ep // PER_SAMPLE_EPISODES)][:PER_SAMPLE_EPISODES]
        t_sub = _per_sample(pick, root / "per-sample.rrd")
        sub_samples = sum(len(e.imu_t_ns) for e in pick)
        t_per_sample = t_sub * samples / sub_samples
    print(f"   episodes {n_ep}, IMU samples {samples:,} (x6 series), read {t_read:.1f} s")
    print(
        f"   send_columns: saved {size / 1e6:.0f} MB .rrd in {t_cols:.1f} s ({n_ep / t_cols:.0f} episodes/s)"
    )
    print(
        f"   rr.log per sample: {t_sub:.1f} s for {len(pick)} episodes ({sub_samples:,} samples), "
        f"extrapolated to the campaign: {t_per_sample:.0f} s"
    )
    print(f"   ratio per-sample / columns: {t_per_sample / t_cols:.0f}x")
    return True

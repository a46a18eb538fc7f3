"""Pipeline speed: features against tsfresh and the memory-bandwidth floor, and one
episode's diagnosis latency.

- Feature extraction: our sixty features against tsfresh computing the six it shares
  with us (mean, standard deviation, RMS, kurtosis, skewness, absolute maximum) on the
  same segments, one process each (target: >= 30x faster); and against one `numpy.sum`
  pass over the same array (the memory-bandwidth floor).
- Diagnosis: one episode from the rig through filter, segment, features, every detector
  and the severity model; p99 over repeated runs (target < 1 ms).
"""

from __future__ import annotations

import time

import numpy as np

from punctures.apps.diagnosis_core import score_episodes
from punctures.pipeline.episodes import from_streams
from punctures.pipeline.features import extract
from punctures.pipeline.signals import Preparation, segments
from punctures.recorder.conditions import Condition
from punctures.recorder.protocols import LOCALISATION
from punctures.recorder.rig import EpisodeRequest
from punctures.recorder.sim import SimulatedRig

N_EPISODES = 300


def _best(fn, repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def _tsfresh_seconds(seg: np.ndarray, mask: np.ndarray) -> float | None:
    try:
        import pandas as pd
        from tsfresh import extract_features
    except ImportError:
        print("   tsfresh is not installed: `make bench` installs it (the bench extra)")
        return None
    n, _, length = seg.shape
    ids = np.repeat(np.arange(n), length)
    frame = pd.DataFrame(
        {"id": ids[mask.ravel()], "time": np.tile(np.arange(length), n)[mask.ravel()]}
    )
    for k, axis in enumerate(("ax", "ay", "az", "gx", "gy", "gz")):
        frame[axis] = seg[:, k, :][mask]
    shared = {
        "mean": None,
        "standard_deviation": None,
        "root_mean_square": None,
        "kurtosis": None,
        "skewness": None,
        "absolute_maximum": None,
    }

    def run() -> None:
        extract_features(
            frame,
            column_id="id",
            column_sort="time",
            default_fc_parameters=shared,
            n_jobs=0,
            disable_progressbar=True,
        )

    return _best(run, repeats=1)


def main() -> bool:
    rig = SimulatedRig(seed=0)
    requests = [
        EpisodeRequest(
            LOCALISATION, 1 + i % 7, Condition({1 + i % 7: 1.06}) if i % 2 else Condition()
        )
        for i in range(N_EPISODES)
    ]
    episodes = from_streams(list(rig.run_many(requests)))
    seg, mask = segments(episodes, Preparation())
    ours = _best(lambda: extract(seg, mask), repeats=5)
    floor = _best(lambda: np.sum(seg))
    print(f"   features: {N_EPISODES} episodes x {seg.shape[2]} samples x 6 axes")
    print(
        f"   ours (60 features): {ours * 1e3:.1f} ms; one numpy.sum pass: {floor * 1e3:.2f} ms ({ours / floor:.0f}x the floor)"
    )
    ok = True
    ts = _tsfresh_seconds(seg, mask)
    if ts is not None:
        ratio = ts / ours
        ok &= ratio >= 30
        print(
            f"   tsfresh (6 shared features): {ts * 1e3:.0f} ms; ours is {ratio:.0f}x faster (target >= 30x): {'ok' if ratio >= 30 else 'BELOW TARGET'}"
        )

    ok &= _diagnosis_latency()
    return ok


def _diagnosis_latency() -> bool:
    from punctures.pipeline.model_store import ModelSet
    from punctures.pipeline.severity import SeverityModel
    from punctures.pipeline.training import TrainConfig, paper_features, train_detectors
    from punctures.recorder.protocols import SEVERITY

    rig = SimulatedRig(seed=1)
    requests = [
        EpisodeRequest(LOCALISATION, c, Condition()) for c in range(1, 8) for _ in range(12)
    ]
    requests += [
        EpisodeRequest(LOCALISATION, c, Condition({c: 1.06})) for c in range(1, 8) for _ in range(4)
    ]
    train = from_streams(list(rig.run_many(requests)))
    config = TrainConfig()
    detectors = train_detectors(train, config)
    sev_req = [
        EpisodeRequest(SEVERITY, 3, Condition({3: d}) if d else Condition())
        for d in (0, 0.51, 1.06, 1.3, 2.0)
        for _ in range(8)
    ]
    sev = from_streams(list(rig.run_many(sev_req)))
    models = ModelSet(config, detectors, SeverityModel().fit(paper_features(sev, config), sev))
    one = from_streams(
        [next(iter(rig.run_many([EpisodeRequest(LOCALISATION, 3, Condition({3: 1.06}))])))]
    )
    for _ in range(20):
        score_episodes(models, one)
    times = []
    for _ in range(500):
        start = time.perf_counter()
        score_episodes(models, one)
        times.append(time.perf_counter() - start)
    p50, p99 = np.percentile(times, [50, 99]) * 1e3
    print(
        f"   one episode's diagnosis ({len(models.detectors)} detectors + severity): p50 {p50:.3f} ms, p99 {p99:.3f} ms (target p99 < 1 ms): {'ok' if p99 < 1 else 'ABOVE TARGET'}"
    )
    return p99 < 1.0


if __name__ == "__main__":
    main()

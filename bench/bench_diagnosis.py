"""The compute of one seven-chamber diagnosis (features, detectors, severity) against the
sweep's own duration (7 x 540 ms of perturbation). Target (issue 8): under 5 ms.

Models: small ones trained here on simulated episodes (response-ratio detector, the
severity perceptron), saved and loaded through the model store as `diagnose` does.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

TARGET_MS = 5.0


def main() -> bool:
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    from test_diagnosis import train_small_models

    from punctures.apps.diagnosis import diagnose_streams, run_sweep, sweep_protocol
    from punctures.pipeline.model_store import load_models
    from punctures.recorder.conditions import Condition
    from punctures.recorder.sim import SimulatedRig

    with tempfile.TemporaryDirectory() as tmp:
        models = load_models(train_small_models(Path(tmp) / "models"))
    rig = SimulatedRig(seed=0)
    streams = run_sweep(rig, Condition({3: 2.0}, contact=True), sweep_protocol(rig.describe()))
    diagnose_streams(models, streams)  # warm-up (filter design cache, imports)
    times = []
    for _ in range(50):
        start = time.perf_counter()
        d = diagnose_streams(models, streams)
        times.append(time.perf_counter() - start)
    best, median = min(times) * 1e3, sorted(times)[len(times) // 2] * 1e3
    print(
        f"   one seven-chamber diagnosis: median {median:.2f} ms, best {best:.2f} ms "
        f"(target < {TARGET_MS:g} ms): {'ok' if median < TARGET_MS else 'ABOVE TARGET'}"
    )
    print(
        f"   the sweep's perturbation: {d.perturbation_s:.2f} s; compute / perturbation = "
        f"{median * 1e-3 / d.perturbation_s:.1e} ({d.perturbation_s / (median * 1e-3):.0f}x)"
    )
    return median < TARGET_MS


if __name__ == "__main__":
    main()

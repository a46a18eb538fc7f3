"""Simulating the paper's full campaign (about 1,840 episodes) against real time, one core.

Baseline: real time, the duration the same episodes take on hardware (episode lengths
only; the pre-inflation time between episodes is not counted in favour of the simulator).
Target (issue 2): at least 200x faster than real time.
"""

from __future__ import annotations

import os
import time

from punctures.recorder.campaigns import PAPER_CAMPAIGN
from punctures.recorder.sim import SimulatedRig

TARGET_RATIO = 200.0


def main() -> bool:
    affinity = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(affinity)})  # one core, whatever the machine has
    try:
        rig = SimulatedRig(seed=0)
        requests = [r for block in PAPER_CAMPAIGN for r in block.requests()]
        real_time_s = sum(r.protocol.duration_ms for r in requests) * 1e-3
        start = time.perf_counter()
        samples = sum(len(s.imu) for s in rig.run_many(requests))
        elapsed = time.perf_counter() - start
    finally:
        os.sched_setaffinity(0, affinity)
    ratio = real_time_s / elapsed
    print(f"   episodes: {len(requests)}, IMU samples: {samples:,}")
    print(
        f"   real time of the campaign: {real_time_s:.0f} s; simulated in {elapsed:.1f} s on one core"
    )
    print(
        f"   ratio against real time: {ratio:.0f}x (target >= {TARGET_RATIO:.0f}x): {'ok' if ratio >= TARGET_RATIO else 'BELOW TARGET'}"
    )
    return ratio >= TARGET_RATIO


if __name__ == "__main__":
    main()

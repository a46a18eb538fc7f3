"""Shared fixtures. Tests run with no hardware, display or network."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest
from recorder_helpers import build_args, cli_output

from punctures.recorder.conditions import Condition
from punctures.recorder.plans import load_plan
from punctures.recorder.protocols import Protocol
from punctures.recorder.rig import EpisodeRequest
from punctures.recorder.runner import record_campaign
from punctures.recorder.sim import SimParams, SimulatedRig
from punctures.recorder.sim.engine import RawTraces
from punctures.recorder.sim.params import ImuNoiseParams
from punctures.recorder.sim.physics import BatchPhysics


@pytest.fixture(scope="session", autouse=True)
def _rerun_analytics_off(tmp_path_factory):
    """Rerun's viewer and CLI send usage analytics unless disabled in their config file
    (XDG_CONFIG_HOME/rerun/analytics.json): the tests point every process at a config
    with analytics off, and never touch the user's own."""
    config = tmp_path_factory.mktemp("xdg-config")
    os.environ["XDG_CONFIG_HOME"] = str(config)
    os.environ["RERUN_ANALYTICS"] = "off"
    rerun = Path(sys.executable).parent / "rerun"
    if rerun.exists():
        subprocess.run(
            [str(rerun), "analytics", "disable"], capture_output=True, timeout=60, check=False
        )
    yield


RawRunner = Callable[..., tuple[RawTraces, BatchPhysics]]


@pytest.fixture
def raw_physics() -> RawRunner:
    """The simulator's physics alone (no sensor model) for a few episodes.

    Physics tests look at the true pressures and motion, free of sensor noise; `edit`
    lets a test set a physical quantity directly (for example a starting pressure).
    """

    def run(
        protocol: Protocol,
        chambers: Sequence[int],
        conditions: Sequence[Condition],
        *,
        seed: int = 7,
        edit: Callable[[BatchPhysics], BatchPhysics] | None = None,
    ) -> tuple[RawTraces, BatchPhysics]:
        requests = [
            EpisodeRequest(protocol, c, cond) for c, cond in zip(chambers, conditions, strict=True)
        ]
        return SimulatedRig(seed=seed).true_traces(protocol, requests, edit)

    return run


@pytest.fixture
def ideal_imu_params() -> SimParams:
    """Simulator parameters with a perfect IMU part: no offsets, drift or misalignment."""
    perfect = ImuNoiseParams(
        accel_bias_mg_std=0.0,
        gyro_bias_dps_std=0.0,
        scale_error_std=0.0,
        cross_axis_std=0.0,
        misalignment_deg_std=0.0,
        accel_drift_mg=0.0,
        gyro_drift_dps=0.0,
    )
    return dataclasses.replace(SimParams(), imu_noise=perfect)


PAPER_PLANS = ("paper-dataset1", "paper-dataset2", "paper-dataset3", "paper-severity")


@pytest.fixture(scope="session")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("recordings")
    for plan in PAPER_PLANS:
        record_campaign(load_plan(plan), root / plan, progress=None)
    return root


@pytest.fixture(scope="session")
def built(recordings: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The four built-in recipes built into one catalog: dataset1 from the folder of all
    four campaigns (episodes are picked by their labels), the others from their own."""
    cat = tmp_path_factory.mktemp("catalog") / "catalog.yaml"
    sources = {"dataset1": recordings, "dataset2": recordings / "paper-dataset2",
               "dataset3": recordings / "paper-dataset3", "severity": recordings / "paper-severity"}  # fmt: skip
    for recipe, src in sources.items():
        code, _, err = cli_output(build_args(recipe, src, cat))
        assert code == 0, err
    return cat

"""The simulated rig through the rig interface: determinism, batching, streams."""

from __future__ import annotations

import numpy as np
import pytest

from punctures.errors import InvalidInput
from punctures.recorder.conditions import Condition
from punctures.recorder.kinds import Valve
from punctures.recorder.protocols import LOCALISATION, SEVERITY
from punctures.recorder.rig import EpisodeRequest, ImuConfig, Rig
from punctures.recorder.sim import SimulatedRig
from punctures.recorder.streams import EpisodeStream

REQUESTS = [
    EpisodeRequest(LOCALISATION, 1, Condition()),
    EpisodeRequest(LOCALISATION, 4, Condition({4: 1.06})),
    EpisodeRequest(LOCALISATION, 3, Condition({3: 1.06, 5: 0.51}, contact=True)),
    EpisodeRequest(SEVERITY, 3, Condition({3: 2.0})),
]


def _arrays(stream: EpisodeStream) -> list[np.ndarray]:
    out = [
        stream.imu.t_ns,
        stream.imu.seq,
        stream.imu.accel_counts,
        stream.imu.gyro_counts,
        stream.valves.t_ns,
    ]
    if stream.pressure is not None:
        out += [stream.pressure.t_ns, stream.pressure.counts]
    if stream.force is not None:
        out += [stream.force.t_ns, stream.force.counts]
    return out


def _same(a: list[EpisodeStream], b: list[EpisodeStream]) -> bool:
    return all(
        len(x) == len(y) and all(np.array_equal(u, v) for u, v in zip(x, y, strict=True))
        for x, y in zip(map(_arrays, a), map(_arrays, b), strict=True)
    )


def test_same_seed_gives_identical_bytes():
    a = list(SimulatedRig(seed=42).run_many(REQUESTS))
    b = list(SimulatedRig(seed=42).run_many(REQUESTS))
    assert _same(a, b)
    assert all(
        x.imu.accel_counts.tobytes() == y.imu.accel_counts.tobytes()
        for x, y in zip(a, b, strict=True)
    )


def test_different_seeds_differ():
    a = list(SimulatedRig(seed=1).run_many(REQUESTS))
    b = list(SimulatedRig(seed=2).run_many(REQUESTS))
    for x, y in zip(a, b, strict=True):
        assert not np.array_equal(x.imu.accel_counts, y.imu.accel_counts)


def test_an_episode_does_not_depend_on_its_batch():
    together = list(SimulatedRig(seed=9, batch_size=64).run_many(REQUESTS))
    one_by_one = list(SimulatedRig(seed=9, batch_size=1).run_many(REQUESTS))
    assert _same(together, one_by_one)


def test_resuming_at_episode_n_reproduces_episode_n():
    full = list(SimulatedRig(seed=5).run_many(REQUESTS))
    resumed = SimulatedRig(seed=5, first_episode=2, clock_ns=full[2].start_ns)
    tail = list(resumed.run_many(REQUESTS[2:]))
    for x, y in zip(full[2:], tail, strict=True):
        assert np.array_equal(x.imu.accel_counts, y.imu.accel_counts)


def test_streams_follow_the_protocol():
    rig = SimulatedRig(seed=0)
    assert isinstance(rig, Rig)
    loc, _, contact, sev = list(rig.run_many(REQUESTS))
    # 1 kHz IMU over the whole episode, strictly increasing time, consecutive sequence.
    assert len(loc.imu) == round(LOCALISATION.duration_ms)
    assert np.all(np.diff(loc.imu.t_ns) == 1_000_000)
    assert np.all(np.diff(loc.imu.seq.astype(np.int64)) == 1)
    # Valve events as executed: inlet open/close 20 ms apart, then the exhaust 500 ms later.
    t = (loc.valves.t_ns - loc.start_ns) / 1e6
    assert list(loc.valves.valve) == [Valve.INLET, Valve.INLET, Valve.EXHAUST, Valve.EXHAUST]
    assert list(loc.valves.is_open) == [True, False, True, False]
    assert np.allclose(t, [200, 220, 720, 740])
    assert set(loc.valves.chamber) == {1}
    assert loc.pressure is None and loc.force is None  # localisation records the IMU only
    assert contact.force is not None and np.all(contact.force.newton > 0.0)
    assert sev.pressure is not None and sev.pressure.counts.shape[1] == 7
    assert len(sev.valves) == 2 + 2 * SEVERITY.deflate_pulses
    # Episodes follow each other on the rig clock; sequence numbers continue.
    assert contact.start_ns > loc.end_ns
    assert contact.imu.seq[0] > loc.imu.seq[-1]


def test_pressure_counts_convert_to_kpa():
    stream = SimulatedRig(seed=0).run(SEVERITY, 3)
    kpa = stream.pressure.kpa
    assert stream.pressure.counts.dtype == np.uint16
    # Every pre-inflated chamber reads the nominal 20 kPa: +-0.7 kPa spread of the
    # regulated level between chambers and episodes (seen over 6 seeds x 3 chambers) plus
    # the sensor's ~0.05 kPa step; a missing sensor offset (+2.2 kPa) falls outside.
    np.testing.assert_allclose(np.median(kpa[:50], axis=0), 20.0, atol=1.0)


def test_description_names_sensors_and_version():
    d = SimulatedRig(seed=3, imu=ImuConfig(rate_hz=500)).describe()
    assert d.kind == "sim" and d.n_chambers == 7 and d.version
    assert d.imu.rate_hz == 500 and d.has_pressure and d.has_force
    assert d.parameters["seed"] == 3 and "pneumatics" in d.parameters["sim"]
    stream = SimulatedRig(seed=3, imu=ImuConfig(rate_hz=500)).run(LOCALISATION, 2)
    assert np.all(np.diff(stream.imu.t_ns) == 2_000_000)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"rate_hz": 333}, "imu.rate_hz"),
        ({"accel_full_scale_g": 3}, "imu.accel_full_scale_g"),
        ({"gyro_full_scale_dps": 300}, "imu.gyro_full_scale_dps"),
        ({"dlpf_hz": 50}, "imu.dlpf_hz"),
    ],
)
def test_impossible_imu_configuration_is_refused(kwargs, field):
    with pytest.raises(InvalidInput) as err:
        ImuConfig(**kwargs)
    assert err.value.field == field


def test_unknown_chamber_is_refused():
    rig = SimulatedRig()
    with pytest.raises(InvalidInput, match="chamber"):
        rig.run(LOCALISATION, 8)
    with pytest.raises(InvalidInput, match=r"\[1, 7\]"):
        list(rig.run_many([EpisodeRequest(LOCALISATION, 0, Condition())]))


def test_bad_nominal_pressure_and_seed_are_refused():
    with pytest.raises(InvalidInput, match="nominal_pressure_kpa"):
        SimulatedRig(nominal_pressure_kpa=80.0)
    with pytest.raises(InvalidInput, match="seed"):
        SimulatedRig(seed=-1)

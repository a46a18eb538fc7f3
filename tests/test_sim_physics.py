"""Physics sanity of the simulated rig. Each tolerance is justified where it is set."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import optimize, signal

from punctures.recorder.conditions import Condition
from punctures.recorder.protocols import LOCALISATION, SEVERITY, Protocol
from punctures.recorder.rig import EpisodeRequest, ImuConfig
from punctures.recorder.sim import SimulatedRig
from punctures.recorder.sim.imu import G0, dlpf_coefficients
from punctures.recorder.sim.params import SimParams, VariationParams, physical_range

# The leak test needs quiet valves for a while: a long baseline before the pulses.
QUIET = Protocol(name="quiet", baseline_ms=1500.0, tail_ms=0.0)


def test_intact_chamber_holds_its_pressure(raw_physics):
    raw, phys = raw_physics(SEVERITY, [3, 3], [Condition(), Condition()])
    p = raw.pressure_pa[:, :, 2] * 1e-3  # kPa, chamber 3, one value per 1 ms step
    # pulse over, valve seated, line and cavity equal through the channel (a few ms)
    inflated_ms = int(SEVERITY.baseline_ms + SEVERITY.inflate_ms + 60)
    deflate_ms = int(SEVERITY.commands[1].start_ms)
    hold = p[:, inflated_ms:deflate_ms]
    # With no hole the only flows are through closed valves, which are exactly zero, and
    # the channel, which has stopped:
    # the held pressure may not move by more than rounding (1e-9 kPa).
    assert np.ptp(hold, axis=1).max() < 1e-9
    assert np.all(hold[:, 0] > phys.p0_gauge_pa[:, 2] * 1e-3 + 2.0)  # the pulse did inflate it
    others = np.delete(raw.pressure_pa, 2, axis=2)
    assert np.ptp(others, axis=1).max() < 1e-6  # untouched chambers keep pre-inflation


def _leak_time_steps(trace_kpa: np.ndarray, high: float, low: float) -> float:
    """Steps taken to fall from `high` to `low`, interpolated between steps."""

    def crossing(level: float) -> float:
        i = int(np.argmax(trace_kpa < level))
        a, b = trace_kpa[i - 1], trace_kpa[i]
        return i - 1 + (a - level) / (a - b)

    return crossing(low) - crossing(high)


def test_punctured_chamber_leaks_and_leak_time_scales_as_one_over_d_squared():
    def start_inflated(phys):
        p0 = phys.p0_gauge_pa.copy()
        p0[:, 2] = 20e3  # the hole was made after pre-inflation: it starts full
        return dataclasses.replace(phys, p0_gauge_pa=p0)

    # A 2.00 mm hole empties the chamber in ~15 ms: a 0.25 ms step resolves it in 60.
    # The holes keep their nominal area (no episode-to-episode spread of the hole).
    params = SimulatedRig().params
    exact = dataclasses.replace(params.variation, puncture_area_cv=0.0)
    rig = SimulatedRig(seed=7, params=dataclasses.replace(params, dt_ms=0.25, variation=exact))
    requests = [EpisodeRequest(QUIET, 3, Condition({3: d})) for d in (1.06, 2.00)]
    raw, _ = rig.true_traces(QUIET, requests, start_inflated)
    p = raw.pressure_pa[:, : 4 * 1500, 2] * 1e-3
    assert p[0, -1] < 0.5 and p[1, -1] < 0.5  # both drained to ambient within 1.5 s
    t_106, t_200 = (_leak_time_steps(p[i], 15.0, 3.0) for i in range(2))
    # Between the same two pressures the isothermal leak time is inversely proportional
    # to Cd * A, so to d^2: (2.00 / 1.06)^2 = 3.56. Both levels stay far above the
    # laminar branch (< 0.5 kPa); explicit Euler over the 2.00 mm leak's ~40 steps
    # errs by ~1 %: 2.5 % covers it.
    assert t_106 / t_200 == pytest.approx((2.00 / 1.06) ** 2, rel=0.025)


def test_resting_imu_reads_one_g_and_no_rotation(ideal_imu_params):
    still = dataclasses.replace(ideal_imu_params.variation, residual_tip_mm=0.0)
    rig = SimulatedRig(seed=3, params=dataclasses.replace(ideal_imu_params, variation=still))
    stream = rig.run(Protocol(name="rest", baseline_ms=1000.0), 3)
    rest = slice(50, 1000)  # before the inflation pulse
    accel, gyro = stream.imu.accel_si[rest], stream.imu.gyro_si[rest]
    # Noise only: ~5 mg and ~0.05 deg/s per sample over the 94 Hz band, and the low-pass
    # leaves ~180 independent samples in 950: the means are within 0.4 mg and
    # 0.004 deg/s (1 sigma). We allow about 5 sigma.
    assert np.linalg.norm(accel.mean(axis=0)) == pytest.approx(G0, abs=2e-3 * G0)
    assert np.abs(np.rad2deg(gyro.mean(axis=0))).max() < 0.02


def test_resting_imu_offsets_stay_within_the_modelled_bands():
    rig = SimulatedRig(seed=11)
    noise = rig.params.imu_noise
    stream = rig.run(LOCALISATION, 3)
    rest = slice(50, int(LOCALISATION.baseline_ms))
    accel, gyro = stream.imu.accel_si[rest], stream.imu.gyro_si[rest]
    # A real part's offsets: the norm can differ from 1 g by the offset (4 sigma per
    # axis, summed over axes) plus a 4-sigma sensitivity error, plus drift.
    bound = (4 * np.sqrt(3) * noise.accel_bias_mg_std + noise.accel_drift_mg) * 1e-3 * G0
    bound += 4 * noise.scale_error_std * G0
    assert abs(np.linalg.norm(accel.mean(axis=0)) - G0) < bound
    gyro_bound = 4 * noise.gyro_bias_dps_std + noise.gyro_drift_dps
    assert np.abs(np.rad2deg(gyro.mean(axis=0))).max() < gyro_bound


def test_resting_noise_density_matches_the_configured_density(ideal_imu_params):
    rig = SimulatedRig(seed=5, params=ideal_imu_params)
    rest = Protocol(name="rest", baseline_ms=4000.0, tail_ms=0.0)
    streams = list(rig.run_many([EpisodeRequest(rest, 3, Condition())] * 4))
    fs = rig.imu.rate_hz
    accel = np.concatenate([s.imu.accel_si[500:4000] for s in streams])
    gyro = np.concatenate([s.imu.gyro_si[500:4000] for s in streams])
    f, pa = signal.welch(accel, fs=fs, nperseg=1024, axis=0)
    _, pg = signal.welch(gyro, fs=fs, nperseg=1024, axis=0)
    # 15-40 Hz: above the residual bending motion (6 Hz mode, long settled), below the
    # 94 Hz low-pass, whose gain there is 0.97-1.0. Quantisation adds < 0.1 % power.
    band = (f >= 15) & (f <= 40)
    accel_density = np.sqrt(pa[band].mean(axis=0)) / G0 * 1e6  # ug/sqrt(Hz), per axis
    gyro_density = np.rad2deg(np.sqrt(pg[band].mean(axis=0)))  # deg/s/sqrt(Hz)
    noise = rig.params.imu_noise
    assert accel_density == pytest.approx(np.full(3, noise.accel_noise_ug_per_rthz), rel=0.2)
    assert gyro_density == pytest.approx(np.full(3, noise.gyro_noise_dps_per_rthz), rel=0.2)


@pytest.mark.parametrize("bandwidth_hz", [5.0, 21.0, 94.0, 260.0])
def test_low_pass_is_the_butterworth_scipy_designs(bandwidth_hz):
    """The closed-form DLPF is scipy's `butter` design, and its rest state `lfilter_zi`'s
    (to rounding: 1e-12 of each coefficient, the filter's gain)."""
    b, a, rest = dlpf_coefficients(bandwidth_hz)
    sb, sa = signal.butter(2, bandwidth_hz, fs=1000.0)
    assert b == pytest.approx(sb, rel=1e-12)
    assert a == pytest.approx(sa, rel=1e-12)
    assert rest == pytest.approx(signal.lfilter_zi(sb, sa), rel=1e-12)
    # and the filter leaves a constant input where it is from the first sample on
    x = np.full(50, 9.81)
    y, _ = signal.lfilter(b, a, x, zi=rest * x[0])
    assert y == pytest.approx(x, rel=1e-12)


def _free_response(trace: np.ndarray, t0_s: float) -> tuple[float, float]:
    """Fit a damped sinusoid (plus offset and slope) to a trace after t0: (Hz, zeta)."""
    t = np.arange(len(trace)) * 1e-3
    sel = t > t0_s
    tt, y = t[sel] - t0_s, trace[sel]

    def model(t, a, z, w, ph, c, d):
        return a * np.exp(-z * w * t) * np.cos(w * np.sqrt(abs(1 - z * z)) * t + ph) + c + d * t

    best = None
    for f0 in (3, 6, 10, 15, 20, 25, 30, 40):
        try:
            p, _ = optimize.curve_fit(
                model, tt, y, p0=[np.abs(y).max(), 0.1, 2 * np.pi * f0, 0, 0, 0], maxfev=20000
            )
        except RuntimeError:
            continue
        residual = np.sum((model(tt, *p) - y) ** 2)
        if best is None or residual < best[0]:
            best = (residual, p)
    assert best is not None
    residual, p = best
    assert residual < 1e-2 * np.sum((y - y.mean()) ** 2)  # the fit explains > 99 %
    return abs(p[2]) / (2 * np.pi), abs(p[1])


def test_tip_contact_raises_first_bending_frequency_and_damping(raw_physics):
    raw, _ = raw_physics(LOCALISATION, [3, 3], [Condition(), Condition(contact=True)])
    after = (LOCALISATION.commands[1].start_ms + LOCALISATION.deflate_ms + 30) * 1e-3
    f_free, z_free = _free_response(raw.imu_rate[0, :, 1], after)
    f_contact, z_contact = _free_response(raw.imu_rate[1, :, 1], after)
    assert 2.0 < f_free < 10.0  # "first bending mode of a few Hz" (docs/design.md, "The rig")
    # The object adds a 300 N/m spring and damper at the tip: the design expects a
    # clearly stiffer and more damped response, at least 1.5x on both.
    assert f_contact > 1.5 * f_free
    assert z_contact > 1.5 * z_free
    assert np.all(raw.force_n[1] > 0)  # the tip stays on the object throughout
    assert np.all(raw.force_n[0] == 0)


@pytest.mark.parametrize("chamber", range(1, 8))
def test_deflating_a_punctured_chamber_moves_the_tip_less(raw_physics, chamber):
    raw, _ = raw_physics(
        LOCALISATION, [chamber, chamber], [Condition(), Condition({chamber: 1.06})]
    )
    start = int(LOCALISATION.commands[1].start_ms)
    window = slice(start, start + 200)
    motion = np.sqrt(np.mean(np.diff(raw.tip_x_m[:, window], axis=1) ** 2, axis=1))  # tip speed RMS
    rotation = np.sqrt(np.mean(raw.imu_rate[:, window, 1] ** 2, axis=1))
    # The paper's key observation: deflating an already empty chamber hardly moves the
    # tip. Residual ringing from the inflation pulse remains, so we ask for half.
    assert motion[1] < 0.5 * motion[0]
    assert rotation[1] < 0.5 * rotation[0]


def test_counts_are_int16_at_the_configured_full_scale(ideal_imu_params):
    streams = {}
    for fs_g, fs_dps in ((2, 250), (8, 1000)):
        rig = SimulatedRig(
            seed=2,
            params=ideal_imu_params,
            imu=ImuConfig(accel_full_scale_g=fs_g, gyro_full_scale_dps=fs_dps),
        )
        streams[fs_g] = rig.run(LOCALISATION, 2)
    for fs_g, s in streams.items():
        assert s.imu.accel_counts.dtype == np.int16 and s.imu.gyro_counts.dtype == np.int16
        assert s.imu.accel_scale == pytest.approx(G0 * fs_g / 32768)
    # Same physical signal, same noise draw: counts at +-8 g are a quarter of +-2 g's,
    # to within the rounding of one count each.
    ratio_source = streams[2].imu.accel_counts[:, 2].astype(float) / 4
    assert np.abs(ratio_source - streams[8].imu.accel_counts[:, 2]).max() <= 1.0
    rest = streams[2].imu.accel_counts[:150].astype(float).mean(axis=0)
    assert np.linalg.norm(rest) == pytest.approx(16384, rel=0.005)  # 1 g at +-2 g


def test_saturation_clips_at_int16_limits(ideal_imu_params):
    # Four times Earth's gravity at rest: the z axis reads ~4 g at the +-2 g full scale,
    # which the MPU-6050 pins at +32767 (a wrap-around would turn it negative).
    mech = dataclasses.replace(ideal_imu_params.mechanics, gravity=4 * 9.80665)
    rig = SimulatedRig(seed=2, params=dataclasses.replace(ideal_imu_params, mechanics=mech))
    stream = rig.run(Protocol(name="rest", baseline_ms=300.0), 1)
    az = stream.imu.accel_counts[:250, 2]
    assert np.all(az == 32767)
    ax = stream.imu.accel_counts[:250, 0]  # the other axes stay in range and unclipped
    assert ax.min() > 0 and ax.max() < 32767


def _quiet_rig(dt_ms: float = 1.0, **pneumatics: float) -> SimulatedRig:
    """A rig without episode variation or unit spread, some pneumatics changed."""
    base = SimParams()
    quiet = VariationParams(
        **{
            f.name: 0.0
            for f in dataclasses.fields(VariationParams)
            if physical_range(VariationParams, f.name).low <= 0.0
        }
    )
    params = dataclasses.replace(
        base,
        dt_ms=dt_ms,
        variation=quiet,
        pneumatics=dataclasses.replace(base.pneumatics, **pneumatics),
    )
    return SimulatedRig(seed=7, params=params)


def _inflation(rig: SimulatedRig, chamber: int) -> tuple[np.ndarray, float]:
    """The cavity's pressure rise after the inlet command (one value per ms), and the
    tip's peak rate."""
    raw, _ = rig.true_traces(LOCALISATION, [EpisodeRequest(LOCALISATION, chamber, Condition())])
    per_ms = round(1.0 / rig.params.dt_ms)
    p = raw.pressure_pa[0, ::per_ms, chamber - 1]
    start = int(LOCALISATION.baseline_ms)
    return p[start:] - p[0], float(np.abs(raw.imu_rate[0, :, 1]).max())


def _rise_ms(rise: np.ndarray, fraction: float) -> int:
    """When the rise first reaches `fraction` of its level 150 ms after the command."""
    return int(np.argmax(rise >= fraction * rise[150]))


def test_a_chamber_further_from_the_base_fills_later_through_its_longer_channel():
    # Chamber k's channel is 10 + (k - 1/2) 15 mm long: 17.5 mm for chamber 1, 107.5 mm
    # for chamber 7. Through a 0.5 mm channel the tip chamber's cavity reaches 90 % of
    # its step some 25 ms after the base chamber's (43 and 69 ms measured); through a
    # 3 mm one the channel hardly resists and every chamber fills alike (23 ms).
    narrow = _quiet_rig(channel_diameter_mm=0.5)
    base, tip = _inflation(narrow, 1)[0], _inflation(narrow, 7)[0]
    assert _rise_ms(tip, 0.9) - _rise_ms(base, 0.9) >= 20
    assert _rise_ms(tip, 0.5) > _rise_ms(base, 0.5)
    wide = _quiet_rig(channel_diameter_mm=3.0)
    base, tip = _inflation(wide, 1)[0], _inflation(wide, 7)[0]
    assert abs(_rise_ms(tip, 0.9) - _rise_ms(base, 0.9)) <= 1
    assert tip[150] == pytest.approx(base[150], rel=0.005)  # the same pulse, the same step
    # the default 1 mm channel: the tip chamber still fills later than the base chamber
    default = _quiet_rig()
    assert _rise_ms(_inflation(default, 7)[0], 0.9) > _rise_ms(_inflation(default, 1)[0], 0.9)


@pytest.mark.parametrize(
    ("diameter_mm", "line_ml"), [(0.5, 2.0), (3.0, 0.2)], ids=["narrow-channel", "small-line"]
)
def test_the_gas_step_is_converged_at_the_corners_of_the_channel_ranges(diameter_mm, line_ml):
    # The stiffest corner (a wide, short channel into a small line: time constants of
    # microseconds) and the slowest (a narrow channel behind a large line): the 1 ms step
    # against 0.25 ms, the settled pressure step within 1 %, the peak tip rate within 3 %.
    for chamber in (1, 7):
        coarse = _inflation(
            _quiet_rig(1.0, channel_diameter_mm=diameter_mm, line_volume_ml=line_ml), chamber
        )
        fine = _inflation(
            _quiet_rig(0.25, channel_diameter_mm=diameter_mm, line_volume_ml=line_ml), chamber
        )
        assert coarse[0][150] == pytest.approx(fine[0][150], rel=0.01), chamber
        assert coarse[1] == pytest.approx(fine[1], rel=0.03), chamber


def test_time_step_is_converged(raw_physics):
    coarse, _ = raw_physics(LOCALISATION, [3], [Condition()])
    fine_rig = SimulatedRig(seed=7, params=dataclasses.replace(SimulatedRig().params, dt_ms=0.25))
    fine, _ = fine_rig.true_traces(LOCALISATION, [EpisodeRequest(LOCALISATION, 3, Condition())])

    # The 1 ms default step against 0.25 ms: the pressure step of the inflation pulse
    # and the tip's peak rate agree within 3 %.
    def step(raw, per_ms):
        p = raw.pressure_pa[0, :, 2]
        return p[int(500 * per_ms)] - p[0]

    assert step(coarse, 1) == pytest.approx(step(fine, 4), rel=0.03)
    peak_c = np.abs(coarse.imu_rate[0, :, 1]).max()
    peak_f = np.abs(fine.imu_rate[0, :, 1]).max()
    assert peak_c == pytest.approx(peak_f, rel=0.03)


@pytest.mark.parametrize(
    ("p_a", "p_b"),
    [(150e3, 101.3e3), (125e3, 120e3), (120.1e3, 120e3), (101.3e3, 118e3), (300e3, 101.3e3)],
    ids=["subsonic", "near-balance", "laminar", "reversed", "choked"],
)
def test_the_gas_steps_slopes_are_those_of_its_flows(p_a, p_b):
    # The linearly implicit step is only as good as its slopes: each against a central
    # difference of the flow itself, within 1e-4 relative (away from a branch's edge).
    from punctures.recorder.sim.chamber_gas import channel_flow, orifice_flow
    from punctures.recorder.sim.pneumatics import Orifice

    constants = Orifice(SimParams().gas).constants()
    cda, h = 3e-7, 1.0
    m, d_a, d_b = orifice_flow(p_a, p_b, cda, constants)
    assert np.sign(m) == np.sign(p_a - p_b)
    num_a = (
        orifice_flow(p_a + h, p_b, cda, constants)[0]
        - orifice_flow(p_a - h, p_b, cda, constants)[0]
    ) / (2 * h)
    num_b = (
        orifice_flow(p_a, p_b + h, cda, constants)[0]
        - orifice_flow(p_a, p_b - h, cda, constants)[0]
    ) / (2 * h)
    assert d_a == pytest.approx(num_a, rel=1e-4, abs=1e-15)
    assert d_b == pytest.approx(num_b, rel=1e-4, abs=1e-15)
    rt = 287.05 * 293.15
    for diameter in (0.5e-3, 1e-3, 3e-3):  # laminar to turbulent
        flow, slope = channel_flow(p_a, p_b, 0.1, diameter, 1.81e-5, rt)
        assert np.sign(flow) == np.sign(p_a - p_b)
        # the density is held at the step's mean pressure: difference the drop alone
        up = channel_flow(p_a + h, p_b - h, 0.1, diameter, 1.81e-5, rt)[0]
        down = channel_flow(p_a - h, p_b + h, 0.1, diameter, 1.81e-5, rt)[0]
        assert slope == pytest.approx((up - down) / (4 * h), rel=1e-4), diameter

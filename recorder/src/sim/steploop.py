"""The integrator's step loop, compiled: every episode of a batch through every step.

`Integrator.run` (engine.py) sets up each step's constants for a batch (`_GasStep`,
`_BendingStep`) and hands their arrays to `integrate`, which runs the three stages of a
step (valves, gas, bending; docs/simulator.md section 3) and samples the ideal sensor
quantities, episode after episode. An episode's state is a handful of length-K vectors
that stay in cache over its whole run; in numpy every step was some fifty array calls
over the batch, and their overhead was most of the simulator's time.

Each episode is integrated on its own, with sums of fixed length in a fixed order (no
BLAS, no reduction over the batch), so its result does not depend on the batch it is in.
The arithmetic is numpy's, operation for operation and in the same order (the
vectorised loop this replaced), so the recorded counts did not change; fastmath is off
because walls out of reach are at +inf and reassociation would change results with the
compiler. `error_model="numpy"`: a division by zero gives inf or nan, as in numpy,
rather than a check and an exception on every division.

numba loads here, with the module: `punctures.recorder` and the CLI's `--help` never
import it (tests/test_import_weight.py). `cache=True` keeps the compiled loop on disk,
so only the first run after an install or a change of this file compiles it.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from punctures.recorder.sim.chamber_gas import chamber_step


@numba.njit(cache=True, error_model="numpy")
def _commanded(
    t: float, dt: float, pulses: np.ndarray, open_delay: float, close_delay: float
) -> float:  # pragma: no cover - compiled
    """Fraction of the step [t, t + dt) during which the valve is driven open; `pulses`
    (P, 2) the protocol's (open, close) commands in seconds."""
    out = 0.0
    for p in range(pulses.shape[0]):
        opened = pulses[p, 0] + open_delay
        closed = pulses[p, 1] + close_delay
        out += min(max(min(t + dt, closed) - max(t, opened), 0.0), dt) / dt
    return min(out, 1.0)


@numba.njit(cache=True, error_model="numpy")
def _valve_step(opening: float, command: float, lag: float) -> float:  # pragma: no cover
    """First-order plunger travel; a closing valve seats (exactly 0) once nearly shut."""
    opening = opening + lag * (command - opening)
    if command == 0.0 and opening < 1e-6:
        return 0.0
    return opening


@numba.njit(cache=True, error_model="numpy")
def _sum(a: np.ndarray) -> float:  # pragma: no cover - compiled
    """numpy's sum of a short vector (pairwise with eight partial sums from eight terms
    on, sequential below), term for term, so the compiled loop rounds as numpy does."""
    n = a.shape[0]
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
    stop = n - n % 8
    for i in range(8, stop, 8):
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for i in range(stop, n):
        res += a[i]
    return res


@numba.njit(cache=True, error_model="numpy")
def integrate(
    scalars: np.ndarray,
    orifice: np.ndarray,
    inlet: np.ndarray,
    exhaust: np.ndarray,
    test: np.ndarray,
    inlet_delay: np.ndarray,
    exhaust_delay: np.ndarray,
    inlet_cda: np.ndarray,
    exhaust_cda: np.ndarray,
    leak_cda: np.ndarray,
    cavity_volume: np.ndarray,
    line_volume: np.ndarray,
    compliance: np.ndarray,
    channel_length: np.ndarray,
    stroke_phase: np.ndarray,
    step_matrix: np.ndarray,
    k_ref: np.ndarray,
    stiffness: np.ndarray,
    moment: np.ndarray,
    weight_g: np.ndarray,
    length: np.ndarray,
    wall: np.ndarray,
    tip_force: np.ndarray,
    wall_motion: np.ndarray,
    imu_segment: np.ndarray,
    imu_lever: np.ndarray,
    pabs0: np.ndarray,
    supply0: np.ndarray,
    theta0: np.ndarray,
    omega0: np.ndarray,
    imu_force: np.ndarray,
    imu_rate: np.ndarray,
    tip_x: np.ndarray,
    pressure: np.ndarray,
    force_n: np.ndarray,
    rows: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Fill the output traces from the batch's start state: episode b into row `rows[b]`
    (a batch of several elastomers runs as one call per group, into one set of buffers).

    The IMU's ideal quantities are the tip's specific force (a - g, m/s^2) and angular
    rate (rad/s) in the sensor's frame: x along the bending direction, z along the last
    segment towards the base, y = z cross x, the bending axis; hanging straight at
    rest, z reads +1 g.

    `scalars`: dt, steps per IMU sample, R T, the manifold's gain R T dt / V, the
    valve lag, p_atm, the pump's free mass flow and stall pressure, its relative flow
    pulsation and stroke frequency (rad/s), the internal channels' diameter (m) and the
    air's viscosity, the stiffening per Pa, contact stiffness and damping, gravity, the
    BDF2 factor 2 dt / 3. `leak_cda` (B, K) is 0 for an intact chamber; each chamber's
    volume is its cavity's and its line's (B, K, m^3), its channel `channel_length` (K,)
    long; `stroke_phase` (B,) is the pump's phase at each episode's start.

    A condition's options (all 0 or the tip for a nominal one): `tip_force` (B, 4) a
    downward force on the tip, F0 + A sin(w t + psi), as (F0, A, w, psi); `wall_motion`
    (B, 3) the object's position, wall + a sin(w t + psi), as (a, w, psi); the IMU sits
    on segment `imu_segment` (B,), at the end of the levers `imu_lever` (B, K).
    """
    dt = scalars[0]
    steps_per_ms = int(scalars[1])
    rt, manifold_gain, lag, p_atm = scalars[2], scalars[3], scalars[4], scalars[5]
    pump_free, stall_pa = scalars[6], scalars[7]
    pulsation, stroke_rad_s = scalars[8], scalars[9]
    channel_diameter, viscosity = scalars[10], scalars[11]
    stiffening = scalars[12]
    k_contact, c_contact, g, h = scalars[13], scalars[14], scalars[15], scalars[16]
    n_batch = test.shape[0]
    _, n_steps, k = pressure.shape
    n_imu = tip_x.shape[1]
    pabs = np.empty(k)
    line = np.empty(k)
    valve_of = np.empty(k, np.int64)  # the group's valve pair driving each chamber, or -1
    theta = np.empty(k)
    omega = np.empty(k)
    alpha = np.empty(k)
    theta_prev = np.empty(k)
    omega_prev = np.empty(k)
    sin = np.empty(k)
    cos = np.empty(k)
    jx = np.empty(k)
    hist = np.empty(2 * k)  # BDF2's rate history, then the torques
    product = np.empty(2 * k)
    new_omega = np.empty(k)
    n_group = test.shape[1]
    open_in = np.empty(n_group)
    open_ex = np.empty(n_group)
    for b in range(n_batch):
        r = rows[b]
        supply = supply0[b]
        m_imu = imu_segment[b]
        load0, load_amp, load_w, load_psi = (
            tip_force[b, 0],
            tip_force[b, 1],
            tip_force[b, 2],
            tip_force[b, 3],
        )
        wall_amp, wall_w, wall_psi = wall_motion[b, 0], wall_motion[b, 1], wall_motion[b, 2]
        for j in range(k):
            valve_of[j] = -1
        for v in range(n_group):
            open_in[v] = 0.0
            open_ex[v] = 0.0
            if test[b, v] >= 0:
                valve_of[test[b, v]] = v
        for j in range(k):
            pabs[j] = pabs0[b, j]
            line[j] = pabs0[b, j]
            theta[j] = theta0[b, j]
            omega[j] = omega0[b, j]
            alpha[j] = 0.0
            theta_prev[j] = theta[j] - dt * omega[j]
            omega_prev[j] = omega[j]
        s = 0  # the next IMU sample, at step next_sample
        next_sample = 0
        for n in range(n_steps):
            # the chain's pose, shared by the sensors and the bending step
            phi = 0.0
            for j in range(k):
                phi += theta[j]
                sin[j] = math.sin(phi)
                cos[j] = math.cos(phi)
            # the ideal sensors at this step's start
            if n == next_sample and s < n_imu:
                phid = 0.0
                phidd = 0.0
                ax = 0.0
                az = 0.0
                x = 0.0
                for j in range(k):
                    x += length[j] * sin[j]
                    if j <= m_imu:
                        lever = imu_lever[b, j]
                        phid += omega[j]
                        phidd += alpha[j]
                        ax += lever * (phidd * cos[j] - phid**2 * sin[j])
                        az += lever * (phidd * sin[j] + phid**2 * cos[j])
                st = sin[m_imu]
                ct = cos[m_imu]
                fz = az + g
                imu_force[r, s, 0] = ax * ct + fz * st
                imu_force[r, s, 1] = 0.0
                imu_force[r, s, 2] = -ax * st + fz * ct
                imu_rate[r, s, 0] = 0.0
                imu_rate[r, s, 1] = -phid
                imu_rate[r, s, 2] = 0.0
                tip_x[r, s] = x
                s += 1
                next_sample += steps_per_ms
            for j in range(k):
                pressure[r, n, j] = pabs[j] - p_atm

            # 1. valves (every perturbed chamber's, on the one schedule)
            t = n * dt
            for v in range(n_group):
                if test[b, v] < 0:
                    continue
                open_in[v] = _valve_step(
                    open_in[v],
                    _commanded(t, dt, inlet, inlet_delay[b, v, 0], inlet_delay[b, v, 1]),
                    lag,
                )
                open_ex[v] = _valve_step(
                    open_ex[v],
                    _commanded(t, dt, exhaust, exhaust_delay[b, v, 0], exhaust_delay[b, v, 1]),
                    lag,
                )
            # 2. gas: each chamber's line, channel and cavity (chamber_gas.py); the
            # inlets open at once share the one supply manifold
            m_in = 0.0
            for j in range(k):
                v = valve_of[j]
                cda_in = open_in[v] * inlet_cda[b, v] if v >= 0 else 0.0
                cda_ex = open_ex[v] * exhaust_cda[b, v] if v >= 0 else 0.0
                leak = leak_cda[b, j]
                if cda_in == 0.0 and cda_ex == 0.0 and leak == 0.0 and line[j] == pabs[j]:
                    continue  # nothing flows
                capacity = (cavity_volume[b, j] + compliance[b, j] * (2 * pabs[j] - p_atm)) / rt
                pabs[j], line[j], m_g = chamber_step(
                    pabs[j],
                    line[j],
                    supply,
                    cda_in,
                    cda_ex,
                    leak,
                    p_atm,
                    capacity,
                    line_volume[b, j] / rt,
                    channel_length[j],
                    channel_diameter,
                    viscosity,
                    rt,
                    dt,
                    orifice,
                )
                m_in += m_g
            load = (supply - p_atm) / stall_pa
            pump = pump_free * min(max(1.0 - load, 0.0), 1.0)
            pump *= 1.0 + pulsation * math.cos(stroke_rad_s * t + stroke_phase[b])
            supply = supply + manifold_gain * (pump - m_in)

            # 3. bending under the new pressures
            depth = 0.0
            for j in range(k):
                depth += length[j] * sin[j]
            acc = 0.0
            for j in range(k - 1, -1, -1):
                acc += length[j] * cos[j]
                jx[j] = acc
            depth -= wall[b]
            speed = 0.0
            for j in range(k):
                speed += jx[j] * omega[j]
            if wall_amp != 0.0:  # the object moves: depth and speed relative to it
                depth -= wall_amp * math.sin(wall_w * t + wall_psi)
                speed -= wall_amp * wall_w * math.cos(wall_w * t + wall_psi)
            load = load0
            if load_amp != 0.0:
                load += load_amp * math.sin(load_w * t + load_psi)
            force = 0.0
            if depth > 0:
                force = max(k_contact * depth + c_contact * speed, 0.0)
            force_n[r, n] = force
            gravity = 0.0
            for j in range(k - 1, -1, -1):
                if load == 0.0:
                    gravity += weight_g[j] * sin[j]
                else:  # a downward tip force acts like weight below every joint
                    gravity += (weight_g[j] + load * length[j]) * sin[j]
                gauge = pabs[j] - p_atm
                stiff = stiffness[b, j] * (1 + stiffening * gauge)
                hist_theta = (4.0 * theta[j] - theta_prev[j]) / 3.0
                hist[j] = (4.0 * omega[j] - omega_prev[j]) / 3.0
                hist[k + j] = (
                    moment[b, j] * gauge
                    - stiff * theta[j]
                    + k_ref[b, j] * (theta[j] - hist_theta)
                    - gravity
                    - force * jx[j]
                )
                theta_prev[j] = hist_theta  # the new theta's history part, for a moment
            for i in range(k):
                for j in range(2 * k):
                    product[j] = step_matrix[b, i, j] * hist[j]
                new_omega[i] = _sum(product)
            for j in range(k):
                hist_theta = theta_prev[j]
                alpha[j] = (3.0 * new_omega[j] - 4.0 * omega[j] + omega_prev[j]) / (2.0 * dt)
                theta_prev[j] = theta[j]
                omega_prev[j] = omega[j]
                omega[j] = new_omega[j]
                theta[j] = hist_theta + h * new_omega[j]

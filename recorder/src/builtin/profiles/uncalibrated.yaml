# A rig profile for the simulated rig (docs/simulator.md, 'Rig profiles').
# Use it with --rig sim:profile=FILE.
format: punctures-rig-profile
version: 1
name: uncalibrated
description: 'The simulator''s own values: datasheet figures, physics and estimates
  for a cast silicone actuator of the paper''s size (docs/simulator.md section 6).
  Fitted to nothing; the rig unit is drawn from the seed.'
params:
  gas:
    p_atm: 101325.0
    temperature_k: 293.15
    r_specific: 287.05
    gamma: 1.4
    laminar_ratio: 0.995
    viscosity_pa_s: 1.81e-05
  pneumatics:
    chamber_volume_ml: 5.0
    line_volume_ml: 1.8
    channel_diameter_mm: 1.0
    channel_lead_mm: 10.0
    chamber_compliance_ml_per_kpa: 0.15
    valve_orifice_mm: 0.8
    valve_cd: 0.65
    puncture_cd: 0.65
    valve_open_delay_ms: 6.0
    valve_close_delay_ms: 4.0
    valve_time_constant_ms: 1.5
    pump_flow_lpm: 3.0
    pump_stall_kpa: 55.0
    pump_stroke_hz: 70.0
    manifold_volume_ml: 20.0
    nominal_pressure_kpa: 20.0
  mechanics:
    chambers: 7
    segment_length_mm: 15.0
    segment_width_mm: 20.0
    segment_mass_g: 4.0
    tip_mass_g: 3.0
    bending_stiffness_nm_per_rad: 0.35
    pressure_stiffening_per_kpa: 0.015
    moment_nm_per_kpa: 0.0005
    damping_s: 0.0055
    modulus_per_k: 0.003411222923418046
    damping_per_k: -0.004
    gravity: 9.80665
    contact_stiffness_n_per_m: 300.0
    contact_damping_ns_per_m: 1.0
    contact_preload_mm: 3.0
  imu_noise:
    accel_noise_ug_per_rthz: 400.0
    gyro_noise_dps_per_rthz: 0.005
    accel_bias_mg_std: 30.0
    gyro_bias_dps_std: 2.0
    scale_error_std: 0.01
    cross_axis_std: 0.007
    misalignment_deg_std: 1.0
    accel_drift_mg: 3.0
    gyro_drift_dps: 0.1
    drift_period_s: 1800.0
  pressure_sensor:
    rate_hz: 500.0
    counts_per_kpa: 18.413999999999998
    offset_counts: 40.92
    noise_kpa: 0.08
  force_sensor:
    rate_hz: 80.0
    newton_per_count: 4.56e-06
    offset_counts: 8000.0
    noise_n: 0.002
  variation:
    chamber_volume_cv: 0.08
    compliance_cv: 0.1
    moment_cv: 0.08
    stiffness_cv: 0.06
    orifice_cv: 0.05
    valve_delay_std_ms: 0.8
    valve_open_jitter_ms: 0.3
    valve_close_jitter_ms: 0.2
    pressure_episode_std_kpa: 0.6
    pressure_chamber_std_kpa: 0.3
    supply_std_kpa: 2.0
    pump_pulsation: 0.5
    temperature_episode_std_k: 0.2
    temperature_drift_k: 1.0
    temperature_period_s: 1800.0
    residual_tip_mm: 0.01
    puncture_area_cv: 0.1
    contact_preload_std_mm: 0.15
  dt_ms: 1.0
  inter_episode_s: 1.0
provenance:
  method: defaults
  targets: {}
  seed: null
  code_version: ''
  recordings: []
  log: SimParams() as written in recorder/src/sim/params.py; no fit

# A rig profile for the simulated rig (docs/simulator.md, 'Rig profiles').
# Use it with --rig sim:profile=FILE.
format: punctures-rig-profile
version: 1
name: paper-calibrated
description: The simulated rig with its episode-to-episode variation and its estimated
  physics fitted to the paper's published dataset1 statistics (target paper-dataset1);
  every other parameter is the uncalibrated rig's, and the rig unit is drawn from
  the seed. Results on it are simulator results, not results of a real actuator.
params:
  gas:
    p_atm: 101325.0
    temperature_k: 293.15
    r_specific: 287.05
    gamma: 1.4
    laminar_ratio: 0.995
    viscosity_pa_s: 1.81e-05
  pneumatics:
    chamber_volume_ml: 8.355756515554232
    line_volume_ml: 1.9147646521838744
    channel_diameter_mm: 1.5992804083969614
    channel_lead_mm: 10.0
    chamber_compliance_ml_per_kpa: 0.14513946236378586
    valve_orifice_mm: 0.8
    valve_cd: 0.65
    puncture_cd: 0.6422508318199861
    valve_open_delay_ms: 6.0
    valve_close_delay_ms: 2.863442137014397
    valve_time_constant_ms: 1.2493313321037
    pump_flow_lpm: 3.0
    pump_stall_kpa: 55.0
    pump_stroke_hz: 70.0
    manifold_volume_ml: 20.714558853666748
    nominal_pressure_kpa: 11.30974419181787
  mechanics:
    chambers: 7
    segment_length_mm: 15.0
    segment_width_mm: 20.0
    segment_mass_g: 3.176651641244996
    tip_mass_g: 3.0
    bending_stiffness_nm_per_rad: 0.3506653342661585
    pressure_stiffening_per_kpa: 0.013142438824648635
    moment_nm_per_kpa: 0.0004904774220159365
    damping_s: 0.011693022951412765
    modulus_per_k: 0.003411222923418046
    damping_per_k: -0.004
    gravity: 9.80665
    contact_stiffness_n_per_m: 300.0
    contact_damping_ns_per_m: 1.0
    contact_preload_mm: 3.0
  imu_noise:
    accel_noise_ug_per_rthz: 419.2194719806802
    gyro_noise_dps_per_rthz: 0.005013156066331792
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
    valve_open_jitter_ms: 2.3595569811074766
    valve_close_jitter_ms: 0.1999825151159436
    pressure_episode_std_kpa: 0.797425698874938
    pressure_chamber_std_kpa: 0.22618951516433788
    supply_std_kpa: 7.332842611722784
    pump_pulsation: 0.9417766954549897
    temperature_episode_std_k: 0.20480027333500964
    temperature_drift_k: 4.995172304220315
    temperature_period_s: 1800.0
    residual_tip_mm: 0.012541136766647728
    puncture_area_cv: 0.4998655813094705
    contact_preload_std_mm: 0.15
  dt_ms: 1.0
  inter_episode_s: 1.0
provenance:
  method: paper calibration (punctures sim calibrate)
  targets:
    autoencoder error_ratio: 11.602272727272728
    autoencoder accuracy: 0.9684999999999999
    autoencoder precision: 0.97
    autoencoder recall: 0.96
    ocsvm accuracy: 0.9903
    ocsvm precision: 1.0
    ocsvm recall: 0.98
    iforest accuracy: 0.8959
    iforest precision: 0.83
    iforest recall: 1.0
  seed: 0
  code_version: softbot-punctures 0.1.0 (git eaedebf3ac2f)
  recordings: []
  log: "target: paper-dataset1 (the paper's published Dataset 1 statistics only)\n\
    optimiser: scipy.optimize.minimize(method='COBYLA') with bounds, on log parameters\n\
    evaluations: 97 (budget 150); stopped: the best objective fell by 0.00 (< 1) over\
    \ the last 27 evaluations\nobjective (sum of squared z-scores): 70.37 at the start,\
    \ 38.83 at the end (evaluation 70)\ncampaign fraction: 1\ncampaigns per evaluation:\
    \ 4 (seeds 0 to 3; the error ratio's geometric mean, the other statistics' means)\n\
    one-class SVM setting (profiled out, the paper gives none): nu 0.002, gamma 0.35\
    \ x scale at the start, nu 0.02, gamma 0.35 x scale at the end\nstarted from:\
    \ rig profile 'paper-calibrated' (/tmp/calib10/start-stage7.yaml, sha256 6e8e4c854a88cfe131cfd1be621a0cae403fe62c4c2e463b50ed7f7c2f3c13cd)\n\
    fitted parameters (start -> fitted, physical range):\n  variation.valve_open_jitter_ms:\
    \ 2.36 -> 2.36 [0, 3] ms\n  variation.valve_close_jitter_ms: 0.2 -> 0.2 [0, 3]\
    \ ms\n  variation.pressure_episode_std_kpa: 0.756 -> 0.7974 [0, 3] kPa\n  variation.pressure_chamber_std_kpa:\
    \ 0.2262 -> 0.2262 [0, 2] kPa\n  variation.supply_std_kpa: 7.333 -> 7.333 [0,\
    \ 8] kPa\n  variation.pump_pulsation: 0.9418 -> 0.9418 [0, 1]\n  variation.temperature_episode_std_k:\
    \ 0.2048 -> 0.2048 [0, 2] K\n  variation.temperature_drift_k: 4.995 -> 4.995 [0,\
    \ 5] K\n  variation.residual_tip_mm: 0.01254 -> 0.01254 [0, 0.2] mm\n  variation.puncture_area_cv:\
    \ 0.4999 -> 0.4999 [0, 0.5]\n  pneumatics.chamber_volume_ml: 8.356 -> 8.356 [2,\
    \ 15] mL\n  pneumatics.chamber_compliance_ml_per_kpa: 0.1461 -> 0.1451 [0.01,\
    \ 0.5] mL/kPa\n  pneumatics.channel_diameter_mm: 1.599 -> 1.599 [0.5, 3] mm\n\
    \  pneumatics.line_volume_ml: 1.915 -> 1.915 [0.2, 2] mL\n  pneumatics.puncture_cd:\
    \ 0.6423 -> 0.6423 [0.3, 0.85]\n  pneumatics.valve_close_delay_ms: 4.017 -> 2.863\
    \ [1, 15] ms\n  pneumatics.valve_time_constant_ms: 1.445 -> 1.249 [0.3, 5] ms\n\
    \  pneumatics.manifold_volume_ml: 20.7 -> 20.71 [5, 100] mL\n  pneumatics.nominal_pressure_kpa:\
    \ 11.31 -> 11.31 [5, 40] kPa\n  mechanics.bending_stiffness_nm_per_rad: 0.3528\
    \ -> 0.3507 [0.03, 1.5] N m/rad\n  mechanics.pressure_stiffening_per_kpa: 0.01324\
    \ -> 0.01314 [0, 0.05] 1/kPa\n  mechanics.moment_nm_per_kpa: 0.000491 -> 0.0004905\
    \ [0.0001, 0.002] N m/kPa\n  mechanics.damping_s: 0.01167 -> 0.01169 [0.001, 0.03]\
    \ s\n  mechanics.segment_mass_g: 3.919 -> 3.177 [1.5, 12] g\n  imu_noise.accel_noise_ug_per_rthz:\
    \ 385.8 -> 419.2 [200, 1000] ug/√Hz\n  imu_noise.gyro_noise_dps_per_rthz: 0.005013\
    \ -> 0.005013 [0.003, 0.02] deg/s/√Hz\nstatistics (paper, start, fitted):\n  autoencoder\
    \ error_ratio: 11.6, 20.39, 14.28\n  autoencoder accuracy: 0.9685, 0.9588, 0.9667\n\
    \  autoencoder precision: 0.97, 0.9782, 0.9648\n  autoencoder recall: 0.96, 0.9405,\
    \ 0.9702\n  ocsvm accuracy: 0.9903, 0.9661, 0.9691\n  ocsvm precision: 1, 0.9666,\
    \ 0.9703\n  ocsvm recall: 0.98, 0.9667, 0.969\n  iforest accuracy: 0.8959, 0.9255,\
    \ 0.9225\n  iforest precision: 0.83, 0.8763, 0.8766\n  iforest recall: 1, 0.9952,\
    \ 0.9893"

# Husarion ROSbot XL as in the WMINet paper: 332 x 325 x 133.5 mm, wheel diameter 100 mm,
# four-wheel skid steer. Wheelbase and track: Husarion ROSbot XL documentation values used by
# the paper's follow-up issue (0.170 m, 0.270 m).
name: rosbot_xl
drive: skid_steer
geometry:
  wheel_radius_m: 0.05
  wheelbase_m: 0.170
  track_m: 0.270
mounting:
  wheel_imu_radial_offset_m: 0.01     # hub DOTs sit ~1 cm off the axis (WID: 0.6-1.25 cm)
  wheel_imu_spin_axis_sensor: [0.0, 0.0, 1.0]
  chassis_imu_lever_arm_m: [0.05, 0.0, 0.06]
  chassis_imu_rpy_deg: [0.0, 0.0, 0.0]
  rtk_lever_arm_m: [0.0, 0.0, 0.20]
simulation:
  effective_radius_run_spread: 0.02   # per run: r_eff = r (1 + U(-x, x)), tyre wear / pressure / load
  effective_radius_wheel_spread: 0.003  # per wheel on top of that
  effective_track_factor: 1.5         # skid-steer turn slip (wheel-speed difference / rigid-body difference)
  icr_offset_m: 0.01                  # ICR ahead of the centre: lateral scrub of the reference point
  drive_slip_per_mps2: 0.01           # longitudinal slip ratio per m/s^2 of acceleration
  turn_slip_per_radps: 0.08            # mean over-spin ratio per rad/s of yaw rate (terrain)
  turn_slip_run_spread: 0.5           # per run: x (1 + U(-0.5, 0.5))
  roughness:
    heave_m: 0.0005
    roll_deg: 0.1
    pitch_deg: 0.1
    freq_hz: [2.0, 10.0]
    components: 3
    speed_ref_mps: 0.5
  rtk_noise_m: 0.015                  # 1-2 cm RTK noise, Gauss-Markov in time
  rtk_noise_vertical_m: 0.02
  rtk_noise_correlation_s: 1.0
  gt_yaw_noise_deg: 0.2
# The GNSS graphs' over-spin model for this vehicle, from its GNSS training runs (the outages
# preset's six training runs with RTK fixes, every fix given, the prior uninformative; python
# evaluation/vehicle_prior.py, evaluation/logs/gnss_outages.md "The ROSbot's over-spin"): the regressor's
# smoothing c with the smallest radius-scale error against the truth (0.043 % mean abs; 0.088 % with
# |yaw rate|), and the over-spin prior as the runs' mean and spread (0.090 +- 0.020 per rad/s; the
# default 0 +- 0.01 sat 5-11 sigma below the runs). The GNSS graphs only (as gnss_rho_sigma): without
# GNSS the graph keeps 0 +- 0.01 and |yaw rate| (the README says why).
gnss_graph_config:
  over_spin_smoothing_radps: 0.025
  slip_prior: 0.090
  slip_sigma: 0.020
# Their random walks (per sqrt(s)), chosen on the same preset's training runs with GNSS (the radius
# scale online after two minutes against the truth, python evaluation/gnss_calibration.py --split
# train on the six RTK runs; the outage errors, gnss_settings.py on the six standard ones): the
# defaults 1e-4 / 1e-3 let the estimates wander 0.1 % and 0.01 per rad/s in 100 s, where
# a run's tyres and terrain hold them; 1e-5 / 1e-4: largest online radius error 0.176 -> 0.141 %
# mean, outages smoothed 0.880 -> 0.872 m, online 1.424 -> 1.395 m (evaluation/logs/gnss_outages.md).
  rho_rw: 1.0e-5
  slip_rw: 1.0e-4

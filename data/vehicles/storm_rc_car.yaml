# STORM Electric 4WD Climbing Car of the MoRPINet recordings (../shared/data/morpinet/README.md):
# 385 x 260 x 205 mm, wheelbase 253 mm, tyre diameter 110 mm. Track is not given: 0.22 m assumed
# (overall width 0.26 m minus a tyre width). Five DOTs side by side on a plate at the front.
name: storm_rc_car
drive: ackermann_4wd
geometry:
  wheel_radius_m: 0.055
  wheelbase_m: 0.253
  track_m: 0.22
mounting:
  wheel_imu_radial_offset_m: 0.01
  wheel_imu_spin_axis_sensor: [0.0, 0.0, 1.0]
  chassis_imu_lever_arm_m: [0.15, 0.0, 0.08]
  chassis_imu_rpy_deg: [180.0, 0.0, 0.0]     # DOTs in x forward, y right, z down
  rtk_lever_arm_m: [0.0, 0.0, 0.15]
simulation:
  effective_radius_run_spread: 0.02
  effective_radius_wheel_spread: 0.005
  effective_track_factor: 1.2
  icr_offset_m: 0.0
  drive_slip_per_mps2: 0.02
  turn_slip_per_radps: 0.03            # mean over-spin ratio per rad/s of yaw rate (terrain)
  turn_slip_run_spread: 0.5           # per run: x (1 + U(-0.5, 0.5))
  roughness:
    heave_m: 0.001
    roll_deg: 0.3
    pitch_deg: 0.3
    freq_hz: [2.0, 12.0]
    components: 3
    speed_ref_mps: 1.0
  rtk_noise_m: 0.05                   # the Javad SIGMA-3N RTK is given as ~10 cm
  rtk_noise_vertical_m: 0.08
  rtk_noise_correlation_s: 1.0
  gt_yaw_noise_deg: 0.5

# Skoda Roomster of the WID car recordings (../shared/data/wid-car/README.md). Front-wheel drive,
# Ackermann steering (the simulator models skid steer only; this preset is for the WID adapter and
# for geometry). Radii are the effective rolling radii fitted there (front 0.288 m, rear 0.2925 m);
# wheelbase 2.617 m (published specification); track 1.44 m front / 1.475 m rear (effective, from data).
name: skoda_roomster
drive: ackermann_fwd
geometry:
  wheel_radius_m: 0.29
  wheelbase_m: 2.617
  track_m: 1.46
details:
  wheel_radius_front_m: 0.288
  wheel_radius_rear_m: 0.2925
  track_front_m: 1.435
  track_rear_m: 1.475
  overall_width_m: 1.684
mounting:
  wheel_imu_radial_offset_m: 0.01     # hub DOTs: 0.6-1.25 cm; radial DOTs: 14.2-16.5 cm
  wheel_imu_spin_axis_sensor: [0.0, 0.0, 1.0]
  chassis_imu_lever_arm_m: [0.0, 0.0, 0.0]   # not given in the dataset
  chassis_imu_rpy_deg: [0.0, 0.0, -90.0]     # CAR DOT: x right, y forward, z up
  # The antenna (the WID ground truth's point; every lever arm is measured from it): not given in
  # the dataset; 0.50 / 0.70 / 0.30 m ahead of the rear axle on 02 / 04 / 08 (06: noise), pooled
  # over the four shared trials by evaluation/wid_antenna.py. Leave-one-out runs fit their own.
  rtk_lever_arm_m: [-0.843, 0.0, 0.0]
# Smoother settings for this car's sensors (GraphConfig fields; the WID adapter passes them on).
# With the simulator-tuned weights the hub DOTs' IMU chains pull the graph's radius scale 1-1.6 %
# long on trials 04 and 06 (no network; final error 3.76 / 1.48 % against wheel odometry's
# 3.39 / 1.20 %). The gyros are what the model gets wrong at 15-26 rad/s: gyro noise x30 / x100 /
# x300 gave 3.45 / 3.35 / 3.35 % and 1.25 / 1.18 / 1.19 %; accelerometer noise x1000 instead
# (the IMU left as a gyro) 3.38 / 1.20 %. Chosen on 04 and 06 only.
# LM runs to a 1e-6 relative decrease here, not the default 1e-3: with the network the cost is
# flat along the radius scale on this car, and the default stopped before the optimum.
# ackermann: the car steers its front wheels, so the body turns about the rear axle (the kinematic
# bicycle model; the graph's default is skid steer about the centre, the simulator's vehicles).
# Physics of the drive above, not a choice among settings.
graph_config:
  gyro_noise_inflate: 100.0
  lm_relative_error_tol: 1.0e-6
  ackermann: true
simulation:
  effective_radius_run_spread: 0.01
  effective_radius_wheel_spread: 0.008
  effective_track_factor: 1.0
  icr_offset_m: 0.0
  drive_slip_per_mps2: 0.005
  turn_slip_per_radps: 0.0            # mean over-spin ratio per rad/s of yaw rate (terrain)
  turn_slip_run_spread: 0.5           # per run: x (1 + U(-0.5, 0.5))
  roughness:
    heave_m: 0.002
    roll_deg: 0.2
    pitch_deg: 0.2
    freq_hz: [1.0, 12.0]
    components: 3
    speed_ref_mps: 7.0
  rtk_noise_m: 0.01
  rtk_noise_vertical_m: 0.02
  rtk_noise_correlation_s: 1.0
  gt_yaw_noise_deg: 0.1

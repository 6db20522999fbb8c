# GNSS outages (issue: GNSS-aided smoothing): 10-15 minute runs at 0.2-0.8 m/s, mixed slalom,
# straight and arc legs, any heading, a standard (1-3 m) GNSS receiver with multipath outliers and
# dropouts. `wmigraph simulate --preset outages --gnss rtk` writes the same runs with RTK fixes.
# Train runs choose the GNSS factors' settings; test runs are scored only.
name: outages
vehicle: rosbot_xl
sensor: xsens_dot
seed: 15015
imu_rate_hz: 120
gt_rate_hz: 5
standstill_s: 10
imus: [front_left, front_right, rear_left, rear_right, chassis]
gnss:
  receiver: standard
groups:
  - name: train
    split: train
    count: 3
    duration_s: [600, 900]
    course: random
    axis_heading_deg: [-180, 180]
    leg_length_m: [8, 25]
    turn_deg: [30, 180]
    turn_radius_m: [0.6, 2.0]
    speed_mps: [0.2, 0.8]
    speed_changes: 6
    shapes: {slalom: 0.4, straight: 0.3, arc: 0.3}
    slalom_amplitude_m: [0.2, 0.6]
    slalom_wavelength_m: [2.0, 5.0]
    arc_deg: [90, 270]
    arc_radius_m: [1.5, 4.0]
  - name: test
    split: test
    count: 4
    duration_s: [600, 900]
    course: random
    axis_heading_deg: [-180, 180]
    leg_length_m: [8, 25]
    turn_deg: [30, 180]
    turn_radius_m: [0.6, 2.0]
    speed_mps: [0.2, 0.8]
    speed_changes: 6
    shapes: {slalom: 0.4, straight: 0.3, arc: 0.3}
    slalom_amplitude_m: [0.2, 0.6]
    slalom_wavelength_m: [2.0, 5.0]
    arc_deg: [90, 270]
    arc_radius_m: [1.5, 4.0]

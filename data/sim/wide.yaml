# Training set for the heading-invariant WMINet that the graph uses: the whole speed range of the
# simulator's presets (paper 0.06-0.35 m/s, varied 0.15-0.7, fast 0.25-0.9), every heading, every
# path shape. Training runs only (its own seed): the presets' test runs stay unseen. A quarter of
# the runs validate (by recording), and the network's variance is calibrated on them.
name: wide
vehicle: rosbot_xl
sensor: xsens_dot
seed: 777001
imu_rate_hz: 120
gt_rate_hz: 5
standstill_s: 10
imus: [front_left, front_right, rear_left, rear_right, chassis]
groups:
  - name: slow
    split: train
    count: 8
    duration_s: [120, 300]
    course: one_way
    axis_heading_deg: [-180, 180]
    speed_mps: [0.06, 0.35]
    speed_changes: 1
    shapes: {slalom: 1.0}
    slalom_amplitude_m: [0.25, 0.5]
    slalom_wavelength_m: [2.0, 4.0]
  - name: mid
    split: train
    count: 8
    duration_s: [120, 240]
    course: random
    axis_heading_deg: [-180, 180]
    leg_length_m: [4, 12]
    turn_deg: [30, 180]
    turn_radius_m: [0.4, 1.5]
    speed_mps: [0.15, 0.7]
    speed_changes: 3
    shapes: {slalom: 0.5, straight: 0.25, arc: 0.25}
    slalom_amplitude_m: [0.15, 0.6]
    slalom_wavelength_m: [1.5, 5.0]
    arc_deg: [90, 360]
    arc_radius_m: [1.0, 3.0]
  - name: fast
    split: train
    count: 8
    duration_s: [120, 240]
    course: random
    axis_heading_deg: [-180, 180]
    leg_length_m: [8, 25]
    turn_deg: [30, 180]
    turn_radius_m: [0.6, 2.0]
    speed_mps: [0.25, 0.9]
    speed_changes: 3
    shapes: {slalom: 0.4, straight: 0.3, arc: 0.3}
    slalom_amplitude_m: [0.2, 0.6]
    slalom_wavelength_m: [2.0, 5.0]
    arc_deg: [90, 270]
    arc_radius_m: [1.5, 4.0]

# Generalisation preset: any heading, a wider speed range, and mixed path shapes (slalom, straight
# legs, long arcs, random turns). 16 training and 4 test runs.
name: varied
vehicle: rosbot_xl
sensor: xsens_dot
seed: 31337
imu_rate_hz: 120
gt_rate_hz: 5
standstill_s: 10
imus: [front_left, front_right, rear_left, rear_right, chassis]
groups:
  - name: train
    split: train
    count: 16
    duration_s: [120, 300]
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
  - name: test
    split: test
    count: 4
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

# Faster and longer than any preset's test runs (issue: learned factors off their training data):
# 0.25-0.9 m/s with speed changes, 4-7 min, mixed slalom, straight and arc legs, any heading.
# Test runs only, never used for training or tuning: it measures what the shipped checkpoints
# (trained on the paper preset, 0.06-0.35 m/s) do where they were not trained.
name: fast
vehicle: rosbot_xl
sensor: xsens_dot
seed: 4242
imu_rate_hz: 120
gt_rate_hz: 5
standstill_s: 10
imus: [front_left, front_right, rear_left, rear_right, chassis]
groups:
  - name: test
    split: test
    count: 4
    duration_s: [240, 420]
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

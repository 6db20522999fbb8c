# The tiny sample recording shipped in data/sample/ for tests: 30 s, 10 s standstill at each end.
name: sample
vehicle: rosbot_xl
sensor: xsens_dot
seed: 1
imu_rate_hz: 120
gt_rate_hz: 5
standstill_s: 10
imus: [front_left, front_right, rear_left, rear_right, chassis]
groups:
  - name: test
    split: test
    count: 1
    duration_s: 30
    speed_transition_s: 1.5
    course: out_and_back
    axis_heading_deg: 10
    leg_length_m: 12
    speed_mps: 0.4
    shapes: {slalom: 1.0}
    slalom_amplitude_m: 0.3
    slalom_wavelength_m: 2.5

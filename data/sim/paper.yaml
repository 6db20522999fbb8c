# The WMINet paper's dataset, simulated: a ROSbot-XL driving periodic (slalom) paths up and down a
# field; 24 training runs of 2-5 min and 2 test runs of 2-4 min on a 12 m course.
# Every [lo, hi] is drawn uniformly per recording; see wmigraph/sim/scenario.py.
name: paper
vehicle: rosbot_xl          # data/vehicles/rosbot_xl.yaml
sensor: xsens_dot           # data/sensors/xsens_dot.yaml
seed: 20240611
imu_rate_hz: 120
gt_rate_hz: 5
standstill_s: 10
imus: [front_left, front_right, rear_left, rear_right, chassis]
groups:
  - name: train
    split: train
    count: 24
    duration_s: [120, 300]
    course: out_and_back
    axis_heading_deg: [-20, 20]
    leg_length_m: [8, 14]
    turn_radius_m: [0.5, 0.9]
    speed_mps: [0.25, 0.5]
    speed_changes: 1
    shapes: {slalom: 1.0}
    slalom_amplitude_m: [0.25, 0.5]
    slalom_wavelength_m: [2.0, 4.0]
  - name: test
    split: test
    count: 2
    duration_s: [120, 240]
    course: out_and_back
    axis_heading_deg: [-20, 20]
    leg_length_m: 12
    turn_radius_m: [0.5, 0.9]
    speed_mps: [0.25, 0.5]
    speed_changes: 1
    shapes: {slalom: 1.0}
    slalom_amplitude_m: [0.25, 0.5]
    slalom_wavelength_m: [2.0, 4.0]

# The WMINet paper's dataset, simulated: a ROSbot-XL driving periodic (slalom) paths from one end of
# a field to the other, along one course axis (within +-20 deg of east); 24 training runs of 2-5 min
# and 2 test runs of 2-4 min that advance 12 m along the axis (TDE's D = 12 m, as in the paper).
# One direction of travel, as in the paper's data: a nav-frame network can learn it.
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
    course: one_way
    axis_heading_deg: [-20, 20]
    speed_mps: [0.06, 0.35]
    speed_changes: 1
    shapes: {slalom: 1.0}
    slalom_amplitude_m: [0.25, 0.5]
    slalom_wavelength_m: [2.0, 4.0]
  - name: test
    split: test
    count: 2
    duration_s: [120, 240]
    course: one_way
    course_length_m: 12
    axis_heading_deg: [-20, 20]
    shapes: {slalom: 1.0}
    slalom_amplitude_m: [0.25, 0.5]
    slalom_wavelength_m: [2.0, 4.0]

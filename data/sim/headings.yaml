# Unseen-heading test set: the paper preset's test runs, but driven along a course axis 60-120 deg
# away from the paper preset's (within +-20 deg of east). Nav-frame networks
# trained on the paper preset have never seen these headings.
name: headings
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
    duration_s: [120, 240]
    course: one_way
    course_length_m: 12
    axis_heading_deg: [60, 120]
    shapes: {slalom: 1.0}
    slalom_amplitude_m: [0.25, 0.5]
    slalom_wavelength_m: [2.0, 4.0]

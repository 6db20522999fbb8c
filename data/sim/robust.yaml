# Real logs as they come, simulated: what held-back car recordings showed and no seed preset had.
# A long first rest with the vehicle idling (vibration) and creeping ~0.2-0.5 m a few seconds in,
# gyro biases drifting a few tenths of a deg/s as the sensors warm up, stops mid-run, and packet
# gaps of 0.1-3 s in single IMUs. Test runs only: evaluated beside the demo, never used to tune
# anything (`wmigraph simulate --preset robust --no-defects` gives the same runs without the
# sensor defects, for comparison). Every [lo, hi] is drawn per recording; see
# wmigraph/sim/scenario.py (motion) and wmigraph/sim/defects.py (defects).
name: robust
vehicle: rosbot_xl
sensor: xsens_dot
seed: 7001
imu_rate_hz: 120
gt_rate_hz: 5
standstill_s: 10
imus: [front_left, front_right, rear_left, rear_right, chassis]
defects:
  idle_vibration_acc_mps2: 0.3
  idle_vibration_gyr_radps: 0.003
  warmup_drift_dps: [0.1, 0.4]
  warmup_tau_s: [60, 180]
  gaps: {count: [1, 3], length_s: [0.1, 3.0], margin_s: 5.0}
groups:
  - name: test
    split: test
    count: 4
    duration_s: [200, 300]
    start_standstill_s: [40, 60]
    creep: {at_s: [3, 5], distance_m: [0.2, 0.5], hold_s: [3, 5]}
    stops: [1, 2]
    stop_s: [5, 15]
    course: random
    axis_heading_deg: [-180, 180]
    leg_length_m: [4, 12]
    turn_deg: [30, 180]
    turn_radius_m: [0.4, 1.5]
    speed_mps: [0.1, 0.35]
    speed_changes: 2
    shapes: {slalom: 0.6, straight: 0.2, arc: 0.2}
    slalom_amplitude_m: [0.15, 0.5]
    slalom_wavelength_m: [1.5, 4.0]
    arc_deg: [90, 270]
    arc_radius_m: [1.0, 3.0]

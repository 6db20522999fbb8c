# Movella (Xsens) DOT IMU, datasheet units. Sources:
#   noise and bias instability: the WMINet paper's Table 2 (Xsens DOT specification);
#   turn-on gyro bias 0.1-4 deg/s: measured at standstill on the WID car DOTs (../shared/data/wid-car README);
#   scale factors: WID CAR DOT reads 1.3 % low at rest; DOT spin agrees with its own filter within 0.3 %;
#   mounting tilt: WID hub DOT spin axes lie 0.3-1.6 deg from +z;
#   ranges: Xsens DOT specification (+-2000 deg/s, +-16 g).
#   Clock offset, drift and jitter are assumptions (DOT sync is done in software); stated as such.
name: xsens_dot
rate_hz: 120
gyroscope:
  noise_density_dps_rthz: 0.007
  bias_instability_dph: 10.0
  turn_on_bias_dps: [0.1, 4.0]     # per-axis magnitude uniform in this range, random sign
  scale_factor_std: 0.003
  range_dps: 2000.0
accelerometer:
  noise_density_ug_rthz: 120.0
  bias_instability_mg: 0.03
  turn_on_bias_mg: 10.0            # per-axis uniform in +-this (assumption: consumer MEMS zero-g offset)
  scale_factor_std: 0.007
  range_g: 16.0
misalignment_std_deg: 0.2          # axis non-orthogonality (assumption, typical MEMS)
mounting_tilt_std_deg: 1.0
bias_correlation_time_s: 100.0     # Gauss-Markov time constant for the bias instability
clock:
  offset_std_ms: 2.0
  drift_std_ppm: 20.0
  jitter_std_us: 100.0

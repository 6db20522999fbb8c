# Heading-invariant WMINet: wheel-frame (forward, lateral) displacements plus a log-variance per
# output, Gaussian NLL. Same backbone and optimiser settings as WMINet.
model: wminet_hi
imus: [front_left, rear_left]
window: 120
stride: 24
epochs: 400
batch_size: 128
lr: 0.002
seed: 0
val_fraction: 0.15
# Beyond the paper: remove each IMU's gyro turn-on bias from the standstill at the start (the
# recordings begin with 10 s at rest); the published WMINet takes raw samples.
bias_calibration_s: 8.0

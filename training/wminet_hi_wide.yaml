# The heading-invariant WMINet the graph uses, on the `wide` preset (every speed of the simulator's
# presets): wheel-frame (forward, lateral) + log-variance, Gaussian NLL, biases from the rests.
# 100 epochs: on the paper preset the validation NLL was best by epoch 13-26 and rose after while
# the RMSE stayed flat (over-confident variance); 400 epochs gave nothing more.
model: wminet_hi
imus: [front_left, rear_left]
window: 120
stride: 24
epochs: 100
batch_size: 128
lr: 0.002
seed: 0
val_fraction: 0.25
bias_calibration_s: 8.0

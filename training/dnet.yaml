# MoRPINet's D-Net on a chassis IMU (../shared/data/morpinet/README.md): 24-sample windows, L1 loss,
# Adam lr 2.5e-3, ReduceLROnPlateau (patience 20, factor 0.5), 300 epochs, batch 2048.
# The published training windows overlap by 50 % on 10 Hz RTK (stride 12); with the simulator's
# 5 Hz ground truth a window is one interval, so the stride is 24 (no overlap).
model: dnet
imus: [chassis]
window: 24
stride: 24
epochs: 300
batch_size: 2048
lr: 0.0025
lr_plateau_patience: 20
loss: l1
seed: 0
val_fraction: 0.15

# WMINet+WC: front and rear wheel on the same side; J = 0.5 MSE1 + 0.4 MSE2 + 0.1 L_d^2.
model: wminet_wc
imus: [front_left, rear_left]
window: 120
stride: 24
epochs: 400
batch_size: 128
lr: 0.002
seed: 0
val_fraction: 0.15
wc_weights: [0.5, 0.4, 0.1]

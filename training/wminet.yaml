# WMINet as published (Versano & Klein): Adam, lr 0.002, batch 128, 400 epochs, MSE on the five
# nav-frame (dx, dy) displacements of a 120-sample window. One network for both listed wheels.
model: wminet
imus: [front_left, rear_left]
window: 120
stride: 24
epochs: 400
batch_size: 128
lr: 0.002
seed: 0
val_fraction: 0.15

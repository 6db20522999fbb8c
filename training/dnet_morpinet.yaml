# D-Net on the real MoRPINet RC-car missions (wmigraph train --data morpinet:../shared/data/morpinet):
# the published setup (../shared/data/morpinet/README.md): 24-sample windows overlapping by 50 %
# (10 Hz RTK: stride 12), 6x24 raw input, L1 loss, Adam lr 2.5e-3, ReduceLROnPlateau (patience 20,
# factor 0.5), 300 epochs, batch 2048. Windows of all five chassis DOTs. The published training
# list (a, h, j, k, l, m, n, o, r; a is not shared): b, c, i are the adapter's test missions, and
# one of the eight training missions validates (by mission).
model: dnet
imus: [chassis_1, chassis_2, chassis_3, chassis_4, chassis_5]
window: 24
stride: 12
epochs: 300
batch_size: 2048
lr: 0.0025
lr_plateau_patience: 20
loss: l1
seed: 0
val_fraction: 0.15

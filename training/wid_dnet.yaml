# MoRPINet's D-Net on the WID car's chassis DOT (distance per 0.2 s window), for leave-one-trial-out:
#   wmigraph train --config training/wid_dnet.yaml --data wid:../shared/data/wid-car@02 --out models/wid_loo02/dnet.pt
# `wmigraph train --model all --data wid:PATH@02 --out DIR` trains it with the three wid_wminet*.yaml.
model: dnet
imus: [chassis]
window: 24
stride: 24
epochs: 300
batch_size: 256
lr: 0.0025
lr_plateau_patience: 20
loss: l1
seed: 0
val_fraction: 0.34

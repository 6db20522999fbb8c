# Heading-invariant WMINet for the WID car (left wheels), for leave-one-trial-out evaluation:
#   wmigraph train --config training/wid_wminet_hi.yaml --ensemble 3 --data wid:../shared/data/wid-car@02 --out models/wid_loo02/wminet_hi.pt
# (the trial after @ is held out as the test recording; the others train, one of them validates).
model: wminet_hi
imus: [front_left, rear_left]
window: 120
stride: 24
epochs: 150
batch_size: 128
lr: 0.002
seed: 0
val_fraction: 0.34
# Validate (and so calibrate the variance) on the training trial with the most precise reference,
# not a drawn one: against trial 06's reference (27 cm a step) a calibration cannot see a net's
# 2 cm error. Train it as a three-member ensemble (`--ensemble 3`; evaluation/wid_loo.py does): the
# members then share that trial, and the ensemble is calibrated there as one net.
validation: precise_reference
# The WID trials start with a few seconds at rest, not ten.
bias_calibration_s: 3.0
# One net serves the front and the rear wheels, 1.31 m ahead of and behind the wheelbase's middle:
# without the hubs' lever swing in a turn (wmigraph.windows.lever_swing_w_m; the predictions add it
# back from the chassis gyro), they share one target, the middle's step on their side.
swing_removed: true

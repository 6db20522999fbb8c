#!/usr/bin/env bash
# Reproduce the shipped checkpoints in data/checkpoints/paper/: simulate the paper preset (cached in
# the user cache) and train the published comparison models on it (WMINet, WMINet+WC, D-Net); the
# heading-invariant WMINet the graph uses is trained on the `wide` preset (every preset's speeds)
# and its variance calibrated on its validation recordings, the graph's inflation of it chosen by
# running the graph on them. Prints the time of each.
set -euo pipefail
cd "$(dirname "$0")/.."
paper=$(python -c "from wmigraph.cache import cached_simulation; print(cached_simulation('paper'))")
wide=$(python -c "from wmigraph.cache import cached_simulation; print(cached_simulation('wide'))")
mkdir -p data/checkpoints/paper
for model in ${MODELS:-wminet wminet_wc wminet_hi dnet}; do
  start=$(date +%s)
  if [ "$model" = wminet_hi ]; then
    wmigraph train --config training/wminet_hi_wide.yaml --data "$wide" --out data/checkpoints/paper/wminet_hi.pt
    wmigraph calibrate --model data/checkpoints/paper/wminet_hi.pt --data "$wide" --graph
  else
    wmigraph train --config "training/$model.yaml" --data "$paper" --out "data/checkpoints/paper/$model.pt"
  fi
  echo "$model: $(( $(date +%s) - start )) s"
done

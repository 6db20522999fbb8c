#!/usr/bin/env bash
# Reproduce the shipped checkpoints in data/checkpoints/paper/: simulate the paper preset (cached in
# the user cache) and train every model with its config in training/. Prints the time of each.
set -euo pipefail
cd "$(dirname "$0")/.."
data=$(python -c "from wmigraph.cache import cached_simulation; print(cached_simulation('paper'))")
mkdir -p data/checkpoints/paper
for model in ${MODELS:-wminet wminet_wc wminet_hi dnet}; do
  start=$(date +%s)
  wmigraph train --config "training/$model.yaml" --data "$data" --out "data/checkpoints/paper/$model.pt"
  echo "$model: $(( $(date +%s) - start )) s"
done

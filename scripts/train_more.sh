#!/usr/bin/env bash
# Train the VAE and then the diffusion stage of existing checkpoints further (resume), one
# category after another, into data/complete/runs/ (copy a run over the committed checkpoint
# when it beats it).
#   scripts/train_more.sh VAE_MINUTES DIFFUSION_MINUTES THREADS CATEGORY...
# Each category must have a run there first:
#   cp services/complete/checkpoints/C.{pt,state.pt,loss.csv,summary.json} data/complete/runs/
set -euo pipefail
cd "$(dirname "$0")/.."
vae=$1; diff=$2; threads=$3; shift 3
py=.venv/bin/python
for c in "$@"; do
  for stage in vae diffusion; do
    m=$vae; [ $stage = diffusion ] && m=$diff
    echo "$(date +%T) $c $stage ($m min, $threads threads)"
    $py -m services.complete.train --category "$c" --data "data/complete/$c" \
      --out "data/complete/runs/$c.pt" --stage $stage --minutes "$m" --threads "$threads" \
      >> "data/complete/runs/$c.train.log" 2>&1
  done
  echo "$(date +%T) done $c"
done

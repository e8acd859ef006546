#!/usr/bin/env bash
# Build the dataset and train the completion checkpoint of every category, one after another.
#   scripts/train_all.sh [MINUTES_PER_CATEGORY] [SHAPES] [VIEWS] [THREADS] [CATEGORIES...]
# Logs: data/complete/<category>/train.log; checkpoints: services/complete/checkpoints/.
set -euo pipefail
cd "$(dirname "$0")/.."
minutes=${1:-110}; shapes=${2:-300}; views=${3:-8}; threads=${4:-2}
shift $(( $# < 4 ? $# : 4 ))
cats=("$@"); [ ${#cats[@]} -eq 0 ] && cats=(apple bottle bowl box can hammer)
py=.venv/bin/python
mkdir -p services/complete/checkpoints
for c in "${cats[@]}"; do
  d=data/complete/$c
  if [ ! -f "$d/manifest.json" ]; then
    echo "$(date +%T) data $c ($shapes shapes x $views views)"
    $py -m services.complete.data --category "$c" --num-shapes "$shapes" --views-per-shape "$views" \
      --out "$d" --split train > "data/complete/$c.data.log" 2>&1
  fi
  echo "$(date +%T) train $c ($minutes min, $threads threads)"
  $py -m services.complete.train --category "$c" --data "$d" \
    --out "services/complete/checkpoints/$c.pt" --minutes "$minutes" --threads "$threads" \
    > "$d/train.log" 2>&1
  echo "$(date +%T) done $c"
done

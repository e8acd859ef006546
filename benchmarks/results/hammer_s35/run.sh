# session 35: hammer's diffusion stage retrained on views whose depth goes through the executor
# camera's own noise model (data --sensor executor), on top of session 33's recipe.
# Diagnosis first: the bench's 10 normal hammer scenes captured again under variants of the
# executor's noise (same draws; sensor_parts.txt), the committed checkpoint
PYTHONPATH=. python benchmarks/results/hammer_s35/scripts/sensor_parts.py hammer 10 \
    > sensor_parts.txt
# Data: session 33's recipe (../hammer_s33/run.sh) plus --sensor executor (403 s at 2 workers)
python -m services.complete.data --category hammer --num-shapes 1200 --views-per-shape 6 \
    --out data/complete/hammer_ex --split train --workers 2 --occlusion-prob 0.85 \
    --max-removed 0.8 --cube-half 0.28 --occluder-clearance footprint --occluder-ref-height 0.15 \
    --sensor executor
# a new diffusion stage on the committed checkpoint's SDF and VAE stages, replacing session 33's
# 60-minute stage (hammer stays at 120 minutes), 2 threads, alone
mkdir -p data/complete/s35 && cp services/complete/checkpoints/hammer.pt data/complete/s35/
python -m services.complete.train --category hammer --data data/complete/hammer_ex \
    --out data/complete/s35/hammer.pt --stage diffusion --reset-diffusion --minutes 60 \
    --threads 2
# its evaluation: the same 60 normal captures as ../hammer_s33/s33_60 (the committed checkpoint;
# this host reproduces its rows) and the same 30 pick trials as ../hammer_s33/pick_hammer_s33_30
python -m benchmarks complete --categories hammer --no-batch --levels normal --per-category 60 \
    --threads 1 --checkpoints data/complete/s35 --out benchmarks/results/hammer_s35/s35_60
python -m benchmarks pick --categories hammer --completion-only --trials-per-category 30 \
    --checkpoints data/complete/s35 --name pick_hammer_s35_30 --out benchmarks/results/hammer_s35
python benchmarks/results/hammer_s30/scripts/paired.py \
    benchmarks/results/hammer_s33/s33_60/complete.json benchmarks/results/hammer_s35/s35_60/complete.json
PYTHONPATH=. python benchmarks/results/hammer_s35/scripts/sensor_parts.py hammer 10 \
    --checkpoints data/complete/s35 --variants bench,clean,simple_like > sensor_parts_s35.txt
# not taken. Filling the mask's rim instead (committed checkpoint; the fill at 4 px):
PYTHONPATH=. python benchmarks/results/hammer_s35/scripts/fill_ab.py hammer 10 4
# the whole bench from clean worktrees with MASK_FILL_PX = 4: c89957e (nearest depth; its JSON
# overwritten), 5a01299 (a fitted plane; full_planefill/)
git worktree add /tmp/s35wt c89957e && cd /tmp/s35wt && python -m benchmarks complete --per-category 10
# MASK_FILL_PX back to 0 (off), the nearest-depth fill kept as the function

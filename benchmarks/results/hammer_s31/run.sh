# session 31. The diagnostics (README's first three sections), with the committed checkpoint:
PYTHONPATH=. python benchmarks/results/hammer_s31/scripts/oracle.py hammer 30 oracle_first30.json
PYTHONPATH=. python benchmarks/results/hammer_s31/scripts/oracle.py hammer 30 oracle_next30.json \
    --first 30
python benchmarks/results/hammer_s31/scripts/rank.py oracle_first30.json oracle_next30.json
PYTHONPATH=. python benchmarks/results/hammer_s31/scripts/scenes.py \
    1015003,1015016,1015028,1015022 bad_scenes.png
PYTHONPATH=. python benchmarks/results/hammer_s31/scripts/scenes.py \
    1015030,1015012,1015024,1015026 mid_scenes.png
B="python -m benchmarks complete --categories hammer --no-batch --levels normal --per-category 30"
$B --threads 1 --no-carve --out nocarve
$B --threads 1 --refine-steps 0 --out norefine
$B --threads 1 --refine-steps 30 --out ref30
$B --threads 1 --hypotheses 8 --out hyp8
git apply consensus.patch && SCG_CONSENSUS=4 $B --threads 1 --out cons4  # then git checkout
# Training: session 30's arm B recipe (its VAE and diffusion stage anew in the principal frame on
# session 20's SDF stage, 90 of hammer's 120 minutes) at 2 torch threads, alone on the machine
# (session 30 ran two arms at 1 thread each). Session 20's data, regenerated (its command in
# ../hammer_s29/run.sh, here with --workers 1: 976 s).
mkdir -p data/complete/s31 && cp services/complete/checkpoints/hammer.pt data/complete/s31/
python -m services.complete.train --category hammer --data data/complete/hammer_occ28 \
    --out data/complete/s31/hammer.pt --stage all --reset-vae --minutes 90 \
    --fractions 0,0.33333333,0.66666667 --threads 2 \
    --model '{"canonical_yaw": "principal", "diff_depth": 6, "kl_weight": 1e-6}'
# its evaluation, the same captures as ../hammer_s30/armB60 (the committed checkpoint) and the
# same pick trials as ../hammer_s30/pick_hammer_s30b_30.json, the two at a time
python -m benchmarks complete --categories hammer --no-batch --levels normal --per-category 60 \
    --threads 1 --checkpoints data/complete/s31 --out s31_60
python -m benchmarks pick --categories hammer --completion-only --trials-per-category 30 \
    --checkpoints data/complete/s31 --name pick_hammer_s31_30
python benchmarks/results/hammer_s30/scripts/paired.py \
    benchmarks/results/hammer_s30/armB60/complete.json s31_60/complete.json
python benchmarks/results/hammer_s28/scripts/compare.py \
    benchmarks/results/hammer_s30/armB60/complete.json s31_60/complete.json

# session 32: shadow tokens for hammer's denoiser.
# Data: session 20's hammer data regenerated with the shadow points (the same views: the shadow
# has its own rng), 692 s at --workers 2; run at 2e974e4, when 512 was the default and an image
# cut's wall covered only the object's box (the leak in README.md; fixed since)
python -m services.complete.data --category hammer --num-shapes 1200 --views-per-shape 6 \
    --out data/complete/hammer_shadow --split train --workers 2 --occlusion-prob 0.85 \
    --max-removed 0.8 --cube-half 0.28 --shadow-points 512
# a new diffusion stage with shadow tokens on the committed checkpoint's SDF and VAE stages, the
# 60 minutes session 30's diffusion stage had (hammer stays at 120 minutes), 2 threads, alone
mkdir -p data/complete/s32 && cp services/complete/checkpoints/hammer.pt data/complete/s32/
python -m services.complete.train --category hammer --data data/complete/hammer_shadow \
    --out data/complete/s32/hammer.pt --stage diffusion --reset-diffusion --minutes 60 \
    --threads 2 --model '{"cond_shadow": 512}'
# pictures of the shadow points, training views and bench scenes
PYTHONPATH=. python benchmarks/results/hammer_s32/scripts/shadow_views.py \
    data/complete/hammer_shadow data/complete/s32/hammer.pt shadow_views.png
# its evaluation: the same 60 captures as ../hammer_s30/armB60 (the committed checkpoint) and the
# same 30 pick trials as ../hammer_s30/pick_hammer_s30b_30.json, the two at a time
python -m benchmarks complete --categories hammer --no-batch --levels normal --per-category 60 \
    --threads 1 --checkpoints data/complete/s32 --out s32_60
python -m benchmarks pick --categories hammer --completion-only --trials-per-category 30 \
    --checkpoints data/complete/s32 --name pick_hammer_s32_30
python benchmarks/results/hammer_s30/scripts/paired.py \
    benchmarks/results/hammer_s30/armB60/complete.json s32_60/complete.json
python benchmarks/results/hammer_s28/scripts/compare.py \
    benchmarks/results/hammer_s30/armB60/complete.json s32_60/complete.json
# run 2: the same on the fixed data (the cut's wall over the whole image beyond the cut line),
# 685 s; 45 minutes of training (CI, the demo and a bench ran beside it for ~25 of them)
python -m services.complete.data --category hammer --num-shapes 1200 --views-per-shape 6 \
    --out data/complete/hammer_shadow2 --split train --workers 2 --occlusion-prob 0.85 \
    --max-removed 0.8 --cube-half 0.28 --shadow-points 512
mkdir -p data/complete/s32b && cp services/complete/checkpoints/hammer.pt data/complete/s32b/
python -m services.complete.train --category hammer --data data/complete/hammer_shadow2 \
    --out data/complete/s32b/hammer.pt --stage diffusion --reset-diffusion --minutes 45 \
    --threads 2 --model '{"cond_shadow": 512}'
python -m benchmarks complete --categories hammer --no-batch --levels normal --per-category 60 \
    --threads 1 --checkpoints data/complete/s32b --out s32b_60
python -m benchmarks pick --categories hammer --completion-only --trials-per-category 30 \
    --checkpoints data/complete/s32b --name pick_hammer_s32b_30
# the committed checkpoint on this host (it decodes in bfloat16 here, float32 on session 30's)
python -m benchmarks complete --categories hammer --no-batch --levels normal --per-category 60 \
    --threads 1 --out committed_60
python -m benchmarks pick --categories hammer --completion-only --trials-per-category 30 \
    --name pick_hammer_committed_30
for x in s32_60 s32b_60; do
    python benchmarks/results/hammer_s30/scripts/paired.py committed_60/complete.json $x/complete.json
    python benchmarks/results/hammer_s28/scripts/compare.py committed_60/complete.json \
        $x/complete.json
done
PYTHONPATH=. python benchmarks/results/hammer_s32/scripts/val_by_kind.py \
    data/complete/hammer_shadow data/complete/s32/hammer.pt > val_by_kind.txt
PYTHONPATH=. python benchmarks/results/hammer_s32/scripts/val_by_kind.py \
    data/complete/hammer_shadow services/complete/checkpoints/hammer.pt > val_by_kind_committed.txt

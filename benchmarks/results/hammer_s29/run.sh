# session 29: hammer's diffusion stage in the "principal" canonical frame (x along the visible
# points' longest horizontal extent, the camera on the -y side), a new 60-minute stage on the
# committed checkpoint's SDF and VAE stages (it replaces sessions 24 + 26's 45 + 15: 120 of 120
# minutes), on session 20's data
python -m services.complete.data --category hammer --num-shapes 1200 --views-per-shape 6 \
    --out data/complete/hammer_occ28 --split train --workers 2 --occlusion-prob 0.85 \
    --max-removed 0.8 --cube-half 0.28
mkdir -p data/complete/s29a && cp services/complete/checkpoints/hammer.pt data/complete/s29a/hammer.pt
python -m services.complete.train --category hammer --data data/complete/hammer_occ28 \
    --out data/complete/s29a/hammer.pt --stage diffusion --reset-diffusion \
    --model '{"canonical_yaw": "principal"}' --minutes 60 --threads 1
# arm B, at the same time on the other core: the same with a deeper denoiser (6 blocks, was 4)
mkdir -p data/complete/s29b && cp services/complete/checkpoints/hammer.pt data/complete/s29b/hammer.pt
python -m services.complete.train --category hammer --data data/complete/hammer_occ28 \
    --out data/complete/s29b/hammer.pt --stage diffusion --reset-diffusion \
    --model '{"canonical_yaw": "principal", "diff_depth": 6}' --minutes 60 --threads 1

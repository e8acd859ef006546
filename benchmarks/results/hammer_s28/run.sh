# session 28: hammer's data doubled (2,400 train-split shapes x 6 views; the first 1,200 drawn as
# session 20's), and a new diffusion stage on the committed checkpoint's SDF and VAE stages,
# 60 minutes (it replaces sessions 24 + 26's 45 + 15: 120 of 120 minutes)
python -m services.complete.data --category hammer --num-shapes 2400 --views-per-shape 6 \
    --out data/complete/hammer_occ28_2400 --split train --workers 2 --occlusion-prob 0.85 \
    --max-removed 0.8 --cube-half 0.28
mkdir -p data/complete/s28 && cp services/complete/checkpoints/hammer.pt data/complete/s28/hammer.pt
python -m services.complete.train --category hammer --data data/complete/hammer_occ28_2400 \
    --out data/complete/s28/hammer.pt --stage diffusion --reset-diffusion --minutes 60 --threads 1
# arm B, at the same time on the other core: the same, with a deeper denoiser (6 blocks, was 4)
mkdir -p data/complete/s28b && cp services/complete/checkpoints/hammer.pt data/complete/s28b/hammer.pt
python -m services.complete.train --category hammer --data data/complete/hammer_occ28_2400 \
    --out data/complete/s28b/hammer.pt --stage diffusion --reset-diffusion --model '{"diff_depth": 6}' \
    --minutes 60 --threads 1

#!/bin/bash
# session 23: the fresh 64x64-plane run stopped after its SDF (33 min) and VAE (33 min) stages,
# 1 min into diffusion; the VAE trained further, then the diffusion stage afresh on its latents
set -e
cd /work/main
P=.venv/bin/python
$P -m services.complete.train --category hammer --data data/complete/hammer_occ28 \
    --out data/complete/s23/hammer.pt --stage vae --minutes 20 --lr 5e-4 --threads 2
$P -m services.complete.train --category hammer --data data/complete/hammer_occ28 \
    --out data/complete/s23/hammer.pt --stage diffusion --minutes 32 --threads 2 --reset-diffusion

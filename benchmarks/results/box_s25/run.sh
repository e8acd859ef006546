# session 25: new VAE (KL weight 1e-6, was 1e-5) and diffusion on the committed box checkpoint's SDF stage
python -m services.complete.train --category box --data data/complete/box_occ \
    --out data/complete/s25/box.pt --stage all --reset-vae --model '{"kl_weight": 1e-6}' \
    --minutes 75 --fractions 0,0.4,0.6 --threads 2

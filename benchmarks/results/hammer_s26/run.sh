# session 26: session 24's hammer checkpoint (105 min), its diffusion stage 15 more minutes at a third of the lr (120 of 120)
python -m services.complete.train --category hammer --data data/complete/hammer_occ28 \
    --out data/complete/s26/hammer.pt --stage diffusion --minutes 15 --lr 3e-4 --threads 1

# session 30: hammer's VAE (and for arm A, also its SDF stage) trained in the "principal"
# canonical frame, so that the VAE learns the turned shapes the principal-frame diffusion stage
# of session 29 reads (tools/complete_gap.py there: the camera-frame VAE reads them 1.04 -> 1.26
# mm SDF L1). Session 20's data (its command in ../hammer_s29/run.sh). Both arms at the same
# time, 1 torch thread each.
# arm A: all three stages from scratch, 120 minutes (sdf 30, vae 30, diffusion 60)
python -m services.complete.train --category hammer --data data/complete/hammer_occ28 \
    --out data/complete/s30a/hammer.pt --fresh --minutes 120 --fractions 0.25,0.25,0.5 \
    --threads 1 --model '{"canonical_yaw": "principal", "diff_depth": 6, "kl_weight": 1e-6}'
# arm B: the committed checkpoint's SDF stage (session 20, 30 minutes) kept; a new VAE (30) and
# diffusion stage (60) in the principal frame: 120 of 120 minutes
mkdir -p data/complete/s30b && cp services/complete/checkpoints/hammer.pt data/complete/s30b/
python -m services.complete.train --category hammer --data data/complete/hammer_occ28 \
    --out data/complete/s30b/hammer.pt --stage all --reset-vae --minutes 90 \
    --fractions 0,0.33333333,0.66666667 --threads 1 \
    --model '{"canonical_yaw": "principal", "diff_depth": 6, "kl_weight": 1e-6}'

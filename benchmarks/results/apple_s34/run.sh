# session 34: apple's diffusion stage retrained on views whose box and cylinder occluders stand
# where the executor's clutter stands (session 33's rule, ../hammer_s33/), on 1,200 shapes instead
# of the 150 its 8-minute stage had (sessions 1-2); apple had used 35 of its 120 minutes.
# Data (2 workers, while the baselines below ran):
python -m services.complete.data --category apple --num-shapes 1200 --views-per-shape 6 \
    --out data/complete/apple_fp --split train --workers 2 --occlusion-prob 0.85 \
    --max-removed 0.8 --occluder-clearance footprint --occluder-ref-height 0.15
# the committed checkpoint on this host: 60 normal and 30 hard scenes
python -m benchmarks complete --categories apple --no-batch --levels normal --per-category 60 \
    --threads 1 --out committed_n60
python -m benchmarks complete --categories apple --no-batch --levels hard --per-category 30 \
    --threads 1 --out committed_h30
# a new diffusion stage on the committed SDF and VAE stages, 60 minutes at 2 threads, alone
mkdir -p data/complete/s34 && cp services/complete/checkpoints/apple.pt data/complete/s34/
python -m services.complete.train --category apple --data data/complete/apple_fp \
    --out data/complete/s34/apple.pt --stage diffusion --reset-diffusion --minutes 60 \
    --threads 2 2>&1 | tee train.log
# its evaluation: the same 60 normal and 30 hard captures (1 thread, two at a time), validation
# by band on the new data's 720 held-out views, and 30 completion pick trials with each
python -m benchmarks complete --categories apple --no-batch --levels normal --per-category 60 \
    --threads 1 --checkpoints data/complete/s34 --out s34_n60
python -m benchmarks complete --categories apple --no-batch --levels hard --per-category 30 \
    --threads 1 --checkpoints data/complete/s34 --out s34_h30
for l in n60 h30; do
    python benchmarks/results/hammer_s30/scripts/paired.py committed_$l/complete.json \
        s34_$l/complete.json
done > paired.txt
PYTHONPATH=. python benchmarks/results/hammer_s33/scripts/val_by_band.py data/complete/apple_fp \
    services/complete/checkpoints/apple.pt data/complete/s34/apple.pt > val_by_band.txt
python -m benchmarks pick --categories apple --completion-only --trials-per-category 30 \
    --name pick_apple_committed_30 --out .
python -m benchmarks pick --categories apple --completion-only --trials-per-category 30 \
    --checkpoints data/complete/s34 --name pick_apple_s34_30 --out .
# taken: copied to services/complete/checkpoints/apple.pt; its .loss.csv, .png and .summary.json
# are the committed SDF and VAE rows plus this run's diffusion rows
PYTHONPATH=. python benchmarks/results/apple_s34/merge_curves.py services/complete/checkpoints \
    data/complete/s34 services/complete/checkpoints
# the full bench, from a clean worktree of the commit that took the checkpoint
git worktree add /tmp/s34wt HEAD && cd /tmp/s34wt && python -m benchmarks complete --per-category 10
# the pick bench's 10 apple completion trials with the new checkpoint, merged
python -m benchmarks pick --categories apple --completion-only --trials-per-category 10 \
    --name pick_apple10_s34 --out benchmarks/results/apple_s34
python -m benchmarks pick --categories apple --completion-only --no-fallback \
    --trials-per-category 10 --name pick_apple10_nofallback_s34 --out benchmarks/results/apple_s34
python -m benchmarks pick --merge benchmarks/results/pick.json \
    benchmarks/results/apple_s34/pick_apple10_s34.json --name pick --out benchmarks/results
python -m benchmarks pick --merge benchmarks/results/pick_no_fallback.json \
    benchmarks/results/apple_s34/pick_apple10_nofallback_s34.json --no-fallback \
    --name pick_no_fallback --out benchmarks/results

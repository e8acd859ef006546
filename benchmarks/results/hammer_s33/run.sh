# session 33: hammer's diffusion stage retrained on views whose box and cylinder occluders stand
# where the executor's clutter stands (clear of the hammer's footprint, not of its 17 cm bounding
# circle) and as tall (0.3-1.5 x max(hammer height, 15 cm)).
# Probes (40 shapes x 6 views, 1 worker; visible_by_kind.txt), the old rule and the new:
for a in "circle 0" "footprint 0.15"; do set -- $a
    python -m services.complete.data --category hammer --num-shapes 40 --views-per-shape 6 \
        --out /tmp/hp_$1_$2 --split train --occlusion-prob 0.85 --max-removed 0.8 \
        --cube-half 0.28 --occluder-clearance $1 --occluder-ref-height $2
done
python benchmarks/results/hammer_s33/scripts/visible_by_kind.py /tmp/hp_circle_0 \
    /tmp/hp_footprint_0.15 data/complete/hammer_fp > visible_by_kind.txt
# Data: session 20's hammer recipe (../hammer_s32/run.sh without the shadow) plus the two flags
python -m services.complete.data --category hammer --num-shapes 1200 --views-per-shape 6 \
    --out data/complete/hammer_fp --split train --workers 2 --occlusion-prob 0.85 \
    --max-removed 0.8 --cube-half 0.28 --occluder-clearance footprint --occluder-ref-height 0.15
# a new diffusion stage on the committed checkpoint's SDF and VAE stages, the 60 minutes session
# 30's diffusion stage had (hammer stays at 120 minutes), 2 threads, alone
mkdir -p data/complete/s33 && cp services/complete/checkpoints/hammer.pt data/complete/s33/
python -m services.complete.train --category hammer --data data/complete/hammer_fp \
    --out data/complete/s33/hammer.pt --stage diffusion --reset-diffusion --minutes 60 \
    --threads 2
# the committed checkpoint on this host (identical to ../hammer_s32/committed_60)
python -m benchmarks complete --categories hammer --no-batch --levels normal --per-category 60 \
    --threads 1 --out committed_60
# its evaluation: the same 60 captures as committed_60 and the same 30 pick trials as
# ../hammer_s32/pick_hammer_committed_30.json (26 of 30 on this kind of host), the two at a time
python -m benchmarks complete --categories hammer --no-batch --levels normal --per-category 60 \
    --threads 1 --checkpoints data/complete/s33 --out s33_60
python -m benchmarks pick --categories hammer --completion-only --trials-per-category 30 \
    --checkpoints data/complete/s33 --name pick_hammer_s33_30 --out .
python benchmarks/results/hammer_s30/scripts/paired.py committed_60/complete.json s33_60/complete.json
python benchmarks/results/hammer_s28/scripts/compare.py committed_60/complete.json \
    s33_60/complete.json
# taken: copied to services/complete/checkpoints/hammer.pt; its .loss.csv is the committed SDF and
# VAE rows plus this run's diffusion rows, .summary.json likewise
# 8 hypotheses instead of 4 with this checkpoint (hyp8_60; 2 threads): not taken
python -m benchmarks complete --categories hammer --no-batch --levels normal --per-category 60 \
    --threads 2 --hypotheses 8 --out hyp8_60
# the full bench, from a clean worktree of the commit that took the checkpoint
git worktree add /tmp/s33wt HEAD && cd /tmp/s33wt && python -m benchmarks complete --per-category 10
# the pick bench's 10 hammer completion trials with the new checkpoint, merged into pick.json and
# pick_no_fallback.json (the trials without completion do not read the checkpoint)
python -m benchmarks pick --categories hammer --completion-only --trials-per-category 10 \
    --name pick_hammer10_s33 --out .
python -m benchmarks pick --categories hammer --completion-only --no-fallback \
    --trials-per-category 10 --name pick_hammer10_nofallback_s33 --out .
python -m benchmarks pick --merge benchmarks/results/pick.json \
    benchmarks/results/hammer_s33/pick_hammer10_s33.json --name pick --out benchmarks/results
python -m benchmarks pick --merge benchmarks/results/pick_no_fallback.json \
    benchmarks/results/hammer_s33/pick_hammer10_nofallback_s33.json --no-fallback \
    --name pick_no_fallback --out benchmarks/results
# the other categories' views under both rules (30 shapes x 6 views each; not trained on)
for c in apple bottle bowl box can; do
    python -m services.complete.data --category $c --num-shapes 30 --views-per-shape 6 \
        --out /tmp/vp_$c --split train --occlusion-prob 0.85 --max-removed 0.8
    python -m services.complete.data --category $c --num-shapes 30 --views-per-shape 6 \
        --out /tmp/vpf_$c --split train --occlusion-prob 0.85 --max-removed 0.8 \
        --occluder-clearance footprint --occluder-ref-height 0.15
done  # visible_other_categories.txt: scripts/visible_by_kind.py on each
# validation SDF L1 by occluder kind and visible-fraction band on this data's 720 held-out views,
# the checkpoint before (git show d739e75:services/complete/checkpoints/hammer.pt) and this one
PYTHONPATH=. python benchmarks/results/hammer_s33/scripts/val_by_band.py data/complete/hammer_fp \
    /tmp/s30ck/hammer.pt services/complete/checkpoints/hammer.pt > val_by_band.txt
# the refinement's halved step (0.05) for hammer too, with this checkpoint (lr05_60; 2 threads):
# not taken
python -m benchmarks complete --categories hammer --no-batch --levels normal --per-category 60 \
    --threads 2 --refine-lr-categories box=0.1 --out lr05_60

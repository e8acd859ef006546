# session 37: the rim as camera rays (InferenceConfig.rim_use "rays" / "condition_rays").
# A/B at 2acf4a9 (the modes added, defaults unchanged), two runs at a time, 1 torch thread:
C="python -m benchmarks complete --no-batch --levels normal --threads 1"
$C --categories hammer --per-category 10 --rim-categories hammer --rim-use rays \
    --out benchmarks/results/rim_s37/hammer_10_rays
$C --categories hammer --per-category 10 --rim-categories hammer --rim-use condition_rays \
    --out benchmarks/results/rim_s37/hammer_10_condition_rays
$C --categories hammer --per-category 60 --rim-categories hammer --rim-use condition_rays \
    --out benchmarks/results/rim_s37/hammer_60_condition_rays
$C --categories bottle --per-category 60 --rim-categories bottle --rim-use condition_rays \
    --out benchmarks/results/rim_s37/bottle_60_condition_rays
for c in bottle box apple can bowl; do
    $C --categories $c --per-category 10 --rim-categories $c --rim-use condition_rays \
        --out benchmarks/results/rim_s37/${c}_10_condition_rays
done
python benchmarks/results/hammer_s30/scripts/paired.py \
    benchmarks/results/hammer_s33/s33_60/complete.json \
    benchmarks/results/rim_s37/hammer_60_condition_rays/complete.json
python benchmarks/results/hammer_s30/scripts/paired.py \
    benchmarks/results/rim_s36/bottle_60/complete.json \
    benchmarks/results/rim_s37/bottle_60_condition_rays/complete.json
# completion picks, the embedded stack, two runs at a time (against ../rim_s36/pick_norim30_*)
for c in hammer bottle; do
    P="python -m benchmarks pick --categories $c --completion-only --trials-per-category 30 \
        --rim-categories $c --rim-use condition_rays --out benchmarks/results/rim_s37"
    $P --name pick_${c}30_condition_rays
    $P --seed 1700000 --name pick_${c}30_condition_rays_seed17
done
python benchmarks/results/rim_s37/scripts/pick_diff.py \
    benchmarks/results/rim_s36/pick_norim30_seed17.json \
    benchmarks/results/rim_s37/pick_hammer30_condition_rays_seed17.json hammer
# the defaults (589be5f: bottle and hammer, condition_rays), clean worktrees, alone: the whole
# bench (../complete.*), the rays' latency, fewer rays (681b604's flags)
python -m benchmarks complete --per-category 10
$C --categories hammer,bottle --per-category 10 --latency-baseline '{"rim_categories": []}' \
    --out benchmarks/results/rim_s37/latency_norim
$C --categories hammer,bottle --per-category 10 --rim-rays 64 --rim-ray-samples 8 \
    --refine-rim-rays 32 \
    --latency-baseline '{"rim_rays": 128, "rim_ray_samples": 12, "refine_rim_rays": 48}' \
    --out benchmarks/results/rim_s37/latency_64x8
# pick.json's bottle and hammer completion trials again, two at a time, then merged
P="python -m benchmarks pick --categories bottle,hammer --completion-only --out benchmarks/results/rim_s37"
$P --trials-per-category 10 --name pick_rim10_s37
$P --trials-per-category 10 --no-fallback --name pick_rim10_nofallback_s37
python -m benchmarks pick --merge benchmarks/results/pick.json \
    benchmarks/results/rim_s37/pick_rim10_s37.json --name pick --out benchmarks/results
python -m benchmarks pick --merge benchmarks/results/pick_no_fallback.json \
    benchmarks/results/rim_s37/pick_rim10_nofallback_s37.json --name pick_no_fallback \
    --out benchmarks/results
# then the whole pick bench once, at fec6859 (../pick.*, ../pick_no_fallback.*), side by side
python -m benchmarks pick --trials-per-category 10
python -m benchmarks pick --trials-per-category 10 --no-fallback --name pick_no_fallback

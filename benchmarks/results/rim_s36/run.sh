# session 36: the rim the camera dropped, sent apart from the cloud and used by the categories it
# helps (hammer, bottle; InferenceConfig.rim_categories). From clean worktrees of each commit.
# The whole bench (fd9f212; its files are ../complete.*), alone:
python -m benchmarks complete --per-category 10
# 60 normal scenes: hammer (against ../hammer_s33/s33_60, the committed checkpoint without the
# rim; this host reproduces its rows) and bottle with and without the rim, two runs at a time
python -m benchmarks complete --categories hammer --no-batch --levels normal --per-category 60 \
    --threads 1 --out benchmarks/results/rim_s36/hammer_60
python -m benchmarks complete --categories bottle --no-batch --levels normal --per-category 60 \
    --threads 1 --out benchmarks/results/rim_s36/bottle_60
python -m benchmarks complete --categories bottle --no-batch --levels normal --per-category 60 \
    --threads 1 --rim-categories hammer --out benchmarks/results/rim_s36/bottle_60_norim
python benchmarks/results/hammer_s30/scripts/paired.py \
    benchmarks/results/hammer_s33/s33_60/complete.json benchmarks/results/rim_s36/hammer_60/complete.json
python benchmarks/results/hammer_s30/scripts/paired.py \
    benchmarks/results/rim_s36/bottle_60_norim/complete.json benchmarks/results/rim_s36/bottle_60/complete.json
# picks (928ca82, the embedded stack: the segment service's rim through the orchestrator), alone
P="python -m benchmarks pick --categories bottle,hammer --completion-only --out benchmarks/results/rim_s36"
$P --trials-per-category 10 --name pick_rim10_s36
$P --trials-per-category 10 --no-fallback --name pick_rim10_nofallback_s36
$P --trials-per-category 30 --name pick_rim30_s36
$P --trials-per-category 30 --rim-categories '' --name pick_norim30_s36
$P --trials-per-category 30 --rim-use condition --name pick_rimcond30_s36
$P --trials-per-category 30 --seed 1700000 --name pick_rim30_seed17
$P --trials-per-category 30 --seed 1700000 --rim-categories '' --name pick_norim30_seed17
# the rim for bottle only (20d53bf): the whole bench again (../complete.*), alone, and bottle's
# 10 pick trials of pick.json and pick_no_fallback.json again
python -m benchmarks complete --per-category 10
P="python -m benchmarks pick --categories bottle --completion-only --out benchmarks/results/rim_s36"
$P --trials-per-category 10 --name pick_bottle10_s36
$P --trials-per-category 10 --no-fallback --name pick_bottle10_nofallback_s36
python -m benchmarks pick --merge benchmarks/results/pick.json \
    benchmarks/results/rim_s36/pick_bottle10_s36.json --name pick --out benchmarks/results
python -m benchmarks pick --merge benchmarks/results/pick_no_fallback.json \
    benchmarks/results/rim_s36/pick_bottle10_nofallback_s36.json --name pick_no_fallback \
    --out benchmarks/results

#!/usr/bin/env bash
# Writes the outputs that a refactor must leave unchanged, value by value, into OUT:
#   run3/        mjx-mouse run --duration 3 (trace.npz, summary.json)
#   experiment/  mjx-mouse experiment (the default: configs/paper.toml, 8 seeds)
#   individuals/ the experiment of configs/paper_individuals.toml, 2 seeds (a sweep with a seed
#                axis and parameter jitter)
#   x64/         a float64 sweep (12 cells, 2 s)
#   tune_METHOD/ one start of each tuning method, a few steps (history.json, best.json)
# Compare two such directories with: python benchmarks/compare_results.py OLD/NAME NEW/NAME
#   bash benchmarks/equivalence.sh OUT [MJX_MOUSE]   (MJX_MOUSE: the command, default mjx-mouse)
# PARTS (default "run3 experiment individuals x64 tune") names the outputs to write.
set -euo pipefail
out=$(realpath -m "$1"); cli=${2:-mjx-mouse}
mkdir -p "$out"
tmp=$(mktemp -d)
parts=" ${PARTS:-run3 experiment individuals x64 tune} "
want() { [[ "$parts" == *" $1 "* ]]; }
want run3 && $cli run --duration 3 --out "$out/run3" --json > "$out/run3.log" 2>&1
want experiment && $cli experiment --out "$out/experiment" --json > "$out/experiment.log" 2>&1
want individuals && $cli experiment --config "$(dirname "$0")/../configs/paper_individuals.toml" --seeds 2 \
  --out "$out/individuals" --json > "$out/individuals.log" 2>&1
cat > "$tmp/x64.toml" <<TOML
[sweep]
name = "x64"
output = "$out/x64"
[protocol]
base_speed_m_per_min = 6.0
t_split_s = 0.5
t_post_s = 1.5
duration_s = 2.0
fast_side = "right"
[model]
x64 = true
[fixed]
"cerebellum.enabled" = true
[axes]
"protocol.ratio" = { list = [1.5, 2.0] }
"cerebellum.alpha" = { list = [0.2, 0.4] }
seed = { list = [0, 1, 2] }
[individuals]
sd = 0.05
TOML
want x64 && $cli sweep "$tmp/x64.toml" --no-progress > "$out/x64.log" 2>&1
for m in gradient smoothed cma_es hybrid; do
  want tune || break
  case $m in
    gradient) extra='optimizer = "sgd"
backtrack = true
learning_rate = 0.4' ;;
    smoothed) extra='optimizer = "sgd"
learning_rate = 0.4
smooth_samples = 4
smooth_sigma = 0.2' ;;
    cma_es) extra='learning_rate = 0.1
population = 4
sigma = 0.5' ;;
    hybrid) extra='population = 4
sigma = 0.5
es_generations = 1
optimizer = "sgd"
learning_rate = 0.4' ;;
  esac
  cat > "$tmp/tune_$m.toml" <<TOML
[tune]
method = "$m"
objective = "gait"
output = "$out/tune_$m"
steps = 2
starts = 1
precision = "float64"
clip_norm = 1.0
$extra
settle_s = 0.1
[protocol]
duration_s = 0.4
base_speed_m_per_min = 6.0
[free]
"cpg.hip_threshold" = {lo = -0.2, hi = 0.5}
"cpg.omega" = {lo = 10.0, hi = 30.0}
[perturb]
"cpg.omega" = {scale = 1.2}
[targets]
stride_frequency_hz = 3.0
[target_weights]
stride_frequency_hz = 1.0
TOML
  $cli tune "$tmp/tune_$m.toml" --no-check > "$out/tune_$m.log" 2>&1
done
rm -rf "$tmp"
echo "equivalence outputs in $out"

#!/usr/bin/env bash
# The experiments of docs/results.md on the shipped checkpoints, one folder per scenario.
#
#   bash benchmarks/results.sh [OUT]      # OUT default runs/results; about 7 min on 2 cores
#
# Table II (128 robots; hac = go1_high_b10), the compliance experiment (64 robots) and
# the cable-pulley scenario (32 robots), each with its JSON, Markdown table and plots
# under OUT/<scenario>/. The tracking ablation has its own script
# (benchmarks/tracking_ablation.py: it trains four low levels).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-runs/results}"
mkdir -p "$OUT"
for s in table2-instant table2-constant; do
  hybrid-hac eval "$s" --controllers hac-low hac-analytic hac --num-envs 128 --out "$OUT/$s"
done
hybrid-hac eval compliance --controllers hac-low hac-analytic hac-hybrid hac --num-envs 64 \
  --out "$OUT/compliance"
hybrid-hac eval cable-pulley --controllers hac-low hac-analytic hac-hybrid hac --num-envs 32 \
  --out "$OUT/cable-pulley"

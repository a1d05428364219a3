#!/usr/bin/env bash
# The controller step of this checkout against another commit's, side by side.
#
#   bash benchmarks/ab_controller.sh REV [ROUNDS] [-- BENCH_ARGS...]
#
# Each round runs benchmarks/bench_controller.py (default: --low go1_low --high
# go1_high_b10) of REV (a git worktree under $TMPDIR) and of this checkout AT THE SAME
# TIME, one pinned to each of the first two cores, the cores swapped every round, so
# that both see the same host (a shared VM drifts by 2x within minutes; two runs one
# after the other do not compare). Prints per round both medians and p99s [ms], the
# in-run pin.crba reference [us] and the ratio this/REV of the medians; the last line
# `ab_controller_median_ratio=R` is the median ratio over the rounds. Pause other work
# first (a training run: kill -STOP its pid, kill -CONT after).
set -euo pipefail
cd "$(dirname "$0")/.."
REV="${1:?usage: ab_controller.sh REV [ROUNDS] [-- BENCH_ARGS...]}"
ROUNDS="${2:-4}"
shift $(($# < 2 ? $# : 2))
[[ "${1:-}" == "--" ]] && shift
ARGS=("$@")
((${#ARGS[@]})) || ARGS=(--low go1_low --high go1_high_b10)
PY="$(command -v python)"
HERE="$PWD"
WT="$(mktemp -d "${TMPDIR:-/tmp}/ab_controller.XXXXXX")"
trap 'git -C "$HERE" worktree remove --force "$WT" >/dev/null 2>&1 || true' EXIT
git worktree add -f --detach "$WT" "$REV" >/dev/null 2>&1

# median, p99 [ms] and crba [us] of one run of the tree $1 on core $2
run() {
  (cd "$1" && PYTHONPATH="$1" taskset -c "$2" "$PY" benchmarks/bench_controller.py "${ARGS[@]}" \
    2>/dev/null | awk -F'|' '/median step|p99 step|one pin.crba/ {gsub(/ /, "", $3); printf "%s ", $3} END { print "" }')
}
ratios=()
for ((i = 1; i <= ROUNDS; i++)); do
  if ((i % 2)); then a=0 b=1; else a=1 b=0; fi
  run "$WT" "$a" >"$WT/.ref" &
  run "$HERE" "$b" >"$WT/.new" &
  wait
  read -r rm rp rc <"$WT/.ref"
  read -r nm np nc <"$WT/.new"
  r=$(awk -v n="$nm" -v m="$rm" 'BEGIN { printf "%.3f", n / m }')
  ratios+=("$r")
  echo "round $i: $REV (core $a) median $rm p99 $rp crba $rc | this (core $b) median $nm p99 $np crba $nc | ratio $r"
done
printf '%s\n' "${ratios[@]}" | sort -n | awk '{ v[NR] = $1 } END {
  m = (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2
  printf "ab_controller_median_ratio=%.3f\n", m }'

#!/usr/bin/env bash
# Train the three shipped stage-two policies on a low-level checkpoint, then card them.
#
#   bash benchmarks/stage2.sh [LOW] [OUT] [ARGS...]  # LOW default go1_low, OUT runs/stage2
#
# Resumable: a run continues from OUT/<run>/checkpoint.pt when it exists (a finished one
# ends at once), so the script is started again after a stop.
#
# ARGS go to each `hybrid-hac train high` (e.g. `--set torch_threads=1` to leave a core
# free, with `taskset -c 0`; the script's own --alpha, --beta, --samples and --out come
# after them and win).
#
# The recipe of the shipped go1_high_*.pt (version 1.0.0): the observer's force in o'_t, the
# admittance law on it as the prior of the policy's mean (--law-prior), the continuous
# law form, compliance weight 50, 512 robots; 2 M samples for beta = 10, 3 M for
# beta = 30, 8 M for the impedance-conditioned policy (about 4.5 / 6.5 / 19 min on the
# 2-core VM with nothing else running). Then hybrid_hac.experiments.high_level_card on the
# three (about 12 min), its card in OUT/card.md. Copy the policies into hybrid_hac/assets/ with
# `python -c "from hybrid_hac.rl.train import policy_checkpoint; ..."` (see
# docs/model_card_go1_high.md).
set -euo pipefail
cd "$(dirname "$0")/.."
LOW="${1:-go1_low}"
OUT="${2:-runs/stage2}"
shift $(($# < 2 ? $# : 2))
mkdir -p "$OUT"
common=(--low "$LOW" --form continuous --force-input observer --num-envs 512 --no-progress
  --law-prior --set env.rewards.compliance=50 "$@")
# One run: resumed from its checkpoint when there is one; a run stopped before its budget
# (SIGTERM writes its checkpoint) stops the script, so that no card is made of it.
high() {
  local name="$1" dir="$OUT/$1" resume=()
  shift
  [[ -f "$dir/checkpoint.pt" ]] && resume=(--resume "$dir/checkpoint.pt")
  hybrid-hac train high "${common[@]}" "$@" "${resume[@]}" --out "$dir" >>"$OUT/$name.log" 2>&1
  if tail -n 5 "$OUT/$name.log" | grep -q "stopped by signal"; then
    echo "$name stopped before the end of its budget; start the script again"
    exit 0
  fi
}
high high_b10 --alpha 10 --beta 10 --samples 2000000
high high_b30 --alpha 10 --beta 30 --samples 3000000
high high_conditioned --conditioned --samples 8000000
low_args=()
[[ "$LOW" != go1_low ]] && low_args=(--low "$LOW")
python -m hybrid_hac.experiments.high_level_card --b10 "$OUT/high_b10/checkpoint.pt" \
  --b30 "$OUT/high_b30/checkpoint.pt" --conditioned "$OUT/high_conditioned/checkpoint.pt" \
  "${low_args[@]}" --num-envs-fit 16 --num-envs-table 64 --out "$OUT/card" \
  --card "$OUT/card.md" >"$OUT/card.log" 2>&1
tail -n 30 "$OUT/card.log"

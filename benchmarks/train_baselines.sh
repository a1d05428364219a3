#!/usr/bin/env bash
# Train the Table II comparison on one budget (docs/baselines.md): the HAC low level from
# scratch (preset hac_low_scratch), the DCC-style baseline (preset dcc) and the three
# PA-LOCO-style stages (teacher, student, residual), 60 M environment samples each, seed 1.
#
#   bash benchmarks/train_baselines.sh [OUT] [ARGS...]   # OUT default runs/baselines
#
# ARGS go to each `hybrid-hac train` (e.g. `--set torch_threads=1 --set env.num_threads=1`
# under `taskset -c 1`, to leave a core free).
#
# Resumable: each run continues from OUT/<run>/checkpoint.pt when it exists, and a finished
# run is passed over at once, so the script is simply started again after a stop (SIGTERM
# to the running `hybrid-hac train` writes its checkpoint; the script then stops). On
# another machine, put the saved checkpoints back at OUT/<run>/checkpoint.pt first. At
# about 3,000 samples/s on two cores each 60 M run takes about 5.5 h. The training curves
# of the three controllers, at the end:
#   python -m hybrid_hac.experiments.training_curves --run hac-low=OUT/hac_low_scratch \
#     --run dcc=OUT/dcc --run pa-loco=OUT/paloco_teacher,OUT/paloco_student,OUT/paloco_residual \
#     --out docs/img/baseline_training.png
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-runs/baselines}"
shift $(($# < 1 ? $# : 1))
EXTRA=("$@")
mkdir -p "$OUT"

# A preset run of stage one: resumed when its checkpoint exists.
low() {
  local name="$1" dir="$OUT/$1" resume=()
  [[ -f "$dir/checkpoint.pt" ]] && resume=(--resume "$dir/checkpoint.pt")
  hybrid-hac train low --config "$name" "${resume[@]}" --out "$dir" --no-progress \
    "${EXTRA[@]}" >>"$OUT/$name.log" 2>&1
}

# A PA-LOCO stage: resumed when its checkpoint exists, else begun from the previous stage's.
paloco() {
  local stage="$1" prev="$2" dir="$OUT/paloco_$1" from=()
  if [[ -f "$dir/checkpoint.pt" ]]; then
    from=(--resume "$dir/checkpoint.pt")
  elif [[ -n "$prev" ]]; then
    from=(--init-from "$OUT/paloco_$prev/checkpoint.pt")
  fi
  hybrid-hac train paloco --stage "$stage" "${from[@]}" --out "$dir" --no-progress \
    "${EXTRA[@]}" >>"$OUT/paloco_$stage.log" 2>&1
}

# "done" when a run's checkpoint has reached its budget, else "todo" (the interpreter is
# the one that runs hybrid-hac; a failure stops the script).
state() {
  "$(dirname "$(command -v hybrid-hac)")/python" - "$1" <<'PY'
import sys

import torch

from hybrid_hac.config import from_dict
from hybrid_hac.rl.paloco_train import PaLocoTrainConfig
from hybrid_hac.rl.train import LowLevelConfig

c = torch.load(sys.argv[1], map_location="cpu", weights_only=True)
cls = PaLocoTrainConfig if c["stage"] == "paloco" else LowLevelConfig
print("done" if c["samples"] >= from_dict(cls, c["config"]).total_samples else "todo")
PY
}

# A later stage must not begin from an unfinished one: stop with the run that stopped.
stopped() { echo "$1 stopped before the end of its budget; start the script again"; exit 0; }
for run in hac_low_scratch dcc paloco_teacher paloco_student paloco_residual; do
  case "$run" in
    paloco_teacher) paloco teacher "" ;;
    paloco_student) paloco student teacher ;;
    paloco_residual) paloco residual student ;;
    *) low "$run" ;;
  esac
  [[ "$(state "$OUT/$run/checkpoint.pt")" == done ]] || stopped "$run"
done
echo "all runs finished: $OUT"

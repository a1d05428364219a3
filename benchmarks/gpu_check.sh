#!/usr/bin/env bash
# GPU check of the MuJoCo Warp backend, in one call on a machine with an NVIDIA GPU.
#
#   OUT=/some/dir bash benchmarks/gpu_check.sh        # from the repository root
#
# Not run yet: no GPU machine was lent to the task that wrote it (see
# docs/benchmarks.md, "MuJoCo Warp backend"). What it does, each step capped by a
# timeout so that the whole fits in about 9 minutes (a device call's limit is 10):
#   1. installs mujoco-warp / warp-lang (and hybrid_hac, without dependencies) from the
#      wheels in .whl/ when that folder has any (the device machine reaches no package
#      index: put mujoco_warp-4.0.0-*.whl and warp_lang-1.19.0-*.whl there first;
#      warp-lang's wheel is about 150 MB);
#   2. records the versions and the GPU (env.json, nvidia_smi.csv);
#   3. a parity smoke on cuda: the CPU-device parity test's flat-ground scenario
#      (tests/sim/test_warp_backend.py), Warp on cuda against CPU MuJoCo, max
#      differences to parity_cuda.json (it also compiles the CUDA kernels for 4-5);
#   4. benchmarks/bench_env.py --backend warp --warp-device cuda with 4096 and 16384
#      robots (bench_env_warp_cuda_<n>.json);
#   5. benchmarks/bench_train.py on cuda with 4096 robots, about 2 minutes
#      (bench_train_warp_cuda_4096.json).
# Logs of every step go to $OUT/*.log; a step that fails or times out is recorded in
# $OUT/gpu_check.log and the next step still runs.
set -uo pipefail
cd "$(dirname "$0")/.."
OUT="${OUT:-$(mktemp -d)}"
mkdir -p "$OUT"
PY="${PYTHON:-python3}"
log() { echo "[gpu_check $(date +%T)] $*" | tee -a "$OUT/gpu_check.log"; }
run() {  # run NAME TIMEOUT_S CMD...: log the exit status and wall time of CMD
  local name=$1 limit=$2
  shift 2
  local t0=$SECONDS
  timeout "$limit" "$@" >"$OUT/$name.log" 2>&1
  log "$name: rc=$? in $((SECONDS - t0)) s (limit $limit s)"
}

if compgen -G ".whl/*.whl" >/dev/null; then
  run pip_warp 120 "$PY" -m pip install --no-index --find-links .whl mujoco-warp warp-lang
  "$PY" -c "import hybrid_hac" 2>/dev/null ||
    run pip_hybrid_hac 60 "$PY" -m pip install --no-deps -e .
fi

"$PY" - "$OUT/env.json" >>"$OUT/gpu_check.log" 2>&1 <<'EOF'
import json, platform, sys
import mujoco, mujoco_warp, numpy, warp as wp
wp.init()
info = {
    "python": platform.python_version(), "mujoco": mujoco.__version__,
    "mujoco_warp": mujoco_warp.__version__, "warp": wp.__version__,
    "numpy": numpy.__version__, "cuda_devices": wp.get_cuda_device_count(),
    "device": str(wp.get_device("cuda")) if wp.get_cuda_device_count() else None,
}
try:
    import torch
    info["torch"], info["torch_cuda"] = torch.__version__, torch.cuda.is_available()
except ImportError:
    info["torch"] = None
json.dump(info, open(sys.argv[1], "w"), indent=2)
EOF
log "env: $(tr -d '\n ' <"$OUT/env.json")"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv >"$OUT/nvidia_smi.csv" 2>&1

run parity_cuda 150 "$PY" - "$OUT/parity_cuda.json" <<'EOF'
import dataclasses, json, sys, time
sys.path.insert(0, "tests/sim")
import test_warp_backend as T  # the CPU-device parity scenario, here on cuda

cpu_cfg = T._cfg
T._cfg = lambda b, t: dataclasses.replace(cpu_cfg(b, t), warp_device="cuda")
t0 = time.perf_counter()
res = T._run(T.FLAT)
out = {k: float(res[k].max()) for k in ("pos", "ang", "joint", "reward")}
out["tolerance_pos_ang_joint"] = T.TOLERANCE["flat"]
out["within"] = all(out[k] <= t for k, t in zip(("pos", "ang", "joint"), T.TOLERANCE["flat"]))
out["wall_s_with_compile"] = time.perf_counter() - t0
json.dump(out, open(sys.argv[1], "w"), indent=2)
print(out)
EOF

for n in 4096 16384; do
  run "bench_env_$n" $((n == 4096 ? 120 : 180)) "$PY" benchmarks/bench_env.py \
    --backend warp --warp-device cuda --num-envs "$n" --memory-envs 0 --rounds 3 \
    --json "$OUT/bench_env_warp_cuda_$n.json"
done

run bench_train_4096 130 "$PY" benchmarks/bench_train.py --backend warp --warp-device cuda \
  --num-envs 4096 --iterations 3 --json "$OUT/bench_train_warp_cuda_4096.json"

log "done; results in $OUT"
ls -l "$OUT" >>"$OUT/gpu_check.log"

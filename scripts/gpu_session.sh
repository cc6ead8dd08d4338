#!/usr/bin/env bash
# One device call: install, GPU tests, then the throughput benchmark; results under $OUT.
# usage (on the device machine, Warp on PYTHONPATH): bash scripts/gpu_session.sh [quick|full]
set -uo pipefail
mode=${1:-full}
out=${OUT:-/tmp/out}; mkdir -p "$out"
export PYTHONUNBUFFERED=1
python3 -m pip install -q --no-deps --no-build-isolation --no-index -e . 2>&1 | tail -2
nvidia-smi --query-gpu=name,memory.total,clocks.max.sm,driver_version --format=csv | tee "$out/gpu.txt"
python3 -c "import torch, jax; print('torch', torch.__version__, 'jax', jax.__version__, jax.devices())" 2>&1 | tail -1 | tee -a "$out/gpu.txt"
python3 -m pytest -q -x tests/test_solver.py -k "cuda" 2>&1 | tail -5 | tee "$out/pytest_gpu.txt"
if [[ $mode == quick ]]; then
  python3 scripts/bench_throughput.py --device cuda:0 --sizes 16384x512 --precisions float32 --effect-sets oscillon \
    --peers torch,jax --json "$out/bench_quick.json" 2>&1 | grep -v '^{' | tail -20
elif [[ $mode == mini ]]; then
  python3 scripts/bench_throughput.py --device cuda:0 --sizes 16384x512 --precisions float32,float64 \
    --effect-sets oscillon,minimal --peers torch,jax --json "$out/bench_mini.json" 2>&1 | grep -v '^{' | tail -16
  timeout 120 python3 scripts/bench_throughput.py --device cuda:0 --sizes 16384x512 --precisions float32 \
    --effect-sets oscillon --loop-sizes none --peers torch-compile --json "$out/bench_compile.json" 2>&1 | grep -v '^{' | tail -4
elif [[ $mode == search ]]; then
  python3 scripts/oscillon_search.py --device cuda:0 --members ${MEMBERS:-16384} --periods ${PERIODS:-150} \
    --vary-hysteresis --json "$out/oscillon_search.json" --npz "$out/oscillon_candidates.npz"
else
  b="python3 scripts/bench_throughput.py --device cuda:0"
  $b --precisions float32 --effect-sets oscillon --peers torch,torch-compile,jax --json "$out/bench_f32.json" 2>&1 | grep -v '^{' | tail -16
  $b --precisions float64 --effect-sets oscillon --sizes 16384x512,65536x1024 --loop-sizes none --peers torch,jax \
     --json "$out/bench_f64.json" 2>&1 | grep -v '^{' | tail -8
  $b --precisions float32 --effect-sets minimal --sizes 16384x512 --loop-sizes none --peers "" --per-effect --scaling \
     --json "$out/bench_effects.json" 2>&1 | grep -v '^{' | tail -24
fi

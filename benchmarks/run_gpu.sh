#!/usr/bin/env bash
# All GPU measurements in one go, for a lent CUDA machine (see BENCHMARKS.md, "GPU").
# Expects warp-lang (and tensordict/torchrl for the TorchRL rollouts) importable and the package
# importable (e.g. `pip install --no-deps --target /tmp/fz .` and PYTHONPATH=/tmp/wp:/tmp/fz).
# Writes one JSON per benchmark, gpu.txt and errors.log into $OUT (default ./gpu_out).
set -u
OUT=${OUT:-gpu_out}
mkdir -p "$OUT"
nvidia-smi -L > "$OUT/gpu.txt" 2>&1
python3 -c "import torch; print(torch.__version__, torch.cuda.get_device_name(0))" >> "$OUT/gpu.txt" 2>&1
run() {  # name, timeout, command...
  local name=$1 limit=$2
  shift 2
  echo "== $name" >> "$OUT/errors.log"
  timeout "$limit" "$@" > "$OUT/$name.json" 2>> "$OUT/errors.log"
  echo "$name rc=$?" >> "$OUT/gpu.txt"
}
run fuzzy_gpu 120 python3 benchmarks/fuzzy_inference.py --device cuda --json
run wheeled_check 60 python3 benchmarks/wheeled_gpu_check.py
run wheeled_gpu 90 python3 benchmarks/wheeled_step.py --device cuda --sizes 4096,65536,1048576,16777216 --peers warp,torch --json
run wheeled_rollout 90 python3 benchmarks/wheeled_step.py --device cuda --sizes 4096,65536,1048576 --peers warp,torchrl --json
run soccer_gpu 90 python3 benchmarks/soccer_step.py --device cuda --sizes 4096,65536,1048576,16777216 --impls warp --budget 1.0 --repeats 2 --json
run soccer_rollout 90 python3 benchmarks/soccer_step.py --device cuda --sizes 4096,65536,1048576 --impls rollout --budget 1.0 --repeats 2 --json
cat "$OUT/gpu.txt"

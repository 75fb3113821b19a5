#!/usr/bin/env bash
# All GPU measurements in one go, for a lent CUDA machine (see BENCHMARKS.md, "GPU").
# Expects warp-lang (and tensordict/torchrl for the TorchRL rollouts) importable and the package
# importable (e.g. `pip install --no-deps --target /tmp/fz .` and PYTHONPATH=/tmp/wp:/tmp/fz).
# Writes one JSON per benchmark, gpu.txt and errors.log into $OUT (default ./gpu_out).
# The wheeled and soccer steps are timed for several CUDA builds in one run (--cuda-kernels, see
# envs/wheeled/kernels.py VARIANTS and envs/legged/kernels.py CUDA_VARIANTS): "plain" is the CPU
# build, the baseline. Results: benchmarks/results/gpu_2026-12-2*.md. Registers, local memory and
# code size of the builds need no card: python benchmarks/cuda_resources.py. Run the
# pytest from outside the checkout (cd /tmp) if the checkout's fuzzyrl/ shadows the install.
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
run wheeled_check 90 python3 benchmarks/wheeled_gpu_check.py
run cuda_agreement 300 python3 -m pytest -q -p no:cacheprovider -m gpu "$PWD/tests/envs/test_cuda_agreement.py"
run wheeled_gpu 200 python3 benchmarks/wheeled_step.py --device cuda --sizes 65536,1048576,16777216 --peers warp --cuda-kernels plain,unroll/128x4,baked/128x4,baked_rcp/128x4 --json
run wheeled_torch 60 python3 benchmarks/wheeled_step.py --device cuda --sizes 4096,16384 --peers warp,torch --json
run wheeled_p4 200 python3 benchmarks/wheeled_step.py --device cuda --preset p4 --sizes 65536,1048576 --peers warp --cuda-kernels rays4_rcp/64x8,split_rcp,split_rcp/128x8 --json
# where a split step's time goes (each launch alone, as a graph), P4 and soccer
run phases_p4 200 python3 benchmarks/step_phases.py --sim wheeled --preset p4 --n 1048576 --builds rays4_rcp/64x8,split_rcp/128x8 --json
run phases_soccer 240 python3 benchmarks/step_phases.py --sim soccer --n 4194304 --builds plain,split/128x4 --json
run wheeled_rollout 200 python3 benchmarks/wheeled_step.py --device cuda --sizes 4096,65536,1048576 --peers warp,torchrl,torchrl_graph1,torchrl_graph --json
# soccer: compiling each CUDA build of the big step takes tens of seconds; 16.8 M fields need ~2 min
run soccer_gpu 300 python3 benchmarks/soccer_step.py --device cuda --sizes 4194304,16777216 --impls warp --cuda-kernels plain,split/128x4,split/128x6 --budget 1.0 --repeats 2 --warmup 20 --json
run soccer_rollout 240 python3 benchmarks/soccer_step.py --device cuda --sizes 4096,65536,1048576 --impls warp,rollout,rollout_graph --rollout-max-bytes 2e10 --budget 1.0 --repeats 2 --json
run fuzzy_gpu 120 python3 benchmarks/fuzzy_inference.py --device cuda --json
run p1_learner 120 python3 benchmarks/p1_learning.py --device cuda --sizes 1024,16384 --steps 100 --json
cat "$OUT/gpu.txt"

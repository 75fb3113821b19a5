#!/usr/bin/env bash
# Time every program of one or more manifests (from programs.py) with the libtorch harness,
# interleaved (before/after programs alternate, so both see the same load), one thread.
#   benchmarks/libtorch_latency/run.sh BUILD_DIR CALLS REPEATS ROUNDS DIR1 [DIR2 ...]
set -euo pipefail
build=$1 calls=$2 repeats=$3 rounds=$4
shift 4
export OMP_NUM_THREADS=1
for round in $(seq "$rounds"); do
  for name in $(python3 -c "import json,sys; print(' '.join(json.load(open(sys.argv[1] + '/manifest.json'))))" "$1"); do
    for dir in "$@"; do
      args=$(python3 -c "import json,sys; e = json.load(open(sys.argv[1] + '/manifest.json')).get(sys.argv[2]); print(' '.join(map(str, [e['inputs'], *e.get('lead', [])])) if e else '')" "$dir" "$name")
      [ -z "$args" ] && continue
      read -r inputs lead <<< "$args"
      echo "== round $round $dir $name load $(cut -d' ' -f1-3 /proc/loadavg)"
      # shellcheck disable=SC2086
      "$build/latency" "$dir/$name.pt" "$inputs" "$calls" "$repeats" $lead
    done
  done
done

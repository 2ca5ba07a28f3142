#!/usr/bin/env bash
# The learner-on-a-device figures BENCHMARKS.md owes ("The learner on a device"), in one run on a
# GPU host (16 cores, one GPU): updates by device and batch, with and without --run.amp; the
# presets' collection with learning beside collection alone (15 actors); the ingest ceiling by
# decoder threads. About 7 minutes expected there; its steps' limits add up to 9. Its figures
# go to OUT (a table and a JSON line each).
#
#   tests/bench/gpu_host.sh OUT
#   DEVICE=cpu CELL_S=1 WORKERS=1 LIVE_S=5 tests/bench/gpu_host.sh OUT      # as tried on 2 CPU cores: 5 min
set -uo pipefail
out=${1:?"give a folder for the results"}
dev=${DEVICE:-cuda} cell=${CELL_S:-3} workers=${WORKERS:-15} live=${LIVE_S:-20}
here=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$out"
export PYTHONUNBUFFERED=1
run() {  # NAME SECONDS COMMAND...: its output to OUT/NAME.txt, its JSON lines to OUT/summary.jsonl
    local name=$1 limit=$2; shift 2
    echo "== $name: $* (at most ${limit}s)" >&2
    timeout "$limit" "$@" >"$out/$name.txt" 2>&1
    echo "   exit $? after $SECONDS s in all" >&2
    grep '^JSON ' "$out/$name.txt" >>"$out/summary.jsonl"
}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv >"$out/gpu.txt" 2>&1
run device 100 python "$here/bench_device.py" --seconds "$cell"
[ "$dev" = cpu ] || run device_amp 70 python "$here/bench_device.py" --devices "$dev" --amp --seconds "$cell"
run live_basic 140 python "$here/bench_pipeline.py" --preset "$here/../../configs/basic_gpu.toml" --device "$dev" \
    --workers "$workers" --seconds "$live" --port 47300
run live_deathmatch 140 python "$here/bench_pipeline.py" --preset "$here/../../configs/deathmatch_gpu.toml" \
    --device "$dev" --workers "$workers" --seconds "$live" --port 47320
run intake 90 python "$here/bench_pipeline.py" --intake --device "$dev" --workers "$workers" --decode-threads 0 2 \
    --seconds "$live" --port 47340
echo "done in $SECONDS s: $out/summary.jsonl" >&2

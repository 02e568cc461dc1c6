#!/bin/bash
# Env steps per second of one training run with 1 and 2 threads, interleaved A/B between two
# `wac` binaries in one sitting (issue 13 parts 2 and 4).
#
#   benches/threads.sh OLD_WAC NEW_WAC [REPS] [STEPS] [THREADS]     (from the repository root)
#
# For each of REPS rounds (default 3) runs, in this order, OLD --threads T and NEW --threads T
# for each T of THREADS (default "1 2"):
#   wac train --algo ddpg --steps STEPS --set train.eval_every=1000000 --threads T
# (STEPS default 20000: 10,000 updates at batch 256 after the default learning_starts) and
# prints one line per run from its summary.json, with the 1-minute load average before it and
# the cache-line round trip between CPUs 0 and 1 just before it (benches/pingpong.rs, ns: ~100
# when the two virtual CPUs share a cache, ~400 when not; see BENCHMARKS.md):
#   binary threads round load rtt_ns wall_s steps_per_s update_mean_us
# Compare within a round (same sitting): steps/s of NEW T=2 over NEW T=1 is the issue's 1.6x
# figure; NEW over OLD at T=1 is the single-thread change. Meaningful only on a quiet machine
# (load below 0.5 before the runs): on a shared machine with no free core a second thread
# cannot run beside the first.
set -euo pipefail
old=$1 new=$2 reps=${3:-3} steps=${4:-20000} threads=${5:-1 2}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cargo bench -q --bench pingpong --no-run 2>/dev/null
rtt() { cargo bench -q --bench pingpong 2>/dev/null | awk '{print $2}'; }
echo "binary threads round load rtt_ns wall_s steps_per_s update_mean_us"
for r in $(seq 1 "$reps"); do
  for t in $threads; do
    for b in old new; do
      bin=$old; [ "$b" = new ] && bin=$new
      load=$(cut -d' ' -f1 /proc/loadavg)
      ns=$(rtt)
      rm -rf "$work/run"
      "$bin" train --algo ddpg --steps "$steps" -q --no-report --out "$work/run" \
        --set train.eval_every=1000000 --threads "$t" >/dev/null
      python3 - "$work/run/summary.json" "$b" "$t" "$r" "$load" "$ns" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
print(sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5], sys.argv[6],
      round(s["wall_seconds"], 2), round(s["steps_per_second"], 1), round(s["update_mean_us"], 1))
PY
    done
  done
done

#!/bin/bash
# Steps, wall seconds and CPU seconds to the first hover success, one run at a time (issue 13).
#
#   benches/first_success.sh WAC OUT.csv NAME "KEY=V KEY=V" [ALGOS] [SEEDS]
#
# Trains each of ALGOS (default: "ddpg qac wac-no-bc") on each of SEEDS (default: "0 1 2 3 4")
# with `--steps 300000 --set train.stop_after_successes=1` plus the given `--set` overrides,
# niced, and appends one row per run to OUT.csv:
#   setting,algo,seed,first_success_step,first_success_wall_s,process_wall_s,cpu_s,steps,updates
# first_success_* are empty when the run did not meet hover success within 300,000 steps.
# cpu_s is the process's user + system CPU time (`/usr/bin/time`); with one thread it is the
# training thread's CPU time to the first success (plus the start-up and the evaluations).
# `wac-no-bc` is the default WAC with wac.bc_weight=0 (the paper's WAC, EXPERIMENTS.md).
# Every run has `--threads ${THREADS:-1}` (the issue's goal is for one core).
set -euo pipefail
wac=$1 out=$2 name=$3 sets=$4
algos=${5:-ddpg qac wac-no-bc}
seeds=${6:-0 1 2 3 4}
work=$(mktemp -d)
[ -s "$out" ] || echo "setting,algo,seed,first_success_step,first_success_wall_s,process_wall_s,cpu_s,steps,updates" >"$out"
for algo in $algos; do
  for seed in $seeds; do
    args=(train --seed "$seed" --steps 300000 -q --no-report --out "$work/run"
          --threads "${THREADS:-1}" --set train.stop_after_successes=1)
    case $algo in
      wac-no-bc) args+=(--algo wac --set wac.bc_weight=0.0) ;;
      *) args+=(--algo "$algo") ;;
    esac
    for s in $sets; do args+=(--set "$s"); done
    rm -rf "$work/run"
    /usr/bin/time -f "%e %U %S" -o "$work/time" nice -n 10 "$wac" "${args[@]}" >/dev/null
    read -r wall user sys <"$work/time"
    python3 - "$work/run" "$name" "$algo" "$seed" "$wall" "$user" "$sys" >>"$out" <<'PY'
import csv, json, sys
run, name, algo, seed, wall, user, sys_ = sys.argv[1:]
step = t = ""
with open(f"{run}/evals.csv") as f:
    for row in csv.DictReader(f):
        if row["hover_success"] in ("1", "true"):
            step, t = row["global_step"], row["wall_seconds"]
            break
s = json.load(open(f"{run}/summary.json"))
steps = s.get("steps", s.get("global_step", ""))
print(f"{name},{algo},{seed},{step},{t},{wall},{float(user) + float(sys_):.2f},{steps},{s.get('updates', '')}")
PY
  done
done
rm -rf "$work"

#!/bin/bash
# The update benchmark of two builds on 1 and 2 threads, interleaved, with the cache-line round
# trip between CPUs 0 and 1 before and after each round (issue 13 part 2; BENCHMARKS.md).
#
#   benches/sitting.sh OLD_UPDATE_BENCH NEW_UPDATE_BENCH [ROUNDS]     (from the repository root)
#
# The two arguments are executables of `benches/update.rs` (`cargo bench --bench update
# --no-run` prints the path; copy it away before building the other version). Per round
# (default 30): round trip (ns, benches/pingpong.rs), load average, OLD on 1 and 2 threads, NEW
# on 1 and 2 threads (us per update, DDPG, batch 256, 2,000 updates), two NEW one-thread runs
# side by side, round trip again:
#   round rtt_before load old_1t old_2t new_1t new_2t pair_a pair_b rtt_after
set -euo pipefail
old=$1 new=$2 rounds=${3:-30}
cargo bench -q --bench pingpong --no-run 2>/dev/null
rtt() { cargo bench -q --bench pingpong 2>/dev/null | awk '{print $2}'; }
u() { "$1" ddpg 256 2000 "$2" | tail -1 | cut -d' ' -f5; }
echo "round rtt_before load old_1t old_2t new_1t new_2t pair_a pair_b rtt_after"
for r in $(seq 1 "$rounds"); do
  rb=$(rtt)
  load=$(cut -d' ' -f1 /proc/loadavg)
  o1=$(u "$old" 1); o2=$(u "$old" 2); n1=$(u "$new" 1); n2=$(u "$new" 2)
  pair=$( (u "$new" 1) & (u "$new" 1); wait)
  echo "$r $rb $load $o1 $o2 $n1 $n2 $(echo $pair) $(rtt)"
done

#!/usr/bin/env bash
# Issue 13's first target, `decide/exact/6 <= 1.0x decide/orca/6` (criterion medians,
# the same run for each ratio), measured RUNS times: each run is one
# `cargo bench --bench decide` with only those two benchmarks (plus `exact_into/6`, the
# same decision into a reused `Decision`), and the ratio is taken within that run. One
# Markdown row per run, then how many runs met the target and the median ratio.
#
# On a shared or virtual machine the run-to-run spread of either benchmark is as large
# as the gap between them (5-10%, more in bursts), so one run says little; this script
# gives the distribution. A benchmark's place in the run can move its time too (on one
# machine whichever came later ran slower), so the runs alternate the order: odd runs
# measure `exact/6` first, even runs `orca/6` first (`DECIDE_ORCA_FIRST=1`), and the
# summary gives each order's median beside the overall one. Needs python3 (to read
# criterion's estimates.json).
#   benches/decide_ratio.sh [RUNS]        (default 5)
# Extra arguments go to the benchmark binary, e.g. `benches/decide_ratio.sh 5
# --measurement-time 10`.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/.." && pwd)"
runs="${1:-5}"
shift || true
if ! [[ "$runs" =~ ^[1-9][0-9]*$ ]]; then
  echo "decide_ratio.sh: RUNS must be a positive integer, got '$runs'" >&2
  exit 2
fi
if ! command -v python3 > /dev/null; then
  echo "decide_ratio.sh: needs python3 (to read criterion's estimates.json)" >&2
  exit 2
fi
cd "$repo"
cargo bench --locked --bench decide --no-run >&2
crit="$repo/target/criterion/decide"
log="$(mktemp)"
trap 'rm -f "$log"' EXIT
ratios=()
echo "| run | first | exact/6 (ns) | orca/6 (ns) | exact/6 / orca/6 | exact_into/6 (ns) |"
echo "| --- | --- | --- | --- | --- | --- |"
for ((r = 1; r <= runs; r++)); do
  if ((r % 2 == 0)); then
    first=orca
    export DECIDE_ORCA_FIRST=1
  else
    first=exact
    unset DECIDE_ORCA_FIRST
  fi
  if ! cargo bench --locked --bench decide -- 'decide/(exact|exact_into|orca)/6$' --noplot "$@" \
    > "$log" 2>&1; then
    cat "$log" >&2
    echo "decide_ratio.sh: run $r of the decide benchmark failed (its output above)" >&2
    exit 1
  fi
  # This run's medians (criterion's estimates.json): its row, then its ratio alone.
  out="$(python3 - "$crit" "$r" "$first" <<'EOF'
import json, sys
crit, run, first = sys.argv[1], int(sys.argv[2]), sys.argv[3]
m = {k: json.load(open(f"{crit}/{k}/6/new/estimates.json"))["median"]["point_estimate"]
     for k in ("exact", "orca", "exact_into")}
ratio = m["exact"] / m["orca"]
print(f"| {run} | {first} | {m['exact']:.1f} | {m['orca']:.1f} | {ratio:.3f} | {m['exact_into']:.1f} |")
print(f"{first}:{ratio:.3f}")
EOF
)"
  head -n 1 <<< "$out"
  ratios+=("$(tail -n 1 <<< "$out")")
done
python3 - "${ratios[@]}" <<'EOF'
import statistics, sys
runs = [(f, float(x)) for f, x in (a.split(":") for a in sys.argv[1:])]
r = [x for _, x in runs]
met = sum(1 for x in r if x <= 1.0)
print(f"\n{met} of {len(r)} runs met exact/6 <= 1.0x orca/6; median ratio {statistics.median(r):.3f} "
      f"(min {min(r):.3f}, max {max(r):.3f})")
for first in ("exact", "orca"):
    these = [x for f, x in runs if f == first]
    if these:
        print(f"{first}/6 measured first: {len(these)} run(s), median ratio "
              f"{statistics.median(these):.3f}")
EOF

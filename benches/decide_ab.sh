#!/usr/bin/env bash
# Two builds of the `decide` benchmark, run alternately (A, B, A, B, ...), RUNS times
# each: per run the criterion medians of `decide/exact/6` and `decide/orca/6` and their
# ratio, then each build's mean ratio. Alternating spreads the machine's drift over
# both builds, which one build measured after the other does not (on a shared or
# virtual machine the drift between runs is as large as the change being measured).
#
# A bench binary of a revision: check it out, `cargo bench --locked --bench decide
# --no-run`, and copy the `target/release/deps/decide-*` executable it names.
#   benches/decide_ab.sh A_BINARY B_BINARY [RUNS]        (default 5)
# Needs python3.
set -euo pipefail
if [ $# -lt 2 ]; then
  echo "usage: benches/decide_ab.sh A_BINARY B_BINARY [RUNS]" >&2
  exit 2
fi
a="$1"
b="$2"
runs="${3:-5}"
for bin in "$a" "$b"; do
  if ! [ -x "$bin" ]; then
    echo "decide_ab.sh: '$bin' is not an executable (a decide bench binary)" >&2
    exit 2
  fi
done
if ! [[ "$runs" =~ ^[1-9][0-9]*$ ]]; then
  echo "decide_ab.sh: RUNS must be a positive integer, got '$runs'" >&2
  exit 2
fi
if ! command -v python3 > /dev/null; then
  echo "decide_ab.sh: needs python3" >&2
  exit 2
fi
log="$(mktemp)"
results="$(mktemp)"
trap 'rm -f "$log" "$results"' EXIT
echo "| run | build | exact/6 (ns) | orca/6 (ns) | exact/6 / orca/6 |"
echo "| --- | --- | --- | --- | --- |"
for ((r = 1; r <= runs; r++)); do
  for x in A B; do
    bin="$a"
    [ "$x" = B ] && bin="$b"
    if ! "$bin" --bench --noplot 'decide/(exact|orca)/6$' > "$log" 2>&1; then
      cat "$log" >&2
      echo "decide_ab.sh: run $r of build $x failed (its output above)" >&2
      exit 1
    fi
    # criterion's summary lines: "decide/exact/6  time:   [low median high]".
    python3 - "$log" "$r" "$x" >> "$results" <<'PY'
import re, sys
text = open(sys.argv[1]).read()
scale = {"ps": 1e-3, "ns": 1.0, "µs": 1e3, "us": 1e3, "ms": 1e6}
m = {name: float(med) * scale[unit] for name, med, unit in
     re.findall(r"decide/(exact|orca)/6\s+time:\s+\[\S+ \S+ (\S+) (\S+)", text)}
if set(m) != {"exact", "orca"}:
    sys.exit("decide_ab.sh: no exact/6 and orca/6 medians in the benchmark's output")
print(f"{sys.argv[2]} {sys.argv[3]} {m['exact']:.1f} {m['orca']:.1f} {m['exact'] / m['orca']:.3f}")
PY
    tail -n 1 "$results" | awk '{printf "| %s | %s | %s | %s | %s |\n", $1, $2, $3, $4, $5}'
  done
done
python3 - "$results" <<'PY'
import sys
rows = [line.split() for line in open(sys.argv[1])]
for x in ("A", "B"):
    r = [float(row[4]) for row in rows if row[1] == x]
    print(f"\n{x}: mean exact/6 / orca/6 {sum(r) / len(r):.3f} over {len(r)} runs "
          f"(min {min(r):.3f}, max {max(r):.3f})")
PY

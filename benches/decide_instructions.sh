#!/usr/bin/env bash
# Instructions per call of one agent's decision among six (`decide/exact/6`'s inputs)
# and of ORCA's step on the same inputs (`decide/orca/6`'s), counted by Valgrind's
# callgrind in `examples/decide_loop.rs` (one block of 100,000 calls of each): the
# inclusive count of `riskshare::controller::decide_with` and of
# `riskshare::orca::orca_decide`, divided by the calls.
#
# Unlike a time, the count does not move with the machine's load, so it compares two
# builds exactly. It is not the target (a ratio of criterion medians:
# `benches/decide_ratio.sh`): the time also depends on latencies the count does not see
# (a 256-bit division or square root counts as one instruction).
#   benches/decide_instructions.sh
# Needs valgrind (`apt-get install valgrind`).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/.." && pwd)"
for tool in valgrind callgrind_annotate; do
  if ! command -v "$tool" > /dev/null; then
    echo "decide_instructions.sh: needs $tool (apt-get install valgrind)" >&2
    exit 2
  fi
done
cd "$repo"
cargo build --release --locked --example decide_loop >&2
out="$(mktemp)"
trap 'rm -f "$out"' EXIT
calls=100000
valgrind --tool=callgrind --callgrind-out-file="$out" target/release/examples/decide_loop 1 \
  > /dev/null 2>&1
report="$(callgrind_annotate --inclusive=yes "$out")"
count() {
  # The inclusive count of the function named $1 (one line ending in its name).
  local line
  line="$(grep -E "[: ]$1 " <<< "$report" | head -n 1 || true)"
  if [[ -z "$line" ]]; then
    echo "decide_instructions.sh: no function $1 in the profile (inlined into its caller?)" >&2
    exit 1
  fi
  awk -v calls="$calls" '{ gsub(",", "", $1); printf "%.0f", $1 / calls }' <<< "$line"
}
exact="$(count 'riskshare::controller::decide_with')"
orca="$(count 'riskshare::orca::orca_decide')"
echo "| decision | instructions per call |"
echo "| --- | --- |"
echo "| exact/6 | $exact |"
echo "| orca/6 | $orca |"
awk -v e="$exact" -v o="$orca" 'BEGIN { printf "exact/6 / orca/6: %.3f (instructions)\n", e / o }'

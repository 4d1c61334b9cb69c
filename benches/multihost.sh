#!/usr/bin/env bash
# Multi-host DDS benchmark: realtime swap at 20 Hz with 6 and 12 agent processes, on one
# host (launch.sh inside a private namespace, `lo` multicast on) and on 3 simulated
# hosts (launch_scripts/multihost.sh) at 0, 2 and 10 ms one-way delay, then 20 and 50 ms
# with 6 agents (where shares start to disagree). Per run: misses (steps whose command
# came late), agent-steps zeroed for answering a state more than --max-command-age steps
# old, state-to-command latency p50/p99 (the simulator's --stats), violations,
# and the share-disagreement figures of docs/method.md ("Agreement and smoothness"):
# pair observations with |w_ij + w_ji - 1| > 1e-9 and the largest gap.
# Needs root and `cargo build --release`. Prints a Markdown table.
#   benches/multihost.sh [STEPS]   (steps per run, default 300 = 15 s at 20 Hz)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/.." && pwd)"
steps="${1:-300}"
scn="$repo/scenarios/swap6.toml"
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
field() { python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(eval(sys.argv[2], {}, d))" "$@"; }
row() {
  local hosts="$1" n="$2" delay="$3" s="$4" sum="$5"
  printf "| %s | %s | %s | %s | %s | %s | %.0f | %.0f | %s | %s of %s | %.3g |\n" "$hosts" "$n" "$delay" \
    "$(field "$s" steps)" "$(field "$s" misses)" "$(field "$s" "aged_out")" \
    "$(field "$s" "latency_us['p50']")" "$(field "$s" "latency_us['p99']")" \
    "$(field "$sum" "trials[0]['violations']")" \
    "$(field "$sum" "trials[0]['share_disagreements']")" "$(field "$sum" "trials[0]['share_pairs']")" \
    "$(field "$sum" "trials[0]['share_disagreement_max']")"
}
echo "| hosts | agents | one-way delay (ms) | steps | misses | zeroed as too old | latency p50 (us) | p99 (us) | violations | share disagreements | largest gap |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
for n in 6 12; do
  unshare -n bash -c 'ip link set lo up; ip link set lo multicast on; exec "$@"' sh \
    "$repo/launch_scripts/launch.sh" "$scn" --agents "$n" --mode realtime --rate 20 \
    -- --max-steps "$steps" --stats "$out/one$n.json" >"$out/one$n.sum" 2>"$out/one$n.log" \
    || { echo "single host $n failed" >&2; grep -v rustdds "$out/one$n.log" | tail -5 >&2; exit 1; }
  row 1 "$n" - "$out/one$n.json" "$out/one$n.sum"
done
runs=("6 0" "6 2" "6 10" "12 0" "12 2" "12 10" "6 20" "6 50")
for r in "${runs[@]}"; do
  read -r n d <<< "$r"
  delay=(); [[ $d != 0 ]] && delay=(--delay-ms "$d")
  "$repo/launch_scripts/multihost.sh" "$scn" --hosts 3 --agents "$n" --mode realtime --rate 20 \
    "${delay[@]}" -- --max-steps "$steps" --stats "$out/mh$n-$d.json" >"$out/mh$n-$d.sum" 2>"$out/mh$n-$d.log" \
    || { echo "3 hosts $n agents $d ms failed" >&2; grep -v rustdds "$out/mh$n-$d.log" | tail -5 >&2; exit 1; }
  row 3 "$n" "$d" "$out/mh$n-$d.json" "$out/mh$n-$d.sum"
done

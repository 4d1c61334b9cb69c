#!/usr/bin/env bash
# Load benchmark of the ROS 2 nodes: 50 agent processes and the simulator in realtime at
# 20 Hz (2x real time for the swap's dt = 0.1 s), 200 steps, the swap of N = 50 with the
# scenario's method (the second edition's defaults), RUNS times, each run inside a private
# network namespace with only loopback (`lo` multicast on, needed beyond 12
# participants). One Markdown row per run: late fraction, applied commands by age (steps
# after the state they answer: 0 / 1 / 2 / 3+), agent-steps zeroed as too old
# (`--max-command-age`), min margin and violating states.
# What tests/faults.rs `fifty_agent_processes_in_realtime_at_20_hz_stay_safe` runs once.
# Needs root and `cargo build --release`.
#   benches/load.sh [RUNS] [SIMULATOR OPTIONS...]
# e.g. `benches/load.sh 10`, and without the command-age limit
# `benches/load.sh 8 --max-command-age 1000000` (docs/failures.md, "Load").
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/.." && pwd)"
runs="${1:-5}"
shift || true
if [[ "$(id -u)" != 0 ]]; then
  echo "load.sh: needs root (private network namespaces)" >&2
  exit 2
fi
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
echo "| run | late fraction | applied by age 0 / 1 / 2 / 3+ | zeroed as too old | min margin (m) | violating states |"
echo "| --- | --- | --- | --- | --- | --- |"
for ((r = 1; r <= runs; r++)); do
  unshare -n bash -c 'ip link set lo up; ip link set lo multicast on; exec "$@"' sh \
    "$repo/launch_scripts/launch.sh" "$repo/scenarios/swap6.toml" --agents 50 --mode realtime \
    --rate 20 --out "$out/run$r.mcap" -- --max-steps 200 --stats "$out/stats$r.json" \
    --discovery-timeout 90 "$@" >"$out/summary$r.json" 2>"$out/run$r.log" \
    || { echo "run $r failed" >&2; grep -v rustdds "$out/run$r.log" | tail -5 >&2; exit 1; }
  python3 - "$r" "$out/stats$r.json" "$out/summary$r.json" <<'PY'
import json, sys
run, stats, summary = sys.argv[1], json.load(open(sys.argv[2])), json.load(open(sys.argv[3]))
t = summary["trials"][0]
ages = " / ".join(str(a) for a in stats["applied_command_age_steps"])
print(f"| {run} | {stats['late_fraction']:.3f} | {ages} | {stats['aged_out']} | "
      f"{t['min_margin_m']:.3f} | {t['violations']} |")
PY
  rm -f "$out/run$r.mcap"
done

#!/usr/bin/env bash
# DDS benchmark of the ROS 2 nodes, inside a private network namespace (loopback only):
#  - lockstep steps per second with 6, 12 and 24 agent processes (+ the simulator);
#  - realtime at 50 Hz with 12 agents: state-to-command latency p50/p99 (odometry
#    published by the simulator -> the command stamped with it received back), with
#    the processes left to the scheduler and pinned one CPU each (launch.sh --pin-cpus).
# `lo` gets the MULTICAST flag (needed beyond 12 participants), so the simulator's
# odometry goes out once per sample by loopback multicast (src/ros/context.rs).
# Needs root and `cargo build --release`. Prints a Markdown table.
#   benches/ros_dds.sh [STEPS]   (lockstep steps per run, default 1000)
# RT_REPS (default 3): realtime runs per configuration, one row each (the spread is
# part of the result).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/.." && pwd)"
steps="${1:-1000}"
if [[ "${2:-}" != "--inside" ]]; then
  exec unshare -n bash "${BASH_SOURCE[0]}" "$steps" --inside
fi
ip link set lo up
# More than 12 RustDDS participants need loopback multicast (see src/ros/context.rs);
# it stays inside this namespace.
ip link set lo multicast on
out="$(mktemp -d)"
field() { python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(eval(sys.argv[2], {}, d))" "$@"; }
row() {
  local label="$1" n="$2" pin="$3" s="$4"
  printf "| %s | %s | %s | %s | %.2f | %.0f | %s | %s | %.0f | %.0f |\n" "$label" "$n" "$pin" "$(field "$s" steps)" \
    "$(field "$s" wall_s)" "$(field "$s" steps_per_s)" "$(field "$s" misses)" "$(field "$s" missing_risk)" \
    "$(field "$s" "latency_us['p50']")" "$(field "$s" "latency_us['p99']")"
}
echo "| run | agents | pinned | steps | wall (s) | steps/s | misses | lost risk | latency p50 (us) | p99 (us) |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
for n in 6 12 24; do
  "$repo/launch_scripts/launch.sh" "$repo/scenarios/swap6.toml" --agents "$n" --mode lockstep \
    -- --max-steps "$steps" --stats "$out/lock$n.json" >/dev/null 2>"$out/lock$n.log" \
    || { echo "lockstep $n failed" >&2; grep -v rustdds "$out/lock$n.log" | tail -5 >&2; exit 1; }
  row lockstep "$n" no "$out/lock$n.json"
done
for pin in no yes; do
  flag=(); [[ $pin == yes ]] && flag=(--pin-cpus)
  for ((r = 1; r <= ${RT_REPS:-3}; r++)); do
    "$repo/launch_scripts/launch.sh" "$repo/scenarios/swap6.toml" --agents 12 --mode realtime --rate 50 \
      "${flag[@]}" -- --max-steps 500 --stats "$out/rt12$pin.json" >/dev/null 2>"$out/rt12$pin.log" \
      || { echo "realtime 12 failed" >&2; grep -v rustdds "$out/rt12$pin.log" | tail -5 >&2; exit 1; }
    row "realtime 50 Hz" 12 "$pin" "$out/rt12$pin.json"
  done
done
rm -rf "$out"

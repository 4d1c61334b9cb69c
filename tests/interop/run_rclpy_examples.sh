#!/usr/bin/env bash
# The Python examples of examples/python/, against real riskshare nodes, inside a private
# network namespace that has only loopback:
#   1. a lockstep swap (scenarios/swap6.toml) with five riskshare agents and
#      examples/python/rclpy_agent.py as agent_5, recorded to a bag: the run must
#      complete, and the bag must hold the rclpy agent's commands;
#   2. a realtime swap watched by examples/python/watch_risk.py while
#      examples/python/set_allocation.py switches agent_0 to `equal` (the watcher must
#      see agent_0's RiskState change rule) and then tries a refused value.
# Prints one JSON line with what it saw; exits non-zero if a check failed. Needs root,
# the release binaries, RISKSHARE_PYTHON with rclpy, and riskshare_msgs for Python
# (launch_scripts/build_msgs_python.sh).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
bin="${RISKSHARE_BIN:-$repo/target/release}"
python="${RISKSHARE_PYTHON:-$repo/target/pyenv/bin/python}"
msgs_setup="${RISKSHARE_MSGS_PY:-$repo/target/riskshare_msgs_py/setup.sh}"
examples="$repo/examples/python"

if [[ "${1:-}" != "--inside" ]]; then
  [[ -f "$msgs_setup" ]] || { echo "run_rclpy_examples: $msgs_setup missing; run launch_scripts/build_msgs_python.sh" >&2; exit 2; }
  for b in riskshare-sim riskshare-agent; do
    [[ -x "$bin/$b" ]] || { echo "run_rclpy_examples: $bin/$b missing; cargo build --release first" >&2; exit 2; }
  done
  exec unshare -n bash "${BASH_SOURCE[0]}" --inside
fi

ip link set lo up
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# shellcheck disable=SC1090
source "$msgs_setup"
scn="$repo/scenarios/swap6.toml"
work="$(mktemp -d)"
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT

# 1. Lockstep, agent_5 in rclpy. swap6: six agents on a circle of radius 5 m, agent_k at
# angle 2 pi k / 6, each to its antipode. The rclpy agent takes no share of any pair's
# constraint; at half the others' speed they keep clear of it by themselves (at the same
# speed, 1 m/s, it runs into them: docs/ros.md).
goal="$("$python" -c 'import math; a = 2 * math.pi * 5 / 6; print(-5 * math.cos(a), -5 * math.sin(a))')"
# shellcheck disable=SC2086
"$python" "$examples/rclpy_agent.py" --name agent_5 --agents agent_{0..5} --goal $goal --u-max 0.5 --exit-after 5 \
  2>"$work/rclpy_agent.log" &
pids+=($!)
for k in 0 1 2 3 4; do
  "$bin/riskshare-agent" --scenario "$scn" --name "agent_$k" --mode lockstep \
    --exit-after-stale 5 2>"$work/agent$k.log" &
  pids+=($!)
done
sim_rc=0
"$bin/riskshare-sim" --scenario "$scn" --mode lockstep --out "$work/swap.mcap" \
  --discovery-timeout 30 --step-timeout 60 >"$work/summary.json" 2>"$work/sim.log" || sim_rc=$?
# The agents wait for a first odometry as long as it takes: after a failed simulator
# they are ended here (our own PIDs), not waited for.
if [[ $sim_rc != 0 ]]; then
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
fi
for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
pids=()
[[ $sim_rc == 0 ]] || { echo "run_rclpy_examples: riskshare-sim failed ($sim_rc)" >&2; grep -v rustdds "$work/sim.log" | tail -20 >&2; }

# 2. Realtime, watched, agent_0's rule switched.
"$bin/riskshare-sim" --scenario "$scn" --mode realtime --rate 10 --max-steps 400 \
  >/dev/null 2>"$work/rt_sim.log" &
pids+=($!)
for k in 0 1 2 3 4 5; do
  "$bin/riskshare-agent" --scenario "$scn" --name "agent_$k" --mode realtime \
    --exit-after-stale 5 2>"$work/rt_agent$k.log" &
  pids+=($!)
done
"$python" "$examples/watch_risk.py" --agents agent_0 --json --timeout 90 \
  >"$work/watch.jsonl" 2>"$work/watch.log" &
watch=$!
# Waits (up to 60 s) for a line of the watcher's that holds $1.
watched() {
  for _ in $(seq 600); do
    grep -q "$1" "$work/watch.jsonl" 2>/dev/null && return 0
    sleep 0.1
  done
  return 1
}
# The rule is switched once the watcher has seen it as it starts, and the watcher is
# stopped once it has seen the switch (the check below names what it missed).
watched '"allocation": "gated"' || true
set_ok=0
"$python" "$examples/set_allocation.py" agent_0 equal >"$work/set_ok.out" 2>&1 || set_ok=$?
set_bad=0
"$python" "$examples/set_allocation.py" agent_0 risk >"$work/set_bad.out" 2>&1 || set_bad=$?
watched '"allocation": "equal"' || true
kill -INT "$watch" 2>/dev/null || true
wait "$watch" || true
kill -INT "${pids[0]}" 2>/dev/null || true
for p in "${pids[@]:1}"; do kill -TERM "$p" 2>/dev/null || true; done
for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
pids=()

SUMMARY="$work/summary.json" BAG="$work/swap.mcap" WATCH="$work/watch.jsonl" \
SET_OK="$set_ok" SET_BAD="$set_bad" SET_BAD_OUT="$work/set_bad.out" \
AGENT_LOG="$work/rclpy_agent.log" "$python" - <<'PY'
import json, os, sys
from mcap.reader import make_reader

report = {"ok": True, "problems": []}
def problem(p):
    report["ok"] = False
    report["problems"].append(p)

try:
    run = json.load(open(os.environ["SUMMARY"]))["trials"][0]
    report["lockstep"] = {k: run[k] for k in ("steps", "completion_time_s", "violations",
                                              "min_margin_m")}
    if run["completion_time_s"] is None:
        problem("the lockstep swap with the rclpy agent did not complete")
    if run["violations"] != 0:
        problem(f"{run['violations']} violating states with the rclpy agent at 0.5 m/s")
except Exception as e:  # noqa: BLE001 - any failure to read is a failed check
    problem(f"no simulator summary: {e}")
    run = None
try:
    counts = {}
    with open(os.environ["BAG"], "rb") as f:
        for _schema, channel, _msg in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    report["bag"] = {t: counts.get(t, 0) for t in
                     ("/agent_5/cmd_vel", "/agent_5/risk", "/agent_0/cmd_vel", "/agent_5/odom")}
    if run is not None and counts.get("/agent_5/cmd_vel", 0) < run["steps"]:
        problem(f"the bag holds {counts.get('/agent_5/cmd_vel', 0)} commands of the rclpy "
                f"agent for {run['steps']} steps")
except Exception as e:  # noqa: BLE001
    problem(f"cannot read the bag: {e}")
report["rclpy_agent"] = open(os.environ["AGENT_LOG"]).read().strip().splitlines()[-1:]

lines = [json.loads(l) for l in open(os.environ["WATCH"]) if l.strip()]
seen = []
for l in lines:
    if not seen or seen[-1] != l["allocation"]:
        seen.append(l["allocation"])
report["watch"] = {"lines": len(lines), "allocations_in_order": seen}
if seen[:1] != ["gated"] or "equal" not in seen:
    problem(f"the watcher saw agent_0's rule go {seen}, expected gated then equal")
if os.environ["SET_OK"] != "0":
    problem(f"set_allocation agent_0 equal exited {os.environ['SET_OK']}")
bad = open(os.environ["SET_BAD_OUT"]).read().strip()
report["refused"] = bad
if os.environ["SET_BAD"] != "1" or "refused" not in bad:
    problem(f"set_allocation agent_0 risk was not refused: exit {os.environ['SET_BAD']}, {bad!r}")
print(json.dumps(report))
sys.exit(0 if report["ok"] else 1)
PY

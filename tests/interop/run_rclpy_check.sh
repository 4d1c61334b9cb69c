#!/usr/bin/env bash
# riskshare and real rclpy (rmw_fastrtps_cpp), inside a private network namespace that
# has only loopback: runs tests/interop/rclpy_check.py against riskshare-sim and six
# riskshare-agent processes (scenarios/swap6.toml).
#
#   run_rclpy_check.sh --mode realtime|lockstep --multicast on|off [--runs N] [--params]
#                      [--start together|rclpy-first] [--until-complete]
#
# realtime: rclpy is launched together with the riskshare processes (the discovery race
# of issue 14), N times; with `--start rclpy-first` the riskshare processes start the
# moment rclpy's participant and readers exist instead (a tool already running when a
# run starts); lockstep: rclpy starts first and the simulator waits for it
# (`--wait-subscribers 1`), so that it sees every step. `--multicast` sets lo's MULTICAST
# flag (the realtime simulator then fans odometry out by loopback multicast). When
# riskshare_msgs for Python is built (launch_scripts/build_msgs_python.sh), spec and risk
# are echoed too. With `--until-complete` each run's check ends as soon as rclpy's graph
# is complete and every topic has delivered a message, instead of listening for its whole
# duration (the graph-discovery repetitions). Prints one JSON line per run and a last
# one with the totals; exits non-zero when any run failed. Needs root (unshare -n), the
# release binaries and a Python with rclpy in RISKSHARE_PYTHON (launch_scripts/setup.sh
# --python).
# With RISKSHARE_CAPTURE_DIR set, every run is recorded with tcpdump on lo, and the
# capture and the processes' logs of each failed run are kept there (run<N>/).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
bin="${RISKSHARE_BIN:-$repo/target/release}"
python="${RISKSHARE_PYTHON:-$repo/target/pyenv/bin/python}"
msgs_setup="${RISKSHARE_MSGS_PY:-$repo/target/riskshare_msgs_py/setup.sh}"

mode=realtime multicast=off runs=1 params=0 inside=0 start=together until=0
while [[ $# -gt 0 ]]; do
  case "$1" in
    --mode) mode="$2"; shift 2 ;;
    --multicast) multicast="$2"; shift 2 ;;
    --runs) runs="$2"; shift 2 ;;
    --params) params=1; shift ;;
    --start) start="$2"; shift 2 ;;
    --until-complete) until=1; shift ;;
    --inside) inside=1; shift ;;
    -h|--help) sed -n 2,23p "${BASH_SOURCE[0]}"; exit 0 ;;
    *) echo "run_rclpy_check: unknown argument $1" >&2; exit 2 ;;
  esac
done
[[ "$mode" == realtime || "$mode" == lockstep ]] || { echo "run_rclpy_check: --mode realtime|lockstep" >&2; exit 2; }
[[ "$multicast" == on || "$multicast" == off ]] || { echo "run_rclpy_check: --multicast on|off" >&2; exit 2; }
[[ "$start" == together || "$start" == rclpy-first ]] || { echo "run_rclpy_check: --start together|rclpy-first" >&2; exit 2; }

if [[ $inside == 0 ]]; then
  for b in riskshare-sim riskshare-agent; do
    [[ -x "$bin/$b" ]] || { echo "run_rclpy_check: $bin/$b missing; cargo build --release first" >&2; exit 2; }
  done
  "$python" -c "import rclpy" 2>/dev/null || {
    echo "run_rclpy_check: no rclpy in $python; run launch_scripts/setup.sh --python" >&2; exit 2; }
  args=(--mode "$mode" --multicast "$multicast" --runs "$runs" --start "$start")
  [[ $params == 1 ]] && args+=(--params)
  [[ $until == 1 ]] && args+=(--until-complete)
  exec unshare -n bash "${BASH_SOURCE[0]}" --inside "${args[@]}"
fi

ip link set lo up
ip link set lo multicast "$multicast"
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
check_args=(--agents 6)
[[ $until == 1 ]] && check_args+=(--until-complete)
if [[ -f "$msgs_setup" ]]; then
  # shellcheck disable=SC1090
  source "$msgs_setup"
  check_args+=(--require-msgs)
fi
scn="$repo/scenarios/swap6.toml"
work="$(mktemp -d)"
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT
# Waits (up to 20 s) for rclpy_check.py's --ready-file: its participant and every
# reader exist.
wait_ready() {
  for _ in $(seq 1 400); do [[ -f "$work/ready" ]] && break; sleep 0.05; done
}

failed=0 incomplete=0
for run in $(seq 1 "$runs"); do
  pids=()
  extra=()
  [[ $params == 1 && $run == 1 ]] && extra+=(--params agent_0)
  rm -f "$work/ready" "$work/sim_stats.json"
  capture=
  if [[ -n "${RISKSHARE_CAPTURE_DIR:-}" ]]; then
    tcpdump -i lo -s 0 -U -w "$work/run.pcap" 2>/dev/null &
    capture=$!
    for _ in $(seq 1 100); do [[ -s "$work/run.pcap" ]] && break; sleep 0.02; done
  fi
  if [[ "$mode" == realtime ]]; then
    # 10 Hz, so that the run outlasts the check.
    "$python" "$here/rclpy_check.py" "${check_args[@]}" "${extra[@]}" --duration 4 \
      --graph-timeout 15 --ready-file "$work/ready" >"$work/check.json" 2>"$work/check.log" &
    check=$!
    if [[ "$start" == rclpy-first ]]; then
      wait_ready
    fi
    "$bin/riskshare-sim" --scenario "$scn" --mode realtime --rate 10 --max-steps 400 \
      >/dev/null 2>"$work/sim.log" &
    pids+=($!)
  else
    "$python" "$here/rclpy_check.py" "${check_args[@]}" "${extra[@]}" --duration 6 \
      --graph-timeout 15 --ready-file "$work/ready" >"$work/check.json" 2>"$work/check.log" &
    check=$!
    # The lockstep run lasts well under a second and `--wait-subscribers` gates only the
    # odometry (until rclpy's readers have acknowledged the simulator's writers): every
    # rclpy reader (the best-effort /clock one too) exists before any riskshare
    # participant does, so each of them matches rclpy's readers as it discovers rclpy's
    # participant, not partway through the run. The simulator's --stats give the steps
    # it published, which rclpy must all have received on every odometry topic.
    wait_ready
    "$bin/riskshare-sim" --scenario "$scn" --mode lockstep --wait-subscribers 1 \
      --discovery-timeout 20 --stats "$work/sim_stats.json" >/dev/null 2>"$work/sim.log" &
    pids+=($!)
  fi
  for k in 0 1 2 3 4 5; do
    "$bin/riskshare-agent" --scenario "$scn" --name "agent_$k" --mode "$mode" \
      --exit-after-stale 5 2>"$work/agent$k.log" &
    pids+=($!)
  done
  rc=0
  wait "$check" || rc=$?
  line="$(tail -n 1 "$work/check.json" 2>/dev/null || true)"
  [[ -n "$line" ]] || line='{"ok": false, "problems": ["no report"]}'
  # Lockstep: the steps the simulator published (its --stats), each one odometry sample
  # per agent; `null` when it wrote none.
  steps=
  if [[ -f "$work/sim_stats.json" ]]; then
    steps="$(sed -n 's/^  "steps": *\([0-9][0-9]*\),*$/\1/p' "$work/sim_stats.json")"
  fi
  echo "{\"run\": $run, \"mode\": \"$mode\", \"multicast\": \"$multicast\", \"sim_steps\": ${steps:-null}, \"check\": $line}"
  if [[ $rc != 0 ]]; then
    failed=$((failed + 1))
    grep -q "graph never complete" <<<"$line" && incomplete=$((incomplete + 1))
    echo "--- rclpy_check stderr (run $run)" >&2; tail -n 20 "$work/check.log" >&2 || true
  fi
  kill -INT "${pids[0]}" 2>/dev/null || true
  for p in "${pids[@]:1}"; do kill -TERM "$p" 2>/dev/null || true; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
  if [[ -n "$capture" ]]; then
    kill -INT "$capture" 2>/dev/null || true
    wait "$capture" 2>/dev/null || true
    if [[ $rc != 0 ]]; then
      mkdir -p "$RISKSHARE_CAPTURE_DIR/run$run"
      cp "$work"/*.log "$work"/check.json "$work/run.pcap" "$RISKSHARE_CAPTURE_DIR/run$run/" || true
    fi
  fi
done
echo "{\"total\": {\"mode\": \"$mode\", \"multicast\": \"$multicast\", \"start\": \"$start\", \"runs\": $runs, \"failed\": $failed, \"incomplete_graphs\": $incomplete}}"
[[ $failed == 0 ]]

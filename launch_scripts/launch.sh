#!/usr/bin/env bash
# Starts riskshare-sim and one riskshare-agent process per agent of a scenario, over
# ROS 2 (DDS), waits for the simulator to finish, and cleans up every process it started.
#
#   launch_scripts/launch.sh SCENARIO [--mode lockstep|realtime] [--out BAG] [--seed S]
#                            [--controller risk|equal] [--agents N] [--rate HZ]
#                            [--allocation gated|paper|equal] [--split relclip|world|relative]
#                            [--share-gate L0] [--relaxation staged|uniform]
#                            [--keystore DIR] [--pin-cpus] [-- EXTRA SIM ARGS...]
#
# --controller risk runs every agent with the scenario's share rule (method.allocation,
# gated by default), equal with shares 1/2. --allocation, --split, --share-gate and
# --relaxation set the method of every agent process (default: the scenario's).
#
# --pin-cpus pins each process to one CPU (taskset), round robin over the CPUs this
# shell may use: the simulator on the first, agent_k (the k-th agent, from 0) on the
# (k+1)-th modulo their number. A node's DDS thread and its executor then wake each other on one CPU, which
# cuts realtime latency when there are many more processes than CPUs (README, "DDS
# benchmark"); leave it off on a machine that runs other work.
#
# The simulator's JSON summary is the only stdout; every log goes to stderr. Exits
# non-zero if any process failed. Uses the release binaries: run `cargo build --release`
# first (or set RISKSHARE_BIN to their directory). DDS discovery stays on this host by
# default (see README, "Network"); this script does not create a network namespace.
set -u

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
bin="${RISKSHARE_BIN:-$here/../target/release}"
sim="$bin/riskshare-sim"
agent="$bin/riskshare-agent"

usage() { sed -n '2,18p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//' >&2; }

if [[ $# -lt 1 || "$1" == "-h" || "$1" == "--help" ]]; then usage; exit 2; fi
scenario="$1"; shift
mode=lockstep; controller=risk; seed=""; out=""; agents=""; rate=""; keystore=""; pin=0; extra=()
method=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --mode) mode="${2:?--mode needs a value}"; shift 2 ;;
    --controller) controller="${2:?--controller needs a value}"; shift 2 ;;
    --seed) seed="${2:?--seed needs a value}"; shift 2 ;;
    --out) out="${2:?--out needs a value}"; shift 2 ;;
    --agents) agents="${2:?--agents needs a value}"; shift 2 ;;
    --rate) rate="${2:?--rate needs a value}"; shift 2 ;;
    --keystore) keystore="${2:?--keystore needs a value}"; shift 2 ;;
    --pin-cpus) pin=1; shift ;;
    --allocation|--split|--share-gate|--relaxation) method+=("$1" "${2:?$1 needs a value}"); shift 2 ;;
    --) shift; extra=("$@"); break ;;
    *) echo "launch.sh: unknown option $1" >&2; usage; exit 2 ;;
  esac
done
for b in "$sim" "$agent"; do
  if [[ ! -x "$b" ]]; then
    echo "launch.sh: $b not found; run 'cargo build --release' first" >&2; exit 2
  fi
done
if [[ ! -f "$scenario" ]]; then echo "launch.sh: no scenario file $scenario" >&2; exit 2; fi

common=(--scenario "$scenario")
[[ -n "$agents" ]] && common+=(--agents "$agents")
[[ -n "$seed" ]] && common+=(--seed "$seed")
node_common=()
# DDS Security (launch_scripts/make_keystore.sh); the nodes need --features security.
[[ -n "$keystore" ]] && node_common+=(--keystore "$keystore")

case "$controller" in
  risk) ;;
  equal) method=(--allocation equal "${method[@]}") ;;
  *) echo "launch.sh: --controller must be risk or equal (the agent processes are decentralized), got $controller" >&2; exit 2 ;;
esac

names="$("$sim" "${common[@]}" --list-agents)" || { echo "launch.sh: cannot read the agents of $scenario" >&2; exit 2; }

# The CPUs this shell may run on (Cpus_allowed_list, e.g. "0-3,6"), for --pin-cpus.
cpus=()
if [[ $pin -eq 1 ]]; then
  command -v taskset >/dev/null || { echo "launch.sh: --pin-cpus needs taskset (util-linux)" >&2; exit 2; }
  list="$(sed -n 's/^Cpus_allowed_list:[[:space:]]*//p' /proc/self/status)"
  IFS=',' read -ra ranges <<< "$list"
  for r in "${ranges[@]}"; do
    if [[ "$r" == *-* ]]; then
      for ((c = ${r%-*}; c <= ${r#*-}; c++)); do cpus+=("$c"); done
    elif [[ -n "$r" ]]; then
      cpus+=("$r")
    fi
  done
  [[ ${#cpus[@]} -gt 0 ]] || { echo "launch.sh: --pin-cpus: cannot read the allowed CPUs" >&2; exit 2; }
fi
# `exec_pinned CMD...`, run in the background (`exec_pinned CMD &`): the background
# subshell becomes CMD (on the next CPU round robin with --pin-cpus; taskset execs
# CMD too), so `$!` is CMD's own PID and signals reach it.
nproc_started=0
exec_pinned() {
  if [[ ${#cpus[@]} -gt 0 ]]; then
    exec taskset -c "${cpus[$((nproc_started % ${#cpus[@]}))]}" "$@"
  fi
  exec "$@"
}

if [[ $pin -eq 0 && "$mode" == realtime ]]; then
  nagents=$(grep -c . <<< "$names")
  if (( nagents + 1 > $(nproc) )); then
    echo "launch.sh: $((nagents + 1)) processes on $(nproc) CPUs in realtime mode: --pin-cpus lowers the latency (README, DDS benchmark)" >&2
  fi
fi

pids=()
cleanup() {
  local p
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null; done
}
on_signal() {
  echo "launch.sh: interrupted; stopping ${#pids[@]} processes" >&2
  # The simulator finishes cleanly on SIGINT/SIGTERM (summary, bag closed).
  kill -INT "$sim_pid" 2>/dev/null
  wait "$sim_pid" 2>/dev/null
  cleanup
  exit 130
}
trap on_signal INT TERM

sim_args=("${common[@]}" --mode "$mode" --controller "$controller")
[[ -n "$out" ]] && sim_args+=(--out "$out")
[[ -n "$rate" ]] && sim_args+=(--rate "$rate")
exec_pinned "$sim" "${sim_args[@]}" "${node_common[@]}" "${extra[@]}" &
sim_pid=$!
nproc_started=$((nproc_started + 1))
pids+=("$sim_pid")

agent_pids=()
while IFS= read -r name; do
  [[ -z "$name" ]] && continue
  exec_pinned "$agent" "${common[@]}" "${node_common[@]}" --name "$name" --mode "$mode" "${method[@]}" >/dev/null &
  agent_pids+=("$!")
  nproc_started=$((nproc_started + 1))
  pids+=("$!")
done <<< "$names"

wait "$sim_pid"
sim_rc=$?
failed=0
[[ $sim_rc -ne 0 ]] && { echo "launch.sh: riskshare-sim exited with $sim_rc" >&2; failed=1; }
# Agents that already died on their own are failures; the rest are stopped now.
for p in "${agent_pids[@]}"; do
  if ! kill -0 "$p" 2>/dev/null; then
    wait "$p"; rc=$?
    if [[ $rc -ne 0 ]]; then echo "launch.sh: agent process $p exited with $rc" >&2; failed=1; fi
  fi
done
for p in "${agent_pids[@]}"; do kill -TERM "$p" 2>/dev/null; done
for p in "${agent_pids[@]}"; do
  wait "$p"; rc=$?
  # 143 = terminated by our SIGTERM before its handler ran; 0 = clean exit.
  if [[ $rc -ne 0 && $rc -ne 143 ]]; then echo "launch.sh: agent process $p exited with $rc" >&2; failed=1; fi
done
exit $failed

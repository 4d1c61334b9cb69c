#!/usr/bin/env bash
# Runs a scenario across simulated hosts: K + 1 network namespaces (the simulator's and
# K agent hosts, agents dealt round robin), each with its own address on one bridge,
# all inside a private outer network namespace (nothing reaches this machine's real
# interfaces). Every process runs with --discovery subnet, so its DDS participant is
# bound to its namespace's interface address (src/ros/context.rs).
#
#   launch_scripts/multihost.sh SCENARIO --hosts K [--mode lockstep|realtime] [--rate HZ]
#        [--delay-ms D] [--jitter-ms J] [--loss P] [--out BAG] [--agents N] [--seed S]
#        [--keystore DIR] [--unicast-only] [--cut HOST,AT,FOR] [--traffic FILE]
#        [--capture PCAP]
#        [-- EXTRA SIM ARGS...]
#
# --delay-ms/--jitter-ms/--loss (percent): netem on every host's interface (egress), so
#   D is the one-way delay between two hosts.
# --unicast-only: multicast is dropped on every host (iptables) and the processes run
#   with --discovery off and every host's address as --peers: no multicast at all,
#   unicast SPDP to the peers (docs/ros.md, "Across hosts").
# --cut HOST,AT,FOR: agent host HOST (1..K) is cut off AT seconds after the simulator
#   starts (its cable pulled: the bridge side of its link set down) for FOR seconds.
# --traffic FILE: writes, per namespace, the UDP datagrams sent to loopback addresses
#   and to addresses outside the bridge subnet (other than the SPDP/user multicast
#   group 239.255.0.1), as counted by iptables, beside those to the group and to the
#   subnet: one "hostH loopback N outside M group G subnet S" line per namespace
#   (host0 = the simulator's).
# --capture PCAP: tcpdump of the bridge (every datagram between hosts) into PCAP.
#
# Root only. The simulator's JSON summary is the only stdout; logs go to stderr. Every
# namespace and process it made is removed on exit, Ctrl-C and failure. Uses the release
# binaries (`cargo build --release`, or RISKSHARE_BIN).
set -u

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
bin="${RISKSHARE_BIN:-$here/../target/release}"
sim="$bin/riskshare-sim"
agent="$bin/riskshare-agent"
me="multihost.sh"

usage() { sed -n '2,24p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//' >&2; }
die() { echo "$me: $*" >&2; exit 2; }

if [[ $# -lt 1 || "$1" == "-h" || "$1" == "--help" ]]; then usage; exit 2; fi
if [[ "$(id -u)" != 0 ]]; then
  die "needs root (it creates network namespaces, veth pairs, a bridge and netem qdiscs); run it with sudo"
fi
for tool in ip tc iptables; do
  command -v "$tool" >/dev/null || die "needs '$tool' (Debian: iproute2, iptables; launch_scripts/setup.sh installs them)"
done

# The outer private namespace: re-run this script inside `unshare -n` first.
if [[ "${RISKSHARE_MULTIHOST_OUTER:-}" != "$$" ]]; then
  export RISKSHARE_MULTIHOST_OUTER=$$
  exec unshare -n -- bash "${BASH_SOURCE[0]}" "$@"
fi

scenario="$1"; shift
hosts=""; mode=lockstep; rate=""; delay=""; jitter=""; loss=""; out=""; agents=""; seed=""
keystore=""; unicast=0; cut=""; traffic=""; capture=""; extra=()
num() { [[ "$2" =~ ^[0-9]+([.][0-9]+)?$ ]] || die "$1 must be a non-negative number, got '$2'"; }
while [[ $# -gt 0 ]]; do
  case "$1" in
    --hosts) hosts="${2:?--hosts needs a value}"; shift 2 ;;
    --mode) mode="${2:?--mode needs a value}"; shift 2 ;;
    --rate) rate="${2:?--rate needs a value}"; shift 2 ;;
    --delay-ms) delay="${2:?--delay-ms needs a value}"; num --delay-ms "$delay"; shift 2 ;;
    --jitter-ms) jitter="${2:?--jitter-ms needs a value}"; num --jitter-ms "$jitter"; shift 2 ;;
    --loss) loss="${2:?--loss needs a value}"; num --loss "$loss"; shift 2 ;;
    --out) out="${2:?--out needs a value}"; shift 2 ;;
    --agents) agents="${2:?--agents needs a value}"; shift 2 ;;
    --seed) seed="${2:?--seed needs a value}"; shift 2 ;;
    --keystore) keystore="${2:?--keystore needs a value}"; shift 2 ;;
    --unicast-only) unicast=1; shift ;;
    --cut) cut="${2:?--cut needs HOST,AT,FOR}"; shift 2 ;;
    --traffic) traffic="${2:?--traffic needs a file}"; shift 2 ;;
    --capture) capture="${2:?--capture needs a file}"; shift 2 ;;
    --) shift; extra=("$@"); break ;;
    *) echo "$me: unknown option $1" >&2; usage; exit 2 ;;
  esac
done
[[ "$hosts" =~ ^[1-9][0-9]*$ ]] || die "--hosts K is required (K >= 1 agent hosts), got '${hosts}'"
(( hosts <= 200 )) || die "--hosts $hosts: at most 200 hosts fit the 10.77.0.0/24 bridge"
[[ "$mode" == lockstep || "$mode" == realtime ]] || die "--mode must be lockstep or realtime, got $mode"
if [[ -n "$loss" ]] && ! awk -v p="$loss" 'BEGIN { exit !(p <= 100) }'; then die "--loss is a percentage (0..100), got $loss"; fi
if [[ -n "$jitter" && -z "$delay" ]]; then die "--jitter-ms needs --delay-ms (netem jitters a delay)"; fi
cut_host=""; cut_at=""; cut_for=""
if [[ -n "$cut" ]]; then
  IFS=',' read -r cut_host cut_at cut_for <<< "$cut"
  [[ "$cut_host" =~ ^[0-9]+$ ]] && (( cut_host >= 1 && cut_host <= hosts )) \
    || die "--cut HOST,AT,FOR: HOST must be an agent host 1..$hosts, got '$cut_host'"
  num "--cut AT" "${cut_at:-}"; num "--cut FOR" "${cut_for:-}"
fi
for b in "$sim" "$agent"; do
  [[ -x "$b" ]] || die "$b not found; run 'cargo build --release' first"
done
[[ -f "$scenario" ]] || die "no scenario file $scenario"

common=(--scenario "$scenario")
[[ -n "$agents" ]] && common+=(--agents "$agents")
[[ -n "$seed" ]] && common+=(--seed "$seed")
names="$("$sim" "${common[@]}" --list-agents)" || die "cannot read the agents of $scenario"

# Names unique to this run (several runs may share the machine's /run/netns).
tag="rsmh$$"
net=10.77.0
ns_of() { echo "$tag-$1"; }          # host 0 = the simulator, 1..K = agent hosts
addr_of() { echo "$net.$(( $1 + 1 ))"; }
made_ns=(); pids=(); helper_pids=(); cut_pid=""; dump_pid=""; use_netem=""
work="$(mktemp -d)"

cleanup() {
  local p n
  trap - INT TERM EXIT
  [[ -n "$cut_pid" ]] && kill -TERM "$cut_pid" 2>/dev/null
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null; done
  [[ -n "$cut_pid" ]] && wait "$cut_pid" 2>/dev/null
  for p in "${helper_pids[@]}"; do kill -TERM "$p" 2>/dev/null; done
  for p in "${helper_pids[@]}"; do wait "$p" 2>/dev/null; done
  if [[ -n "$dump_pid" ]]; then sleep 0.2; kill -INT "$dump_pid" 2>/dev/null; wait "$dump_pid" 2>/dev/null; fi
  for n in "${made_ns[@]}"; do ip netns delete "$n" 2>/dev/null; done
  ip link delete "$tag-br" 2>/dev/null
  rm -rf "$work"
}
on_signal() {
  echo "$me: interrupted; stopping ${#pids[@]} processes" >&2
  # The simulator finishes cleanly on SIGINT (summary, bag closed).
  [[ -n "${sim_pid:-}" ]] && { kill -INT "$sim_pid" 2>/dev/null; wait "$sim_pid" 2>/dev/null; }
  cleanup
  exit 130
}
trap on_signal INT TERM
trap cleanup EXIT

ip link set lo up
ip link add "$tag-br" type bridge || die "cannot create the bridge"
# Flood multicast to every port (no IGMP querier on this bridge).
ip link set "$tag-br" type bridge mcast_snooping 0
ip link set "$tag-br" up
netem=()
[[ -n "$delay" ]] && netem+=(delay "${delay}ms")
[[ -n "$jitter" ]] && netem+=("${jitter}ms")
[[ -n "$loss" ]] && netem+=(loss "${loss}%")
peers=""
for ((h = 0; h <= hosts; h++)); do peers+="${peers:+,}$(addr_of "$h")"; done
for ((h = 0; h <= hosts; h++)); do
  ns="$(ns_of "$h")"
  ip netns add "$ns" || die "cannot create network namespace $ns"
  made_ns+=("$ns")
  ip link add "$tag-b$h" type veth peer name "$tag-h$h" || die "cannot create a veth pair"
  ip link set "$tag-b$h" master "$tag-br" up
  ip link set "$tag-h$h" netns "$ns"
  ip -n "$ns" link set lo up
  ip -n "$ns" link set "$tag-h$h" name eth0
  ip -n "$ns" addr add "$(addr_of "$h")/24" dev eth0
  ip -n "$ns" link set eth0 up
  if [[ -n "$traffic" ]]; then
    # Counting rules first: the impairments below end the chain for what they take.
    ip netns exec "$ns" iptables -A OUTPUT -p udp -d 127.0.0.0/8 -m comment --comment loopback
    ip netns exec "$ns" iptables -A OUTPUT -p udp ! -d "$net.0/24" -m comment --comment outside
    ip netns exec "$ns" iptables -A OUTPUT -p udp -d 239.255.0.1 -m comment --comment group
    ip netns exec "$ns" iptables -A OUTPUT -p udp -d "$net.0/24" -m comment --comment subnet
  fi
  if [[ $unicast -eq 1 ]]; then
    ip netns exec "$ns" iptables -A OUTPUT -d 224.0.0.0/4 -j DROP
    ip netns exec "$ns" iptables -A INPUT -d 224.0.0.0/4 -j DROP
  fi
  if [[ ${#netem[@]} -gt 0 ]]; then
    if [[ -z "$use_netem" ]]; then
      if ip netns exec "$ns" tc qdisc add dev eth0 root netem "${netem[@]}" 2>/dev/null; then
        use_netem=1
      else
        use_netem=0
        echo "$me: this kernel has no netem qdisc; delay, jitter and loss by iptables and launch_scripts/netdelay.py (NFQUEUE) instead" >&2
      fi
    elif [[ $use_netem -eq 1 ]]; then
      ip netns exec "$ns" tc qdisc add dev eth0 root netem "${netem[@]}" || die "tc netem failed on $ns"
    fi
    if [[ $use_netem -eq 0 ]]; then
      if [[ -n "$loss" ]]; then
        ip netns exec "$ns" iptables -A OUTPUT -o eth0 -m statistic --mode random \
          --probability "$(awk -v p="$loss" 'BEGIN { printf "%.6f", p / 100 }')" -j DROP \
          || die "iptables statistic (random loss) failed on $ns"
      fi
      if [[ -n "$delay" ]]; then
        command -v python3 >/dev/null || die "--delay-ms without netem needs python3 (launch_scripts/netdelay.py)"
        ip netns exec "$ns" iptables -A OUTPUT -o eth0 -j NFQUEUE --queue-num 0 \
          || die "iptables NFQUEUE failed on $ns"
        ip netns exec "$ns" python3 "$here/netdelay.py" 0 "$delay" "${jitter:-0}" > "$work/nd$h" &
        helper_pids+=("$!")
        for ((w = 0; w < 50; w++)); do [[ -s "$work/nd$h" ]] && break; sleep 0.1; done
        [[ -s "$work/nd$h" ]] || die "launch_scripts/netdelay.py did not start on $ns"
      fi
    fi
  fi
done

if [[ -n "$capture" ]]; then
  command -v tcpdump >/dev/null || die "--capture needs tcpdump"
  tcpdump -i "$tag-br" -U -w "$capture" 2>/dev/null &
  dump_pid=$!
  sleep 0.5
fi

node_common=(--discovery subnet)
# Static peers only, no multicast at all (ROS_AUTOMATIC_DISCOVERY_RANGE=OFF).
[[ $unicast -eq 1 ]] && node_common=(--discovery off --peers "$peers")
[[ -n "$keystore" ]] && node_common+=(--keystore "$keystore")

sim_args=("${common[@]}" --mode "$mode")
[[ -n "$out" ]] && sim_args+=(--out "$out")
[[ -n "$rate" ]] && sim_args+=(--rate "$rate")
ip netns exec "$(ns_of 0)" "$sim" "${sim_args[@]}" "${node_common[@]}" "${extra[@]}" &
sim_pid=$!
pids+=("$sim_pid")

agent_pids=()
i=0
while IFS= read -r name; do
  [[ -z "$name" ]] && continue
  h=$(( i % hosts + 1 ))
  ip netns exec "$(ns_of "$h")" "$agent" "${common[@]}" "${node_common[@]}" --name "$name" \
    --mode "$mode" >/dev/null &
  agent_pids+=("$!")
  pids+=("$!")
  echo "$me: $name on host $h ($(addr_of "$h"))" >&2
  i=$(( i + 1 ))
done <<< "$names"

if [[ -n "$cut_host" ]]; then
  (
    trap 'ip link set "$tag-b$cut_host" up 2>/dev/null; exit 0' TERM
    sleep "$cut_at"
    echo "$me: cutting host $cut_host ($(addr_of "$cut_host")) off for ${cut_for} s" >&2
    ip link set "$tag-b$cut_host" down
    sleep "$cut_for"
    ip link set "$tag-b$cut_host" up
    echo "$me: host $cut_host reconnected" >&2
  ) &
  cut_pid=$!
fi

wait "$sim_pid"
sim_rc=$?
failed=0
[[ $sim_rc -ne 0 ]] && { echo "$me: riskshare-sim exited with $sim_rc" >&2; failed=1; }
for p in "${agent_pids[@]}"; do
  if ! kill -0 "$p" 2>/dev/null; then
    wait "$p"; rc=$?
    if [[ $rc -ne 0 ]]; then echo "$me: agent process $p exited with $rc" >&2; failed=1; fi
  fi
done
for p in "${agent_pids[@]}"; do kill -TERM "$p" 2>/dev/null; done
for p in "${agent_pids[@]}"; do
  wait "$p"; rc=$?
  if [[ $rc -ne 0 && $rc -ne 143 ]]; then echo "$me: agent process $p exited with $rc" >&2; failed=1; fi
done
pids=()
if [[ -n "$traffic" ]]; then
  : > "$traffic"
  for ((h = 0; h <= hosts; h++)); do
    ns="$(ns_of "$h")"
    ip netns exec "$ns" iptables -L OUTPUT -v -x -n | awk -v ns="$h" '
      /\/\* loopback \*\// { lo = $1 } /\/\* outside \*\// { out = $1 }
      /\/\* group \*\// { grp = $1 } /\/\* subnet \*\// { sb = $1 }
      END { printf "host%s loopback %d outside %d group %d subnet %d\n", ns, lo, out - grp, grp, sb }' >> "$traffic"
  done
fi
exit $failed

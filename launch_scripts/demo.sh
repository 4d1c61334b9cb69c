#!/usr/bin/env bash
# The main job: the six-agent position swap with one ROS 2 process per agent and a
# simulator process (lockstep over DDS), recorded to an MCAP bag, then its summary and
# plots. Installs what it needs (launch_scripts/setup.sh), builds, and, when it can (root
# with unshare), runs the processes in a private network namespace with only loopback,
# so that no DDS traffic can leave the machine.
#
#   launch_scripts/demo.sh [OUT_DIR]        (default: out/demo)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
cd "$here/.."
out="${1:-out/demo}"
mkdir -p "$out"

launch_scripts/setup.sh
echo "demo: building (cargo build --release)" >&2
cargo build --release --locked --bins >&2

# The nodes log at info by default; keep the demo's output to warnings and the summary.
# (RUST_LOG=info shows everything the nodes and the DDS libraries log.)
export RUST_LOG="${RUST_LOG:-warn,rustdds=off,ros2_client=off}"

bag="$out/swap6.mcap"
rm -f "$bag"
run=(launch_scripts/swap6.sh --out "$bag")
if [ "$(id -u)" = 0 ] && unshare -n true 2>/dev/null; then
  echo "demo: 7 processes (riskshare-sim + 6 riskshare-agent) in a private network namespace" >&2
  unshare -n bash -c 'ip link set lo up && exec "$@"' demo "${run[@]}" > "$out/summary.json"
else
  echo "demo: 7 processes (riskshare-sim + 6 riskshare-agent); DDS discovery is bound to loopback" >&2
  "${run[@]}" > "$out/summary.json"
fi

echo "demo: summary (from the simulator, $out/summary.json):" >&2
cat "$out/summary.json"
target/release/riskshare report "$bag" --out "$out/report" > /dev/null
echo "demo: bag $bag; plots, report and the HTML replay ($out/report/swap6.html) in $out/report/:" >&2
ls "$out/report" >&2

#!/usr/bin/env bash
# Cyclone DDS interop check: riskshare-sim (realtime) + one riskshare-agent, read and
# commanded from Cyclone DDS's Python binding, all inside a private network namespace
# that has only loopback. Needs root (unshare -n) and the release binaries
# (cargo build --release). Creates a Python venv with cyclonedds on first use
# (RISKSHARE_VENV, default target/interop-venv). Exits non-zero on any failure.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
bin="${RISKSHARE_BIN:-$repo/target/release}"
# Python with cyclonedds: RISKSHARE_PYTHON (tests/run.sh sets it from
# launch_scripts/setup.sh --python), else a venv of our own.
venv="${RISKSHARE_VENV:-$repo/target/interop-venv}"
python="${RISKSHARE_PYTHON:-$venv/bin/python}"

if [[ "${1:-}" != "--inside" ]]; then
  for b in riskshare-sim riskshare-agent; do
    [[ -x "$bin/$b" ]] || { echo "run_cyclone_check: $bin/$b missing; cargo build --release first" >&2; exit 2; }
  done
  if [[ ! -x "$python" ]] || ! "$python" -c "import cyclonedds" 2>/dev/null; then
    echo "run_cyclone_check: creating $venv with cyclonedds" >&2
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet "$(grep '^cyclonedds' "$here/requirements.txt")"
    python="$venv/bin/python"
  fi
  export RISKSHARE_PYTHON="$python"
  exec unshare -n bash "${BASH_SOURCE[0]}" --inside
fi

ip link set lo up
cfg="$(mktemp)"
cat > "$cfg" <<XML
<CycloneDDS>
  <Domain id="any">
    <General>
      <Interfaces><NetworkInterface name="lo"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <Peers><Peer address="127.0.0.1"/></Peers>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>
    </Discovery>
  </Domain>
</CycloneDDS>
XML
export CYCLONEDDS_URI="file://$cfg"
scn="$repo/scenarios/swap6.toml"
log="$(mktemp)"
# agent_1 has no agent process: the sim applies whatever arrives on its cmd_vel.
"$bin/riskshare-sim" --scenario "$scn" --mode realtime --rate 50 --max-steps 1500 \
  --wait-agents agent_0 --cmd-timeout 0.5 >/dev/null 2>"$log.sim" &
sim=$!
"$bin/riskshare-agent" --scenario "$scn" --name agent_0 --mode realtime 2>"$log.agent" &
agent=$!
rc=0
"$RISKSHARE_PYTHON" "$here/cyclone_check.py" --odom-agent agent_0 --risk-agent agent_0 \
  --cmd-agent agent_1 --timeout 40 || rc=$?
kill -INT "$sim" 2>/dev/null || true
kill -TERM "$agent" 2>/dev/null || true
wait "$sim" || { echo "run_cyclone_check: riskshare-sim failed" >&2; tail -20 "$log.sim" >&2; rc=1; }
wait "$agent" || { echo "run_cyclone_check: riskshare-agent failed" >&2; tail -20 "$log.agent" >&2; rc=1; }
if [[ $rc -ne 0 ]]; then
  echo "--- sim log" >&2; grep -v "rustdds" "$log.sim" | tail -20 >&2 || true
fi
rm -f "$cfg" "$log" "$log.sim" "$log.agent"
exit $rc

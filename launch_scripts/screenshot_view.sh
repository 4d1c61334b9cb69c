#!/usr/bin/env bash
# The README's picture of `riskshare view`: records the 24-agent swap in-process, writes
# its one-file HTML replay, opens it in headless Chromium with the network off (inside
# `unshare -n` when root; no proxy and no host name resolves in any case), checks it
# against the bag (tests/browser/view_check.py) and saves a screenshot at t = 8 s with
# the most conflicted agent selected and hovered. Prints the check's JSON report (file
# size, frame times).
#
#   launch_scripts/screenshot_view.sh [OUT.png]     (default: docs/results/view_swap24.png)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
out="$(realpath -m "${1:-docs/results/view_swap24.png}")"

launch_scripts/setup.sh --python --browser
cargo build --release --locked --bin riskshare >&2
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
target/release/riskshare run scenarios/swap6.toml --agents 24 --out "$work/swap24.mcap" > /dev/null
target/release/riskshare view "$work/swap24.mcap" --out "$work/swap24.html"
check=(target/pyenv/bin/python tests/browser/view_check.py --page "$work/swap24.html"
       --bag "$work/swap24.mcap" --screenshot "$out" --screenshot-at 8)
if [ "$(id -u)" = 0 ] && unshare -n true 2>/dev/null; then
  unshare -n bash -c 'ip link set lo up && exec "$@"' screenshot "${check[@]}"
else
  "${check[@]}"
fi
echo "screenshot_view: $out" >&2

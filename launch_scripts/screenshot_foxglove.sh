#!/usr/bin/env bash
# The README's picture of a riskshare bag in Foxglove Studio: records the six-agent swap
# in-process and opens it, with the committed layout (docs/foxglove/riskshare.json), in
# Foxglove Studio 1.48's web build (npm @foxglove/studio-base, installed by
# `setup.sh --foxglove`) in headless Chromium with the network off (inside `unshare -n`;
# Studio and the bag are served on 127.0.0.1), through tests/foxglove/open_in_studio.mjs,
# which checks that Studio reports no problem and that its 3D panel draws the markers,
# then saves the screenshot. Needs root for `unshare -n`.
#
#   launch_scripts/screenshot_foxglove.sh [OUT.png]   (default: docs/results/foxglove_swap6.png)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
out="$(realpath -m "${1:-docs/results/foxglove_swap6.png}")"

launch_scripts/setup.sh --browser --foxglove
cargo build --release --locked --bin riskshare >&2
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
target/release/riskshare run scenarios/swap6.toml --out "$work/swap6.mcap" > /dev/null
unshare -n bash -c 'ip link set lo up && exec "$@"' screenshot \
  node tests/foxglove/open_in_studio.mjs "$work/swap6.mcap" docs/foxglove/riskshare.json \
  --screenshot "$out"
echo "screenshot_foxglove: $out" >&2

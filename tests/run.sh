#!/usr/bin/env bash
# The whole test suite, as the README gives it: formatting, lints, unit, property,
# integration and DDS tests (the DDS ones run their processes inside private network
# namespaces with only loopback), and the Python interoperability checks.
set -euo pipefail
cd "$(dirname "$0")/.."

launch_scripts/setup.sh --python --browser --foxglove
# tests/foxglove_libs.rs checks the bags with Foxglove's code (node, tests/foxglove's packages).
if command -v node >/dev/null 2>&1; then
  export RISKSHARE_REQUIRE_FOXGLOVE=1
fi
if [ -x target/pyenv/bin/python ]; then
  export RISKSHARE_PYTHON="$PWD/target/pyenv/bin/python"
  # riskshare_msgs for real rclpy (tests/rclpy_interop.rs echoes spec and risk with it).
  launch_scripts/build_msgs_python.sh --venv target/pyenv >&2
  # The interop tests fail instead of skipping when something they need is missing.
  export RISKSHARE_REQUIRE_INTEROP=1
  # tests/view_browser.rs opens `riskshare view` pages in the Chromium setup.sh installed.
  if [ -x /usr/bin/chromium ]; then
    export RISKSHARE_REQUIRE_BROWSER=1
  fi
fi

# tests/multihost.rs (simulated hosts, needs root) fails instead of skipping.
if [ "$(id -u)" = 0 ]; then
  export RISKSHARE_REQUIRE_MULTIHOST=1
fi

cargo fmt --check
cargo clippy --release --all-targets --locked -- -D warnings
# Every public item's rustdoc, with its links, resolves.
RUSTDOCFLAGS="-D warnings" cargo doc --release --locked --no-deps
cargo build --release --locked --bins
cargo test --release --locked
# DDS Security (tests/security.rs) needs the nodes built with the `security` feature.
cargo clippy --release --all-targets --locked --features security -- -D warnings
# The DDS Security tests run once: the RustDDS discovery deadlock that used to wedge about
# one secured run in eight (its discovery thread blocked on a full notification channel
# while holding the discovery database's lock) is fixed in the vendored copy
# (vendor/README.md).
cargo test --release --locked --features security --test security
# DDS Security across simulated hosts (tests/multihost.rs, its `security` case).
cargo test --release --locked --features security --test multihost secured

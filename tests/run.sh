#!/usr/bin/env bash
# The whole test suite, as the README gives it: formatting, lints, unit, property,
# integration and DDS tests (the DDS ones run their processes inside private network
# namespaces with only loopback), and the Python interoperability checks.
set -euo pipefail
cd "$(dirname "$0")/.."

# The set-up (Debian packages, the Python environment and riskshare_msgs for rclpy,
# Foxglove's npm packages: mostly waiting on the package registries) runs beside the
# formatting check, the lints, the docs and the build, which need nothing it installs
# (the `security` build, which needs OpenSSL's headers, comes after it). Its output is
# shown once it has finished; a failed set-up fails the suite. On an early exit the
# script still waits for it (an apt-get or pip interrupted half-way would leave a broken
# install behind).
setup_log=$(mktemp)
(
  launch_scripts/setup.sh --python --browser --foxglove
  if [ -x target/pyenv/bin/python ]; then
    # riskshare_msgs for real rclpy (tests/rclpy_interop.rs echoes spec and risk with it).
    launch_scripts/build_msgs_python.sh --venv target/pyenv >&2
  fi
) >"$setup_log" 2>&1 &
setup_pid=$!
trap 'wait "$setup_pid" 2>/dev/null || true; rm -f "$setup_log"' EXIT

cargo fmt --check
cargo clippy --release --all-targets --locked -- -D warnings

# Every public item's rustdoc, with its links, resolves.
RUSTDOCFLAGS="-D warnings" cargo doc --release --locked --no-deps
cargo build --release --locked --bins

if ! wait "$setup_pid"; then
  cat "$setup_log" >&2
  echo "tests/run.sh: the set-up failed (launch_scripts/setup.sh or build_msgs_python.sh, output above)" >&2
  exit 1
fi
cat "$setup_log" >&2
# tests/foxglove_libs.rs checks the bags with Foxglove's code (node, tests/foxglove's packages).
if command -v node >/dev/null 2>&1; then
  export RISKSHARE_REQUIRE_FOXGLOVE=1
fi
if [ -x target/pyenv/bin/python ]; then
  export RISKSHARE_PYTHON="$PWD/target/pyenv/bin/python"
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

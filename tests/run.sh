#!/usr/bin/env bash
# The whole test suite, as the README gives it: formatting, lints, unit, property,
# integration and DDS tests (the DDS ones run their processes inside private network
# namespaces with only loopback), and the Python interoperability checks.
set -euo pipefail
cd "$(dirname "$0")/.."

launch_scripts/setup.sh --python
if [ -x target/pyenv/bin/python ]; then
  export RISKSHARE_PYTHON="$PWD/target/pyenv/bin/python"
fi

cargo fmt --check
cargo clippy --release --all-targets --locked -- -D warnings
cargo build --release --locked --bins
cargo test --release --locked
# DDS Security (tests/security.rs) needs the nodes built with the `security` feature.
cargo clippy --release --all-targets --locked --features security -- -D warnings
# RustDDS 0.15.1's secure discovery can deadlock (its discovery thread blocks on a full
# notification channel while holding the discovery database's write lock, which the
# event loop draining that channel waits for; a library bug, seen in about 1 run in 8
# of the security tests on the development machine). A wedged run fails within its test's time limit; the tests then run once more,
# and must pass then.
if ! cargo test --release --locked --features security --test security; then
  echo "tests/run.sh: the DDS Security tests failed; running them once more (RustDDS secure-discovery deadlock, see above)" >&2
  cargo test --release --locked --features security --test security
fi

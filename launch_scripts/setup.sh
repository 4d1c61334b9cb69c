#!/usr/bin/env bash
# Installs what riskshare needs beyond a Rust toolchain, once: Debian packages (when run
# as root on a machine with apt-get and something is missing) and, with --python, the
# Python virtual environment of the interop tests under target/pyenv; with --browser,
# Debian's Chromium for the browser test of `riskshare view` (tests/view_browser.rs); with
# --foxglove, node and npm (Debian's nodejs, npm) and the npm packages of tests/foxglove
# (Foxglove's libraries and Studio's web build, tests/foxglove_libs.rs) from its lock.
# Sourced or run by launch_scripts/demo.sh, tests/run.sh and .ci/run.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
want_python=0
want_browser=0
want_foxglove=0
for arg in "$@"; do
  case "$arg" in
    --python) want_python=1 ;;
    --browser) want_browser=1 ;;
    --foxglove) want_foxglove=1 ;;
  esac
done

need_pkgs=()
# Headless Chromium (/usr/bin/chromium) opens the `riskshare view` pages in the tests.
[ "$want_browser" = 1 ] && ! command -v chromium >/dev/null 2>&1 && need_pkgs+=(chromium)
# node runs tests/foxglove/*.mjs; npm ci installs their packages.
[ "$want_foxglove" = 1 ] && ! command -v node >/dev/null 2>&1 && need_pkgs+=(nodejs)
[ "$want_foxglove" = 1 ] && ! command -v npm >/dev/null 2>&1 && need_pkgs+=(npm)
command -v pkg-config >/dev/null 2>&1 || need_pkgs+=(pkg-config)
# No font packages: the figures' font (DejaVu Sans) is compiled in (the `dejavu` crate).
command -v ip >/dev/null 2>&1 || need_pkgs+=(iproute2)
command -v unshare >/dev/null 2>&1 || need_pkgs+=(util-linux)
command -v openssl >/dev/null 2>&1 || need_pkgs+=(openssl)
# The `security` feature (DDS Security through RustDDS) builds against OpenSSL.
pkg-config --exists openssl 2>/dev/null || need_pkgs+=(libssl-dev)
# Message-loss tests inject loss with an iptables `statistic` rule where the kernel has
# no sch_netem (tc qdisc netem).
command -v iptables >/dev/null 2>&1 || need_pkgs+=(iptables)
# launch_scripts/multihost.sh: tc (netem) comes with iproute2; tcpdump for --capture;
# python3 runs launch_scripts/netdelay.py where the kernel has no netem.
command -v tc >/dev/null 2>&1 || need_pkgs+=(iproute2)
command -v tcpdump >/dev/null 2>&1 || need_pkgs+=(tcpdump)
command -v python3 >/dev/null 2>&1 || need_pkgs+=(python3)
if [ ${#need_pkgs[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing ${need_pkgs[*]}" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${need_pkgs[@]}" >/dev/null
  else
    echo "setup: please install: ${need_pkgs[*]}" >&2
  fi
fi

if [ "$want_python" = 1 ] && [ -f tests/interop/requirements.txt ]; then
  venv=target/pyenv
  if [ ! -x "$venv/bin/python" ] || ! cmp -s tests/interop/requirements.txt "$venv/.requirements"; then
    echo "setup: creating $venv" >&2
    rm -rf "$venv"
    python3 -m venv "$venv" || {
      echo "setup: python3 -m venv failed; installing python3-venv" >&2
      apt-get install -y -qq python3-venv >/dev/null && python3 -m venv "$venv"
    }
    "$venv/bin/pip" install --quiet --disable-pip-version-check -r tests/interop/requirements.txt
    cp tests/interop/requirements.txt "$venv/.requirements"
  fi
  # The browser test's DevTools client (tests/browser/view_check.py).
  if ! cmp -s tests/browser/requirements.txt "$venv/.requirements-browser"; then
    "$venv/bin/pip" install --quiet --disable-pip-version-check -r tests/browser/requirements.txt
    cp tests/browser/requirements.txt "$venv/.requirements-browser"
  fi
fi

# Foxglove's libraries and Studio's web build, exactly as locked; again only when the lock
# changed since the last install.
if [ "$want_foxglove" = 1 ] && command -v npm >/dev/null 2>&1; then
  fox=tests/foxglove
  if [ ! -d "$fox/node_modules" ] || ! cmp -s "$fox/package-lock.json" "$fox/node_modules/.riskshare-lock"; then
    echo "setup: npm ci in $fox" >&2
    (cd "$fox" && npm ci --no-audit --no-fund --loglevel=error >/dev/null)
    cp "$fox/package-lock.json" "$fox/node_modules/.riskshare-lock"
  fi
fi

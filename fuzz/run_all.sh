#!/usr/bin/env bash
# Runs every fuzz target for SECONDS seconds each (default 60), one after the other, on
# the stable toolchain (RUSTC_BOOTSTRAP lets cargo-fuzz pass its -Z flags). New corpus
# entries go to fuzz/corpus/<target>, crashes to fuzz/artifacts/<target>. Prints one
# line per target and exits non-zero if any target found a crash.
# Usage: fuzz/run_all.sh [SECONDS] [TARGET...]
set -uo pipefail
cd "$(dirname "$0")"
secs="${1:-60}"
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    targets=(cdr_odometry cdr_twist_stamped cdr_accel_stamped cdr_agent_spec cdr_risk_state cdr_clock
        scenario_toml snapshot_json)
fi
export RUSTC_BOOTSTRAP=1
# -O release, -a debug assertions (integer overflow panics), no sanitizer: the product
# is safe Rust, what we look for is panics, aborts, hangs and memory blow-ups.
flags=(-O -a -s none)
cargo fuzz build "${flags[@]}" || exit 2
failed=0
for t in "${targets[@]}"; do
    mkdir -p "corpus/$t" "seeds/$t"
    log="/tmp/riskshare_fuzz_$t.log"
    if cargo fuzz run "${flags[@]}" "$t" "corpus/$t" "seeds/$t" -- \
        -max_total_time="$secs" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
        >"$log" 2>&1; then
        runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$')
        echo "$t: ok, ${runs:-?} runs in ${secs}s (log $log)"
    else
        echo "$t: FAILED, see $log and fuzz/artifacts/$t/"
        failed=1
    fi
done
exit $failed

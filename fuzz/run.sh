#!/usr/bin/env bash
# Runs every fuzz target for SECONDS each (default 60) on one core at low priority and prints,
# per target, the executions, the coverage (libFuzzer's edge `cov` and feature `ft` counts)
# and whether it crashed. New inputs go to fuzz/target/work/<target> (not committed); the
# committed seeds in fuzz/corpus/<target> are read, never written. Crash inputs land in
# fuzz/artifacts/<target>/. Exits non-zero when a target crashed.
#
#   fuzz/run.sh 60              every target for 60 s
#   fuzz/run.sh 30 march config  only these targets
set -euo pipefail
cd "$(dirname "$0")"
secs=${1:-60}
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    targets=(pipeline project_splat march read_bgeo read_vtk read_ply config)
fi
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
export CARGO_TARGET_DIR="$PWD/target"
# Debug assertions on (-a); no sanitizer: froth has no unsafe code, so ASan would only slow it.
nice cargo +nightly fuzz build -a -s none >/dev/null
status=0
printf '%-14s %6s %12s %8s %8s %7s  %s\n' target secs execs cov ft corpus result
for t in "${targets[@]}"; do
    mkdir -p "target/work/$t"
    log="target/work/$t.log"
    if nice cargo +nightly fuzz run -a -s none "$t" "target/work/$t" "corpus/$t" -- \
        -max_total_time="$secs" -print_final_stats=1 >"$log" 2>&1; then
        result=ok
    else
        result="CRASH (see $log, artifacts/$t)"
        status=1
    fi
    execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo '?')
    last=$(grep -E '^#[0-9]+' "$log" | grep 'cov:' | tail -1)
    cov=$(sed -E 's/.* cov: ([0-9]+).*/\1/' <<<"$last")
    ft=$(sed -E 's/.* ft: ([0-9]+).*/\1/' <<<"$last")
    corp=$(sed -E 's/.* corp: ([0-9]+).*/\1/' <<<"$last")
    printf '%-14s %6s %12s %8s %8s %7s  %s\n' "$t" "$secs" "$execs" "$cov" "$ft" "$corp" "$result"
done
exit $status

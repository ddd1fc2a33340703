#!/usr/bin/env bash
# Fuzzes every file parser of tosc::cloud::io (through `parse_geometry`) for
# ${SECONDS_PER_TARGET:-60} seconds each, one target after the other. Run by hand, not by CI.
#
# Needs cargo-fuzz (`cargo install cargo-fuzz --locked`). Only a stable toolchain is needed:
# RUSTC_BOOTSTRAP=1 lets it accept the sanitizer flags cargo-fuzz passes.
#
#   fuzz/run.sh                          # every target, 60 s each
#   SECONDS_PER_TARGET=600 TARGETS="ply npz" fuzz/run.sh
#
# Environment: TARGETS (default: all), SECONDS_PER_TARGET, FUZZ_TARGET_DIR (build folder of the
# instrumented build, kept apart from the normal one: default fuzz/target), FUZZ_JOBS (parallel
# fuzzing processes per target, default 1).
# Seeds: small files of every format written by the crate's own writers plus bundled meshes
# (the ignored test `write_fuzz_seeds`), merged into fuzz/corpus/<target>. Crashes land in
# fuzz/artifacts/<target>/; a summary per target is printed at the end.
set -uo pipefail
cd "$(dirname "$0")/.."
root=$PWD
targets=${TARGETS:-"ply pcd xyz npy npz obj stl gltf"}
seconds=${SECONDS_PER_TARGET:-60}
jobs=${FUZZ_JOBS:-1}
fuzz_target_dir=${FUZZ_TARGET_DIR:-$root/fuzz/target}
logs=$root/fuzz/logs
mkdir -p "$logs"

echo "== seeds"
TOSC_FUZZ_SEEDS=$root/fuzz/corpus cargo test --quiet --test io_formats write_fuzz_seeds -- --ignored ||
    { echo "could not write the seeds"; exit 1; }

export RUSTC_BOOTSTRAP=1
status=0
for t in $targets; do
    echo "== $t ($seconds s)"
    extra=()
    [[ -f fuzz/dicts/$t.dict ]] && extra+=(-dict="fuzz/dicts/$t.dict")
    # -jobs=1 would fork a child logging to ./fuzz-0.log; ask for it only when parallel.
    ((jobs > 1)) && extra+=(-jobs="$jobs" -workers="$jobs")
    # --debug-assertions: overflow checks on, as in the test profile, so arithmetic on
    # header values that overflows is found, not wrapped silently.
    CARGO_TARGET_DIR=$fuzz_target_dir cargo fuzz run --debug-assertions "$t" "fuzz/corpus/$t" -- \
        -max_total_time="$seconds" -rss_limit_mb=2048 -malloc_limit_mb=1024 -timeout=10 \
        -print_final_stats=1 "${extra[@]}" \
        >"$logs/$t.log" 2>&1 || { status=1; echo "   $t: CRASH (see $logs/$t.log, fuzz/artifacts/$t/)"; }
    runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$logs/$t.log" | awk '{s+=$2} END {print s+0}')
    cov=$(grep -o 'cov: [0-9]*' "$logs/$t.log" | tail -1)
    corpus=$(find "fuzz/corpus/$t" -type f | wc -l)
    echo "   $t: $runs executions, $cov, corpus $corpus files"
done
exit $status

#!/usr/bin/env bash
# One fuzzing campaign: each named target (default: all) runs until 1,000,000 executions or
# 30 minutes, whichever comes first, with libFuzzer's 2 GiB RSS and 30 s per-input limits.
# Logs go to fuzz/logs/<target>.log; the last line of each is libFuzzer's "Done N runs in S s".
# Needs cargo-fuzz; on a stable toolchain run it with RUSTC_BOOTSTRAP=1. Run seed.sh first.
set -euo pipefail
cd "$(dirname "$0")"
targets=${*:-"cfg cfg_forward weights cfg_weights image npy calibration_csv nms voc_labels yolo_labels"}
mkdir -p logs
# The crate feature each target needs (see Cargo.toml); cfg and weights need none (no Burn).
feature() {
    case $1 in
        cfg_forward | cfg_weights | image | npy) echo "--features core" ;;
        calibration_csv) echo "--features ranging" ;;
        nms) echo "--features postprocess" ;;
        voc_labels | yolo_labels) echo "--features eval" ;;
    esac
}
for t in $targets; do
    # shellcheck disable=SC2046 # the feature flag is one or two words
    cargo fuzz run $(feature "$t") "$t" "corpus/$t" -- -runs=1000000 -max_total_time=1800 \
        -rss_limit_mb=2048 -timeout=30 -print_final_stats=1 >"logs/$t.log" 2>&1 \
        || { echo "$t: FAILED (see fuzz/logs/$t.log)"; continue; }
    echo "$t: $(grep -E '^Done [0-9]+ runs' "logs/$t.log" | tail -1)"
done

#!/usr/bin/env bash
# Prints the hostile-input cases of the test suite as Markdown table rows, one per case, with
# the exact error message each gives (the tests print "CASE <name>: <error>" under
# --nocapture and assert the error's kind themselves). Used to regenerate the tables of
# HOSTILE_INPUTS.md:  bash tools/hostile_cases.sh > /tmp/cases.md
set -euo pipefail
cd "$(dirname "$0")/.."
for crate in lifebuoy-core lifebuoy-postprocess lifebuoy-ranging lifebuoy-eval; do
    echo
    echo "### $crate"
    echo
    echo "| case | error |"
    echo "|---|---|"
    cargo test -q -p "$crate" --test hostile_inputs -- --nocapture --test-threads=1 2>/dev/null \
        | sed -n 's/^CASE \([^:]*\): \(.*\)$/| \1 | `\2` |/p' \
        | sed 's/`\(.*\)|\(.*\)`/`\1\\|\2`/'
done

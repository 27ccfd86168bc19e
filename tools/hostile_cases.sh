#!/usr/bin/env bash
# Prints the hostile-input cases of the test suite as Markdown tables, one per crate and one row
# per case, with the exact error message each gives (the tests print "CASE <name>: <error>"
# under --nocapture and assert the error's kind themselves). Regenerates the tables of
# HOSTILE_INPUTS.md:  bash tools/hostile_cases.sh [cargo test options, e.g. --features wgpu]
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace "$@" --test hostile_inputs --no-run --message-format=json 2>/dev/null \
    | python3 -c '
import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == "hostile_inputs":
        print(m["package_id"].split("#")[0].rsplit("/", 1)[-1], m["executable"])
' | sort | while read -r crate exe; do
    echo
    echo "### $crate"
    echo
    echo "| case | error |"
    echo "|---|---|"
    (cd "crates/$crate" && "$exe" --nocapture --test-threads=1 2>/dev/null) | python3 -c '
import sys
for line in sys.stdin:
    # libtest prints "test name ... " before the first line a test prints.
    at = line.find("CASE ")
    if at >= 0 and ": " in line[at:]:
        case, error = line[at + 5:].rstrip("\n").split(": ", 1)
        error = error.replace("|", "\\|")
        tick = "``" if "`" in error else "`"
        pad = " " if "`" in error else ""
        print(f"| {case} | {tick}{pad}{error}{pad}{tick} |")
'
done

#!/usr/bin/env bash
# Fills fuzz/corpus/<target>/ (ignored by git) with the committed seeds (fuzz/seeds/), the
# committed hostile inputs the replay tests use (crates/*/tests/hostile/<target>/) and the real
# files of ../shared (cfgs, images; the shared files are never copied into the repository).
set -euo pipefail
cd "$(dirname "$0")"
root=..
shared=${LIFEBUOY_SHARED:-$root/../shared}
targets="cfg cfg_forward weights cfg_weights image npy calibration_csv nms voc_labels yolo_labels"
for t in $targets; do
    mkdir -p "corpus/$t"
    [ -d "seeds/$t" ] && cp -n seeds/$t/* "corpus/$t/" || true
    for crate in lifebuoy-darknet lifebuoy-core lifebuoy-ranging lifebuoy-postprocess lifebuoy-eval; do
        d="$root/crates/$crate/tests/hostile/$t"
        [ -d "$d" ] && cp -n "$d"/* "corpus/$t/" || true
    done
done
for cfg in "$shared"/cfg/*.cfg "$shared"/models/*/*.cfg "$root"/cfg/*.cfg; do
    cp -n "$cfg" corpus/cfg/
    cp -n "$cfg" corpus/cfg_forward/
done
# The image target reads 3 bytes (network width, height, flags) before the image.
for img in "$shared"/images/*.png "$shared"/images/*.jpg; do
    { printf '\077\077\000'; cat "$img"; } > "corpus/image/shared-$(basename "$img").bin"
done
cp -n "$root"/crates/lifebuoy-core/tests/fixtures/opencv/*.npy corpus/npy/ 2>/dev/null || true
cp -n "$root"/crates/lifebuoy-ranging/tests/data/*.csv corpus/calibration_csv/
for t in $targets; do echo "$t: $(ls corpus/$t | wc -l) inputs"; done

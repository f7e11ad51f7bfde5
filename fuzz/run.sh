#!/usr/bin/env bash
# Runs tapmap's fuzz targets (cargo-fuzz; needs a nightly toolchain and `cargo install
# cargo-fuzz`): `fuzz/run.sh [RUNS] [TARGET...]`, default 10 million inputs each for `wire`
# and `model_file`. The corpus starts from the golden wire vectors and the shipped model and
# grows in fuzz/corpus/ (not committed). A crash is written to fuzz/artifacts/TARGET/: add it
# as a regression test beside the code it broke.
# Bounds: no input may make a reader allocate more than 64 MiB at once or 512 MiB in all.
set -euo pipefail
cd "$(dirname "$0")"
runs=${1:-10000000}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(wire model_file)
for target in "${targets[@]}"; do
    mkdir -p "corpus/$target"
    [ -d "seeds/$target" ] && cp -n seeds/"$target"/* "corpus/$target/" 2>/dev/null || true
    [ "$target" = model_file ] && cp -n ../models/tapmap-default.onnx "corpus/$target/" || true
    cargo +nightly fuzz run -O "$target" "corpus/$target" -- \
        -runs="$runs" -rss_limit_mb=512 -malloc_limit_mb=64 -timeout=10 -print_final_stats=1
done

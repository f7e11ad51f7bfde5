#!/usr/bin/env bash
# Runs tapmap's fuzz targets (cargo-fuzz; needs a nightly toolchain and `cargo install
# cargo-fuzz`): `fuzz/run.sh [RUNS] [TARGET...]`, default 10 million inputs each for every
# target: `wire` (every message kind), `ros1` and `ros2` (the ROS decoders and the bridge's
# conversions), `map_file`, `world_file`, `audio_file`, `profile` and `model_file`. The corpus
# starts from fuzz/seeds/ (golden wire vectors, ROS messages, small maps, the shipped worlds,
# WAVs, profiles; `fuzz/make_seeds.py` writes the file seeds) and the shipped model, and grows in
# fuzz/corpus/ (not committed). A crash is written to fuzz/artifacts/TARGET/: add it as a
# regression test beside the code it broke.
# model_file: the shipped model is 230 KB, so its inputs run at about 0.7 k/s. Its seeds also hold
# three small networks with the shipped model's metadata (2.5 KB; written by
# `TAPMAP_MODEL_FUZZ_SEEDS=fuzz/seeds/model_file cargo test -p tapmap-model --features tract
# small_`); `SMALL_MODELS=1 fuzz/run.sh N model_file` fuzzes from those alone, inputs up to 8 KB,
# at about 3-6 k/s, in corpus/model_file_small.
# Bounds: no input may make a reader allocate more than 64 MiB at once; the picture readers
# (maps, worlds) decode up to 64 M pixels and 256 MiB by design, so their targets get 320 MiB at
# once. The whole process may hold 1 GiB: over millions of runs libFuzzer's own corpus and
# ASan's quarantine grow past 512 MiB (audio_file reached 538 MiB after 5.3 M inputs, while the
# input it stopped on replays in 61 MiB).
set -euo pipefail
cd "$(dirname "$0")"
runs=${1:-10000000}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(wire ros1 ros2 map_file world_file audio_file profile model_file)
for target in "${targets[@]}"; do
    corpus="corpus/$target"
    extra=()
    if [ "$target" = model_file ] && [ "${SMALL_MODELS:-0}" = 1 ]; then
        # The small seed networks only, inputs up to 8 KB: about 4x the inputs per second.
        corpus="corpus/model_file_small"
        extra=(-max_len=8192)
    fi
    mkdir -p "$corpus"
    [ -d "seeds/$target" ] && cp -n seeds/"$target"/* "$corpus/" 2>/dev/null || true
    [ "$target" = model_file ] && [ -z "${extra[*]}" ] && cp -n ../models/tapmap-default.onnx "$corpus/" || true
    limits=(-rss_limit_mb=1024 -malloc_limit_mb=64)
    case "$target" in map_file | world_file) limits=(-rss_limit_mb=1024 -malloc_limit_mb=320) ;; esac
    cargo +nightly fuzz run -O "$target" "$corpus" -- \
        -runs="$runs" "${limits[@]}" "${extra[@]}" -timeout=10 -print_final_stats=1
done

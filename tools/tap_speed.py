#!/usr/bin/env python3
"""One tap's computing, tapmap against the Python stack a researcher would use, on the same
files in the same run, one core each.

    python3 tools/tap_speed.py [--clips 200] [--pairs 5] [--tapmap target/release/tapmap]

Per tap: read a stereo WAV, NLMS with the rear microphone (64 taps, the same double-talk rule),
40 MFCC x 45 frames, the CNN (tapmap's shipped model), softmax.

- tapmap: `tapmap classify FILES --json` on its default engine; start-up (process, model
  load) is subtracted by also timing it on one file.
- Python: soundfile + NLMS (numba, and a plain numpy loop) + librosa.feature.mfcc +
  onnxruntime, all loaded and warmed up before the clock starts. Tiny values (< 1e-20) are
  flushed to zero before librosa, its best case (without it, subnormal arithmetic slows its FFT
  several times).

Paired runs alternate which side goes first; the figure is the median of the per-pair ratios.
It also checks tapmap's CNN against ONNX Runtime: on mono clips (no denoiser, so both sides
take the very same MFCC from `tapmap features`), every probability must agree within 1e-5.

The Python packages are installed from PyPI into a venv the script makes
(target/tap-speed-venv) the first time.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from speed_venv import run_in_venv

ROOT = Path(__file__).resolve().parent.parent
VENV = ROOT / "target" / "tap-speed-venv"
PACKAGES = [
    "numpy==2.4.6",
    "numba==0.68.1",
    "librosa==0.11.0",
    "onnxruntime==1.32.0",
    "soundfile==0.14.0",
]


def ensure_venv():
    """Re-runs this script in the venv, making it first if needed."""
    run_in_venv(VENV, PACKAGES, __file__)


def main():
    ensure_venv()
    # One core, one thread, for both sides.
    os.environ.update(OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

    import librosa
    import numba
    import numpy as np
    import onnxruntime
    import soundfile

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clips", type=int, default=200)
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--numpy-clips", type=int, default=20, help="clips for the numpy NLMS")
    parser.add_argument("--tapmap", default=str(ROOT / "target" / "release" / "tapmap"))
    args = parser.parse_args()
    tapmap = Path(args.tapmap)
    if not tapmap.exists():
        subprocess.run(["cargo", "build", "--release", "-p", "tapmap"], cwd=ROOT, check=True)
    model_path = ROOT / "models" / "tapmap-default.onnx"

    FILTER_LEN, STEP, REG, DOUBLE_TALK, WINDOW = 64, 0.02, 1e-3, 4.0, 256
    CLIP = 22528

    @numba.njit(cache=False, fastmath=False)
    def nlms_numba(front, rear):
        weights = np.zeros(FILTER_LEN, dtype=np.float32)
        out = np.empty(front.shape[0], dtype=np.float32)
        ref_power = 0.0
        front_power = 0.0
        rear_power = 0.0
        for n in range(front.shape[0]):
            ref_power += float(rear[n]) ** 2
            if n >= FILTER_LEN:
                ref_power -= float(rear[n - FILTER_LEN]) ** 2
            front_power += float(front[n]) ** 2
            rear_power += float(rear[n]) ** 2
            if n >= WINDOW:
                front_power -= float(front[n - WINDOW]) ** 2
                rear_power -= float(rear[n - WINDOW]) ** 2
            reach = min(FILTER_LEN, n + 1)
            estimate = np.float32(0.0)
            for k in range(reach):
                estimate += weights[k] * rear[n - k]
            error = front[n] - estimate
            out[n] = error
            if front_power > DOUBLE_TALK * max(rear_power, 1e-300):
                continue
            gain = np.float32(STEP) * error / np.float32(REG + max(ref_power, 0.0))
            for k in range(reach):
                weights[k] += gain * rear[n - k]
        return out

    def nlms_numpy(front, rear):
        weights = np.zeros(FILTER_LEN, dtype=np.float32)
        padded = np.concatenate([np.zeros(FILTER_LEN - 1, dtype=np.float32), rear])
        out = np.empty_like(front)
        power = np.concatenate([[0.0], np.cumsum(padded.astype(np.float64) ** 2)])
        f2 = np.concatenate([[0.0], np.cumsum(front.astype(np.float64) ** 2)])
        r2 = np.concatenate([[0.0], np.cumsum(rear.astype(np.float64) ** 2)])
        for n in range(front.shape[0]):
            window = padded[n : n + FILTER_LEN][::-1]
            error = front[n] - np.dot(weights, window)
            out[n] = error
            lo = max(0, n + 1 - WINDOW)
            if f2[n + 1] - f2[lo] > DOUBLE_TALK * max(r2[n + 1] - r2[lo], 1e-300):
                continue
            ref_power = power[n + FILTER_LEN] - power[n]
            weights += np.float32(STEP * error / (REG + ref_power)) * window
        return out

    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    session = onnxruntime.InferenceSession(str(model_path), options, providers=["CPUExecutionProvider"])
    input_name = session.get_inputs()[0].name

    def softmax(logits):
        e = np.exp(logits - logits.max())
        return e / e.sum()

    def python_tap(path, nlms):
        stereo, sr = soundfile.read(path, dtype="float32")
        front = np.ascontiguousarray(stereo[:CLIP, 0])
        rear = np.ascontiguousarray(stereo[:CLIP, 1])
        clean = nlms(front, rear)
        clean[np.abs(clean) < 1e-20] = 0.0
        mfcc = librosa.feature.mfcc(y=clean, sr=22050, n_mfcc=40)
        logits = session.run(None, {input_name: mfcc[None, None].astype(np.float32)})[0][0]
        return softmax(logits)

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        per_class = max(1, -(-args.clips // 8))
        subprocess.run(
            [str(tapmap), "synth", "--out", str(tmp / "clips"), "--per-class", str(per_class), "--seed", "7"],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        files = sorted(str(p) for p in (tmp / "clips").rglob("*.wav"))[: args.clips]
        classes = json.loads(
            subprocess.run([str(tapmap), "classify", "--json", files[0]], capture_output=True, check=True).stdout
        )[0]["probs"].keys()
        classes = sorted(classes)

        def tapmap_run(paths):
            start = time.perf_counter()
            out = subprocess.run(
                [str(tapmap), "classify", "--json", *paths],
                capture_output=True,
                check=True,
                env={**os.environ, "RUST_LOG": "warn"},
            )
            return time.perf_counter() - start, json.loads(out.stdout)

        def tapmap_per_tap():
            whole, results = tapmap_run(files)
            one, _ = tapmap_run(files[:1])
            return (whole - one) / (len(files) - 1), results

        def python_per_tap(nlms, paths):
            start = time.perf_counter()
            results = [python_tap(p, nlms) for p in paths]
            return (time.perf_counter() - start) / len(paths), results

        # Warm-ups: numba's compilation, librosa's caches, the page cache.
        python_tap(files[0], nlms_numba)
        tapmap_run(files[:2])

        pairs = []
        for i in range(args.pairs):
            if i % 2 == 0:
                ours, ours_results = tapmap_per_tap()
                theirs, theirs_results = python_per_tap(nlms_numba, files)
            else:
                theirs, theirs_results = python_per_tap(nlms_numba, files)
                ours, ours_results = tapmap_per_tap()
            pairs.append((ours, theirs))
            print(f"pair {i + 1}: tapmap {ours * 1e3:.3f} ms/tap, numba+librosa+onnxruntime {theirs * 1e3:.3f} ms/tap, ratio {theirs / ours:.2f}x")
        numpy_files = files[: args.numpy_clips]
        numpy_time, _ = python_per_tap(nlms_numpy, numpy_files)
        ours_median = statistics.median(p[0] for p in pairs)
        agree = sum(
            1
            for ours_result, theirs_p in zip(ours_results, theirs_results)
            if ours_result.get("label") == classes[int(np.argmax(theirs_p))]
        )

        # The CNN against ONNX Runtime on the very same features.
        mono = []
        for path in files[:20]:
            stereo, sr = soundfile.read(path, dtype="float32")
            target = tmp / ("mono_" + Path(path).name)
            soundfile.write(target, stereo[:CLIP, 0], sr, subtype="FLOAT")
            mono.append(str(target))
        _, ours_mono = tapmap_run(["--no-denoise", *mono])
        worst = 0.0
        for path, result in zip(mono, ours_mono):
            features = json.loads(
                subprocess.run([str(tapmap), "features", "--json", path], capture_output=True, check=True).stdout
            )
            mfcc = np.array(features["mfcc"], dtype=np.float32)
            logits = session.run(None, {input_name: mfcc[None, None]})[0][0]
            p = softmax(logits.astype(np.float64))
            ours_p = np.array([result["probs"][c] for c in classes])
            worst = max(worst, float(np.abs(p - ours_p).max()))

    ratios = sorted(theirs / ours for ours, theirs in pairs)
    print()
    print(f"clips: {len(files)} synthetic stereo taps, 22 528 samples at 22 050 Hz; one core each")
    print(f"tapmap classify (default engine): median {ours_median * 1e3:.3f} ms per tap")
    print(f"numba NLMS + librosa + onnxruntime: median {statistics.median(p[1] for p in pairs) * 1e3:.3f} ms per tap")
    print(f"  ratio (median of {len(pairs)} paired runs): {statistics.median(ratios):.2f}x  (range {ratios[0]:.2f}-{ratios[-1]:.2f})")
    print(f"numpy NLMS loop + librosa + onnxruntime: {numpy_time * 1e3:.1f} ms per tap over {len(numpy_files)} clips")
    print(f"  ratio against tapmap's median: {numpy_time / ours_median:.1f}x")
    print(f"labels agreeing between the two pipelines: {agree} of {len(files)}")
    print(f"CNN vs ONNX Runtime on the same MFCC ({len(mono)} clips): worst probability difference {worst:.2e}")
    if worst > 1e-5:
        sys.exit("tapmap's CNN disagrees with ONNX Runtime by more than 1e-5")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Makes the MFCC parity vectors: test signals as 32-bit float WAVs, and what
`librosa.feature.mfcc(y=y, sr=22050, n_mfcc=40)` (librosa's defaults otherwise) gives for them.

    pip install librosa soundfile
    python3 libs/audio/tests/data/make_mfcc_vectors.py

Writes `<name>.wav` and `mfcc_vectors.json` ({name: {"frames": F, "mfcc": [[40 × F]]}}) beside
this script.
"""

import json
import os

import librosa
import numpy as np
import soundfile

SR = 22050
HERE = os.path.dirname(os.path.abspath(__file__))


def tap(n, seed):
    """A tap-like clip: a click, then decaying modes, in a little noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / SR
    onset = 0.1
    env = np.where(t >= onset, 1.0, 0.0)
    y = np.zeros(n)
    for f, tau, a in [(430.0, 0.08, 0.5), (1210.0, 0.04, 0.3), (3170.0, 0.015, 0.2), (6900.0, 0.006, 0.1)]:
        y += a * env * np.exp(-(t - onset).clip(0) / tau) * np.sin(2 * np.pi * f * (t - onset))
    y[int(onset * SR)] += 0.8
    y += 0.003 * rng.standard_normal(n)
    return y


def signals():
    n = 22528
    t = np.arange(n) / SR
    rng = np.random.default_rng(7)
    yield "tap", tap(n, 1)
    yield "chirp", 0.4 * np.sin(2 * np.pi * (100 * t + 0.5 * (8000 - 100) * t * t / t[-1]))
    yield "noise", 0.05 * rng.standard_normal(n)
    yield "silence", np.zeros(n)
    # Other lengths: 23 039 samples still gives 45 frames; 22 491 (1.02 s) gives 44.
    yield "tap_23039", tap(23039, 2)
    yield "tap_22491", tap(22491, 3)


def main():
    out = {}
    for name, y in signals():
        y = y.astype(np.float32)
        soundfile.write(os.path.join(HERE, f"{name}.wav"), y, SR, subtype="FLOAT")
        # Read back what the WAV holds, so both sides start from the same samples.
        y, sr = soundfile.read(os.path.join(HERE, f"{name}.wav"), dtype="float32")
        assert sr == SR
        m = librosa.feature.mfcc(y=y, sr=SR, n_mfcc=40)
        out[name] = {"frames": int(m.shape[1]), "mfcc": [[round(float(v), 5) for v in row] for row in m]}
    out["_librosa"] = librosa.__version__
    with open(os.path.join(HERE, "mfcc_vectors.json"), "w") as f:
        json.dump(out, f)


if __name__ == "__main__":
    main()

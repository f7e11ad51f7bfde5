#!/usr/bin/env python3
"""Makes the vectors for reading recordings that are not already a clip: what librosa gives for
a researcher's 1.0 s files.

    pip install librosa soundfile
    python3 libs/audio/tests/data/make_fitted_vectors.py

- `tap_1s.wav`: a 1.0 s tap (22 050 samples at 22 050 Hz, 32-bit float). Its vector is
  `librosa.feature.mfcc` of the samples zero-padded at the end to 22 528 (45 frames), which is
  what tapmap does to a short clip.
- `tap_1s_44k.wav`: the same tap synthesised at 44 100 Hz (1.0 s, 32-bit float). Its vector is
  `librosa.load(path, sr=22050)` (soxr's high-quality resampler, librosa's default), padded the
  same way, then `librosa.feature.mfcc`: the field's usual way of reading such a file, which
  tapmap's own resampler (rubato) is compared with.

Writes `fitted_vectors.json` ({name: {"frames": F, "mfcc": [[40 × F]]}}) beside this script.
"""

import json
import os

import librosa
import numpy as np
import soundfile

HERE = os.path.dirname(os.path.abspath(__file__))
CLIP = 22528


def tap(rate, seconds, seed):
    """A tap-like knock 50 ms in: a click, then decaying modes, in a little noise."""
    rng = np.random.default_rng(seed)
    n = int(rate * seconds)
    t = np.arange(n) / rate
    onset = 0.05
    env = np.where(t >= onset, 1.0, 0.0)
    y = np.zeros(n)
    for f, tau, a in [(520.0, 0.07, 0.5), (1490.0, 0.035, 0.3), (3810.0, 0.012, 0.2), (7300.0, 0.005, 0.1)]:
        y += a * env * np.exp(-(t - onset).clip(0) / tau) * np.sin(2 * np.pi * f * (t - onset))
    y += 0.003 * rng.standard_normal(n)
    return y.astype(np.float32)


def mfcc_padded(y):
    y = np.pad(y, (0, max(0, CLIP - len(y))))[:CLIP]
    return librosa.feature.mfcc(y=y, sr=22050, n_mfcc=40)


def main():
    out = {}
    path = os.path.join(HERE, "tap_1s.wav")
    soundfile.write(path, tap(22050, 1.0, 11), 22050, subtype="FLOAT")
    y, _ = soundfile.read(path, dtype="float32")
    m = mfcc_padded(y)
    out["tap_1s"] = {"frames": int(m.shape[1]), "mfcc": [[round(float(v), 5) for v in row] for row in m]}
    path = os.path.join(HERE, "tap_1s_44k.wav")
    soundfile.write(path, tap(44100, 1.0, 11), 44100, subtype="FLOAT")
    y, _ = librosa.load(path, sr=22050)
    m = mfcc_padded(y)
    out["tap_1s_44k"] = {"frames": int(m.shape[1]), "mfcc": [[round(float(v), 5) for v in row] for row in m]}
    out["_librosa"] = librosa.__version__
    with open(os.path.join(HERE, "fitted_vectors.json"), "w") as f:
        json.dump(out, f)


if __name__ == "__main__":
    main()

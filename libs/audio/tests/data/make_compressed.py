"""Makes the compressed recordings the reading tests decode (run once; the files are committed):

    python3 make_compressed.py        # needs numpy and soundfile (libsndfile) from PyPI

- knock_44k_stereo.flac: 0.6 s at 44 100 Hz, 16-bit FLAC, (front, rear): a decaying 1.8 kHz knock
  15 ms in, over hiss; the rear holds the hiss and a tenth of the knock.
- knock_44k_stereo.wav: the same samples as 16-bit WAV (the lossless reference).
- knock_48k_mono.ogg: 1.0 s at 48 000 Hz, mono Ogg/Vorbis, the same knock 200 ms in.
"""

import numpy as np
import soundfile


def knock(rate, seconds, onset_s, seed):
    rng = np.random.default_rng(seed)
    t = np.arange(int(rate * seconds)) / rate
    hiss = rng.normal(0.0, 0.002, t.size)
    after = np.clip(t - onset_s, 0.0, None)
    tap = np.where(t >= onset_s, np.sin(2 * np.pi * 1800 * after) * np.exp(-after * 40) * 0.5, 0.0)
    return hiss, tap


hiss, tap = knock(44_100, 0.6, 0.015, 1)
stereo = np.stack([hiss + tap, hiss * 0.8 + tap * 0.1], axis=1)
soundfile.write("knock_44k_stereo.flac", stereo, 44_100, subtype="PCM_16")
soundfile.write("knock_44k_stereo.wav", stereo, 44_100, subtype="PCM_16")
hiss, tap = knock(48_000, 1.0, 0.2, 2)
soundfile.write("knock_48k_mono.ogg", hiss + tap, 48_000, format="OGG", subtype="VORBIS")

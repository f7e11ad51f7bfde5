#!/usr/bin/env python3
"""Turns a `tapmap synth` folder into the kind of data set a researcher brings: 44.1 kHz,
mono (the front microphone only), 16-bit, exactly 1.0 s clips, split into train/ and test/.

    tapmap synth --out S --per-class 20 --seed 21 --robot 7 --noise-spread 2
    python3 tools/phone_set.py S D --train 10

The first --train clips of each class (by file name) go to D/train/<class>/, the rest to
D/test/<class>/. Needs the PyPI packages soundfile and soxr (librosa's resampler).
"""
import argparse
import pathlib

import numpy as np
import soundfile
import soxr


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("source", type=pathlib.Path)
    parser.add_argument("out", type=pathlib.Path)
    parser.add_argument("--train", type=int, required=True, help="clips per class for train/")
    parser.add_argument("--rate", type=int, default=44_100)
    args = parser.parse_args()
    classes = sorted(p for p in args.source.iterdir() if p.is_dir())
    for folder in classes:
        files = sorted(folder.glob("*.wav"))
        for i, path in enumerate(files):
            samples, rate = soundfile.read(path, dtype="float32", always_2d=True)
            front = soxr.resample(samples[:, 0], rate, args.rate, quality="HQ")
            clip = np.zeros(args.rate, dtype=np.float32)
            clip[: min(len(front), args.rate)] = front[: args.rate]
            split = "train" if i < args.train else "test"
            target = args.out / split / folder.name / path.name
            target.parent.mkdir(parents=True, exist_ok=True)
            soundfile.write(target, clip, args.rate, subtype="PCM_16")
    print(f"{args.out}: {len(classes)} classes, {args.train} per class in train/")


if __name__ == "__main__":
    main()

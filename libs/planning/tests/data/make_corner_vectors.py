#!/usr/bin/env python3
"""Reference corners for tapmap's Shi-Tomasi: OpenCV's goodFeaturesToTrack and cornerMinEigenVal
on occupancy masks (255 occupied, 0 otherwise).

    pip install opencv-python-headless numpy
    python3 make_corner_vectors.py > corner_vectors.json

Grids are drawn with '#' occupied and anything else not; row i of the drawing is image row i,
which tapmap reads as grid row i (the response and the selection do not depend on which way up
the picture is, only the coordinates do, and these keep them equal).
"""
import json
import random

import cv2
import numpy as np


def box_against_wall():
    rows = ["." * 40 for _ in range(30)]
    rows = [list(r) for r in rows]
    for y in range(0, 3):
        for x in range(40):
            rows[y][x] = "#"
    for y in range(3, 12):
        for x in range(12, 22):
            rows[y][x] = "#"
    return ["".join(r) for r in rows]


def l_room():
    rows = [["." for _ in range(48)] for _ in range(40)]
    for y in range(40):
        for x in range(48):
            inside = (2 <= x < 46 and 2 <= y < 20) or (2 <= x < 20 and 2 <= y < 38)
            rows[y][x] = "." if inside else "#"
    # A pillar and a bin.
    for y in range(8, 11):
        for x in range(30, 33):
            rows[y][x] = "#"
    for y in range(28, 32):
        for x in range(8, 10):
            rows[y][x] = "#"
    return ["".join(r) for r in rows]


def clutter(seed):
    rng = random.Random(seed)
    w, h = 64, 48
    rows = [["." for _ in range(w)] for _ in range(h)]
    for _ in range(9):
        x0, y0 = rng.randrange(0, w - 4), rng.randrange(0, h - 4)
        x1, y1 = min(w, x0 + rng.randrange(2, 14)), min(h, y0 + rng.randrange(2, 10))
        for y in range(y0, y1):
            for x in range(x0, x1):
                rows[y][x] = "#"
    for _ in range(40):
        rows[rng.randrange(h)][rng.randrange(w)] = "#"
    return ["".join(r) for r in rows]


CASES = [
    ("box_against_wall", box_against_wall(), dict(quality=0.01, min_distance=3.0, block=3)),
    ("l_room", l_room(), dict(quality=0.01, min_distance=5.0, block=3)),
    ("clutter_block2", clutter(1), dict(quality=0.05, min_distance=2.0, block=2)),
    ("clutter_block5", clutter(2), dict(quality=0.01, min_distance=4.0, block=5)),
]


def main():
    out = []
    for name, rows, p in CASES:
        mask = np.array([[255 if c == "#" else 0 for c in row] for row in rows], dtype=np.uint8)
        corners = cv2.goodFeaturesToTrack(
            mask, maxCorners=0, qualityLevel=p["quality"], minDistance=p["min_distance"],
            blockSize=p["block"], useHarrisDetector=False)
        corners = [] if corners is None else [[int(c[0][0]), int(c[0][1])] for c in corners]
        eig = cv2.cornerMinEigenVal(mask, blockSize=p["block"], ksize=3)
        ys, xs = np.nonzero(eig > eig.max() * 0.001)
        samples = [[int(x), int(y), float(eig[y, x])] for x, y in list(zip(xs, ys))[:: max(1, len(xs) // 60)]]
        out.append(dict(name=name, rows=rows, quality_level=p["quality"],
                        min_distance=p["min_distance"], block_size=p["block"],
                        corners=corners, response_samples=samples, max_response=float(eig.max())))
    print(json.dumps(dict(opencv=cv2.__version__, cases=out), indent=1))


if __name__ == "__main__":
    main()

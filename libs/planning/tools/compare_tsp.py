#!/usr/bin/env python3
"""Compares tapmap's tour with LKH-3 (the `elkai` package) on the same path-distance matrices.

    pip install elkai
    tapmap plan --map MAP.yaml --gamma 1.0 --tour-matrix m.json
    python3 libs/planning/tools/compare_tsp.py m.json [more.json ...]

tapmap's tour is an open path from the robot (node 0) ending anywhere; LKH-3 gets it as an
asymmetric TSP whose return to the robot costs nothing.
"""

import json
import sys

import elkai


def open_path_length(d, order):
    return sum(d[a][b] for a, b in zip(order, order[1:]))


def lkh_open_path(d, runs):
    # An open path from node 0 is a closed tour whose return to node 0 is free: an asymmetric
    # matrix with column 0 all zero, which LKH-3 solves as an ATSP. LKH works in integers:
    # millimetres.
    m = [[round(v * 1000.0) for v in row] for row in d]
    for row in m:
        row[0] = 0
    tour = elkai.DistanceMatrix(m).solve_tsp(runs=runs)
    if tour[0] == tour[-1]:
        tour = tour[:-1]
    at = tour.index(0)
    return tour[at:] + tour[:at]


def main(paths):
    print(f"{'matrix':40} {'stops':>5} {'tapmap m':>10} {'LKH-3 m':>10} {'ratio':>7}")
    worst = 1.0
    for path in paths:
        with open(path) as f:
            data = json.load(f)
        d = data["distances_m"]
        if len(d) < 4:
            continue
        ours = open_path_length(d, data["order"])
        theirs = open_path_length(d, lkh_open_path(d, runs=20))
        ratio = ours / theirs if theirs > 0 else 1.0
        worst = max(worst, ratio)
        print(f"{path:40} {len(d) - 1:5d} {ours:10.2f} {theirs:10.2f} {ratio:7.4f}")
    print(f"worst ratio tapmap / LKH-3: {worst:.4f}")


if __name__ == "__main__":
    main(sys.argv[1:])

#!/usr/bin/env python3
"""The planner, tapmap against the Python stack a robotics engineer would use, on the same grid
in the same run, on the machine's cores; and tapmap's tour against LKH-3 on the same distance matrices.

    python3 tools/plan_speed.py [--sides 1000,4000] [--pairs 3] [--tapmap target/release/tapmap]
    python3 tools/plan_speed.py --tour-only

**Tap points** (Algorithm 1, lines 6-25, tour excluded) on square grids tiled from a real SLAM map
(shared/maps/uos_avz5floor_open, 5 cm cells), the same grids as `cargo bench -p tapmap-planning`:

- tapmap: `tapmap plan --map GRID.yaml --json`; the figure is its `tap_points_ms`, the wall time
  from classifying the grid to the last tap (loading the file is not counted; the corners are
  found on a second thread beside the reach and the boundary).
- Python: numpy thresholds, OpenCV's connectedComponents for the cells the robot reaches,
  boundary cells by dilation, the boundary graph and its components in networkx, OpenCV's
  goodFeaturesToTrack, of its corners those where the boundary turns (numpy's eigenvalues of
  the boundary cells' covariance around each), pieces between them and their end-to-end order in
  networkx, tap points γ apart with OpenCV's distance transform for the robot's clearance. The
  grid is loaded before the clock starts; OpenCV uses its own threads as it likes (networkx has
  none).

Both sides print how many boundary cells, components, corners, segments and taps they found, so
it is plain that they did the same work. Paired runs alternate which side goes first; the
figure is the median of the per-pair ratios.

**The tour**: `tapmap plan --tour-matrix` on the shared maps (γ 0.5 and 1, and the racecar
building at γ 0.3 for 1 000+ stops). LKH-3 (the `elkai` package) solves the exact path-distance
matrix as an open path from the robot; tapmap solves its own (the same exact matrix up to 300
stops, the hub matrix of `tapmap_planning::distances` beyond), and both tours are measured on the
exact one. Printed: stops, tapmap's tour time (its `distances` and `tour` stages), both lengths,
their ratio and LKH-3's runs (`--lkh-runs`, 10; `--lkh-runs-large`, 3, past 1 000 stops, where
a run takes about 40 s).

The Python packages are installed from PyPI into a venv the script makes
(target/plan-speed-venv) the first time.
"""

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from speed_venv import run_in_venv

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "libs" / "planning" / "tools"))
SHARED_MAPS = ROOT.parent / "shared" / "maps"
VENV = ROOT / "target" / "plan-speed-venv"
PACKAGES = [
    "numpy==2.4.6",
    "opencv-python-headless==5.1.0.95",
    "networkx==3.6.1",
    "elkai==2.0.1",
]
# Instances past this many stops get `--lkh-runs-large` LKH-3 runs (a run takes about 40 s at
# 1 019 stops on a 2-core machine; ten took over 10 minutes).
LARGE_STOPS = 1000
# tapmap's defaults (PlanParams::default and the thresholds of map_server).
SIGMA_CELLS = 25
QUALITY = 0.01
MIN_DISTANCE_M = 0.2
BLOCK_SIZE = 3
# tapmap_planning::corners::{TURN_RADIUS_M, MIN_TURN_SPREAD}.
TURN_RADIUS_M = 0.5
MIN_TURN_SPREAD = 0.03
STANDOFF_M = 0.35
ROBOT_RADIUS_M = 0.2


def ensure_venv():
    """Re-runs this script in the venv, making it first if needed."""
    run_in_venv(VENV, PACKAGES, __file__)


def read_pgm(path):
    import numpy as np

    data = path.read_bytes()
    fields = []
    at = 0
    while len(fields) < 4:
        while data[at : at + 1].isspace():
            at += 1
        if data[at : at + 1] == b"#":
            at = data.index(b"\n", at) + 1
            continue
        end = at
        while not data[end : end + 1].isspace():
            end += 1
        fields.append(data[at:end])
        at = end
    at += 1
    width, height, maxval = int(fields[1]), int(fields[2]), int(fields[3])
    if fields[0] != b"P5" or maxval > 255:
        raise SystemExit(f"{path}: only 8-bit binary PGM is read here")
    return np.frombuffer(data[at : at + width * height], dtype=np.uint8).reshape(height, width)


def tiled_map(side, folder):
    """A side x side map tiled from uos_avz5floor_open, written as map_server YAML + PGM; returns
    (yaml path, occupancy values in ROS convention, bottom row first)."""
    import numpy as np

    source = read_pgm(SHARED_MAPS / "uos_avz5floor_open.pgm")
    h, w = source.shape
    # The PGM's first row is the map's top; tile from the bottom-left as the bench does.
    flipped = source[::-1]
    rows = np.tile(flipped, (side // h + 1, side // w + 1))[:side, :side]
    pgm = folder / f"tiled-{side}.pgm"
    with open(pgm, "wb") as f:
        f.write(f"P5\n{side} {side}\n255\n".encode())
        f.write(np.ascontiguousarray(rows[::-1]).tobytes())
    yaml = folder / f"tiled-{side}.yaml"
    yaml.write_text(
        f"image: {pgm.name}\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    # map_server: p = (255 - v) / 255; occupied above 0.65 -> 100, free below 0.196 -> 0.
    p = (255.0 - rows.astype(np.float64)) / 255.0
    occupancy = np.full(rows.shape, -1, dtype=np.int8)
    occupancy[p > 0.65] = 100
    occupancy[p < 0.196] = 0
    return yaml, occupancy


def python_taps(occupancy, resolution, robot_xy, gamma):
    """The tap-point pipeline in numpy + OpenCV + networkx. Returns counts per stage."""
    import cv2
    import networkx as nx
    import numpy as np

    height, width = occupancy.shape
    free = (occupancy >= 0) & (occupancy < 20)
    occupied = occupancy >= 65
    kernel = np.ones((3, 3), np.uint8)
    # As tapmap: a single unknown cell touching both free and occupied cells counts as wall.
    unknown = ~free & ~occupied
    touches_free = cv2.dilate(free.astype(np.uint8), kernel, borderValue=0) > 0
    touches_occupied = cv2.dilate(occupied.astype(np.uint8), kernel, borderValue=0) > 0
    occupied = occupied | (unknown & touches_free & touches_occupied)
    # Where the robot fits: clearance (distance to the nearest occupied cell) above its radius,
    # or above 0.12 m within 0.45 m of the robot; its own cell always.
    clearance = cv2.distanceTransform((~occupied).astype(np.uint8), cv2.DIST_L2, 5) * resolution
    rx, ry = int(robot_xy[0] / resolution), int(robot_xy[1] / resolution)
    fits = free & (clearance > ROBOT_RADIUS_M)
    ys_, xs_ = np.ogrid[:height, :width]
    near = ((xs_ + 0.5) * resolution - robot_xy[0]) ** 2 + (
        (ys_ + 0.5) * resolution - robot_xy[1]
    ) ** 2 < 0.45**2
    fits |= free & near & (clearance > 0.12)
    # Reach: the region (8-connected) of cells the robot fits on that holds the robot. As
    # tapmap: a robot off the grid checks no reach; one on a cell that is not free reaches
    # nothing.
    if not (0 <= rx < width and 0 <= ry < height):
        reached = np.ones_like(free)
    elif free[ry, rx]:
        fits[ry, rx] = True
        _, labels = cv2.connectedComponents(fits.astype(np.uint8), connectivity=8)
        reached = labels == labels[ry, rx]
    else:
        reached = np.zeros_like(free)
    # Boundary cells: occupied with a free 8-neighbour.
    boundary = occupied & touches_free
    ys, xs = np.nonzero(boundary)
    graph = nx.Graph()
    graph.add_nodes_from((ys * width + xs).tolist())
    for dy, dx in [(0, 1), (1, -1), (1, 0), (1, 1)]:
        a = boundary[max(0, -dy) : height - max(0, dy), max(0, -dx) : width - max(0, dx)]
        b = boundary[max(0, dy) :, max(0, dx) :][: a.shape[0], : a.shape[1]]
        both = a & b
        ey, ex = np.nonzero(both)
        ey, ex = ey + max(0, -dy), ex + max(0, -dx)
        source = ey * width + ex
        target = (ey + dy) * width + (ex + dx)
        graph.add_edges_from(zip(source.tolist(), target.tolist()))
    components = [c for c in nx.connected_components(graph) if len(c) >= SIGMA_CELLS]
    # Corners: Shi-Tomasi on the occupied mask.
    found = cv2.goodFeaturesToTrack(
        occupied.astype(np.float32),
        maxCorners=0,
        qualityLevel=QUALITY,
        minDistance=MIN_DISTANCE_M / resolution,
        blockSize=BLOCK_SIZE,
    )
    corners = [] if found is None else found.reshape(-1, 2)
    # Split only where the boundary turns: the spread of the boundary cells within
    # TURN_RADIUS_M of a corner (smaller over larger eigenvalue of their covariance).
    r = max(1, int(round(TURN_RADIUS_M / resolution)))
    ry, rx = np.mgrid[-r : r + 1, -r : r + 1]
    disk = rx * rx + ry * ry <= r * r
    turning = []
    for cx, cy in corners:
        x, y = int(round(cx)), int(round(cy))
        x0, x1, y0, y1 = max(0, x - r), min(width, x + r + 1), max(0, y - r), min(height, y + r + 1)
        window = boundary[y0:y1, x0:x1] & disk[y0 - y + r : y1 - y + r, x0 - x + r : x1 - x + r]
        wy, wx = np.nonzero(window)
        if len(wx) < 3:
            turning.append((cx, cy))
            continue
        small, large = np.linalg.eigvalsh(np.cov(np.stack([wx, wy]).astype(float), bias=True))
        if large > 0 and small >= MIN_TURN_SPREAD * large:
            turning.append((cx, cy))
    cut = set()
    for cx, cy in turning:
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                x, y = int(round(cx)) + dx, int(round(cy)) + dy
                if 0 <= x < width and 0 <= y < height and boundary[y, x]:
                    cut.add(y * width + x)
    # Segments: pieces between the cuts, each ordered end to end.
    segments = []
    for component in components:
        kept = graph.subgraph(component - cut)
        pieces = [p for p in nx.connected_components(kept) if len(p) >= 2]
        if not pieces:
            pieces = [component]
        for piece in pieces:
            sub = graph.subgraph(piece)
            start = next(iter(piece))
            far = list(nx.bfs_tree(sub, start))[-1]
            lengths = nx.single_source_shortest_path_length(sub, far)
            other = max(lengths, key=lengths.get)
            segments.append(nx.shortest_path(sub, far, other))
    # Taps: γ apart along each segment, facing it, with a reachable approach pose clear of
    # obstacles by the robot's radius.
    taps = 0
    approached = 0
    for path in segments:
        cells = np.array(path)
        py, px = cells // width, cells % width
        step = np.where((np.diff(px) != 0) & (np.diff(py) != 0), np.sqrt(2.0), 1.0) * resolution
        along = np.concatenate([[0.0], np.cumsum(step)])
        length = along[-1] + resolution
        if length < 1.5 * gamma:
            offsets = [length / 2]
        else:
            count = max(1, round(length / gamma))
            first = (length - (count - 1) * gamma) / 2
            offsets = [first + i * gamma for i in range(count)]
        for offset in offsets:
            i = min(int(np.searchsorted(along, offset - resolution / 2)), len(path) - 1)
            a, b = max(0, i - 3), min(len(path) - 1, i + 3)
            tx, ty = float(px[b] - px[a]), float(py[b] - py[a])
            window = free[max(0, py[i] - 1) : py[i] + 2, max(0, px[i] - 1) : px[i] + 2]
            fy, fx = np.nonzero(window)
            fx, fy = (fx - 1).sum(), (fy - 1).sum()
            norm = np.hypot(tx, ty)
            nx_, ny_ = (-ty / norm, tx / norm) if norm > 0 else (fx, fy)
            if nx_ * fx + ny_ * fy < 0:
                nx_, ny_ = -nx_, -ny_
            unit = np.hypot(nx_, ny_) or 1.0
            nx_, ny_ = nx_ / unit, ny_ / unit
            taps += 1
            for factor in (1.0, 1.25, 1.5, 0.8):
                bx = int((px[i] + 0.5 + nx_ * STANDOFF_M * factor / resolution))
                by = int((py[i] + 0.5 + ny_ * STANDOFF_M * factor / resolution))
                if (
                    0 <= bx < width
                    and 0 <= by < height
                    and reached[by, bx]
                    and clearance[by, bx] > ROBOT_RADIUS_M
                ):
                    approached += 1
                    break
    return {
        "boundary cells": int(boundary.sum()),
        "components": len(components),
        "corners": len(corners),
        "segments": len(segments),
        "taps": taps,
        "approached": approached,
    }


def run_tapmap(tapmap, yaml, robot, gamma, matrix=None):
    command = [tapmap, "plan", "--map", str(yaml), "--gamma", str(gamma), "--json"]
    if robot is not None:
        command += ["--robot", f"{robot[0]},{robot[1]}"]
    if matrix is not None:
        command += ["--tour-matrix", str(matrix)]
    out = subprocess.run(command, check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def tapmap_counts(plan):
    return {
        "boundary cells": plan.get("boundary_cells"),
        "components": plan.get("components"),
        "corners": len(plan["corners"]),
        "segments": len(plan["segments"]),
        "taps": len(plan["taps"]),
        "approached": sum(1 for t in plan["taps"] if t.get("approach")),
    }


def taps_speed(tapmap, sides, pairs, gamma):
    robot = (22.6, 15.8)  # the bench's robot, in the first tile's corridor
    with tempfile.TemporaryDirectory() as folder:
        for side in sides:
            yaml, occupancy = tiled_map(side, Path(folder))
            ratios, ours, theirs = [], [], []
            counts = None
            for pair in range(pairs):
                def tapmap_side():
                    plan = run_tapmap(tapmap, yaml, robot, gamma)
                    return plan["tap_points_ms"] / 1e3, plan

                def python_side():
                    started = time.perf_counter()
                    result = python_taps(occupancy, 0.05, robot, gamma)
                    return time.perf_counter() - started, result

                if pair % 2 == 0:
                    (t_ours, plan), (t_theirs, result) = tapmap_side(), python_side()
                else:
                    (t_theirs, result), (t_ours, plan) = python_side(), tapmap_side()
                ours.append(t_ours)
                theirs.append(t_theirs)
                ratios.append(t_theirs / t_ours)
                counts = (tapmap_counts(plan), result)
            print(f"\ntap points on a {side} x {side} grid (gamma {gamma} m), {pairs} paired runs")
            print(f"  {'':16} {'tapmap':>10} {'python':>10}")
            for key in counts[1]:
                print(f"  {key:16} {str(counts[0].get(key)):>10} {counts[1][key]:>10}")
            print(
                f"  seconds (median) {statistics.median(ours):10.3f} "
                f"{statistics.median(theirs):10.3f}"
            )
            print(
                f"  python / tapmap: median {statistics.median(ratios):.1f}x "
                f"(range {min(ratios):.1f}-{max(ratios):.1f})"
            )


def tour_quality(tapmap, runs, large_runs):
    cases = []
    for name in ["uos_avz5floor_open", "cob_adblab", "turtlebot_willow-2010-02-18-0.10",
                 "racecar_building_31", "tb3_world_gmapping"]:
        for gamma in (0.5, 1.0):
            cases.append((SHARED_MAPS / f"{name}.yaml", None, gamma, name))
    worst = 1.0
    with tempfile.TemporaryDirectory() as folder:
        # 1 000+ stops: the racecar building at γ 0.3.
        cases.append((SHARED_MAPS / "racecar_building_31.yaml", None, 0.3, "racecar_building_31"))
        print(f"\n{'map':34} {'gamma':>5} {'stops':>5} {'tour ms':>8} {'tapmap m':>9} "
              f"{'LKH-3 m':>9} {'ratio':>7} {'runs':>4}")
        for yaml, robot, gamma, name in cases:
            matrix = Path(folder) / "matrix.json"
            plan = run_tapmap(tapmap, yaml, robot, gamma, matrix)
            data = json.loads(matrix.read_text())
            # tapmap solves on its own matrix (through hubs past 300 stops); both tours are
            # scored on the exact one, which LKH-3 is given.
            d = data["exact_distances_m"]
            if len(d) < 4:
                continue
            from compare_tsp import lkh_open_path, open_path_length

            ours = open_path_length(d, data["order"])
            # LKH-3 takes minutes a run past a thousand stops.
            lkh_runs = large_runs if len(d) - 1 > LARGE_STOPS else runs
            theirs = open_path_length(d, lkh_open_path(d, lkh_runs))
            ratio = ours / theirs if theirs > 0 else 1.0
            worst = max(worst, ratio)
            timings = dict(plan["timings_ms"])
            tour_ms = timings["distances"] + timings["tour"]
            print(f"{name:34} {gamma:5.1f} {len(d) - 1:5d} {tour_ms:8.1f} {ours:9.2f} "
                  f"{theirs:9.2f} {ratio:7.4f} {lkh_runs:>4}", flush=True)
    print(f"worst ratio tapmap / LKH-3: {worst:.4f}")


def main():
    ensure_venv()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sides", default="1000,4000")
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--gamma", type=float, default=1.0)
    parser.add_argument("--lkh-runs", type=int, default=10)
    parser.add_argument("--lkh-runs-large", type=int, default=3,
                        help=f"LKH-3 runs on instances over {LARGE_STOPS} stops")
    parser.add_argument("--tapmap", default=str(ROOT / "target" / "release" / "tapmap"))
    parser.add_argument("--tour-only", action="store_true")
    parser.add_argument("--taps-only", action="store_true")
    args = parser.parse_args()
    if not Path(args.tapmap).exists():
        raise SystemExit(f"{args.tapmap} not found: cargo build --release first")
    if not args.tour_only:
        sides = [int(s) for s in args.sides.split(",") if s.strip()]
        taps_speed(args.tapmap, sides, args.pairs, args.gamma)
    if not args.taps_only:
        tour_quality(args.tapmap, args.lkh_runs, args.lkh_runs_large)


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Makes a world from a real map_server map: its walls painted with materials by region.

Standard library only. Free cells (by the YAML's thresholds) stay free; occupied cells become
the material of the region they lie in (square tiles `--tile` metres wide, each a material
drawn from the palette with `--seed`); unknown cells become black ("other", the building's
outside and what the map never saw). The robot starts at the free cell of the largest free
region farthest from any obstacle.

    python3 worlds/from_map.py ../shared/maps/tb3_world_gmapping.yaml --out /tmp/tb3
    tapmap mission --world /tmp/tb3.yaml

Binary PGM (P5) and 8-bit PNG maps are read (grey, or RGB averaged as map_server does).
"""
import argparse
import math
import os
import random
import struct
import sys
import zlib
from collections import deque

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from make_worlds import PALETTE  # noqa: E402  (the shipped worlds' palette, one place)

MATERIALS = {name: rgb for name, rgb in PALETTE.items() if name not in ("free", "other")}
FREE, OTHER = PALETTE["free"], PALETTE["other"]


def read_yaml(path):
    """The few flat keys of a map_server YAML (no YAML library in the standard library)."""
    meta = {}
    with open(path) as f:
        for line in f:
            line = line.split("#", 1)[0].strip()
            if ":" not in line:
                continue
            key, value = (part.strip() for part in line.split(":", 1))
            meta[key] = value
    origin = [float(v) for v in meta["origin"].strip("[]").split(",")]
    return {
        "image": meta["image"],
        "resolution": float(meta["resolution"]),
        "origin": origin,
        "negate": meta.get("negate", "0") in ("1", "true"),
        "occupied_thresh": float(meta.get("occupied_thresh", 0.65)),
        "free_thresh": float(meta.get("free_thresh", 0.196)),
    }


def read_pgm(path):
    data = open(path, "rb").read()
    fields, pos = [], 0
    while len(fields) < 4:
        while data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            while data[pos:pos + 1] not in (b"\n", b""):
                pos += 1
            continue
        start = pos
        while not data[pos:pos + 1].isspace():
            pos += 1
        fields.append(data[start:pos])
    if fields[0] != b"P5":
        raise SystemExit(f"{path}: only binary PGM (P5) is read")
    width, height, maxval = int(fields[1]), int(fields[2]), int(fields[3])
    if maxval > 255:
        raise SystemExit(f"{path}: 16-bit PGM is not read")
    pixels = data[pos + 1:pos + 1 + width * height]
    return width, height, [pixels[r * width:(r + 1) * width] for r in range(height)]


def read_png(path):
    """An 8-bit, non-interlaced grey, grey+alpha, RGB or RGBA PNG as rows of grey values."""
    data = open(path, "rb").read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise SystemExit(f"{path}: not a PNG")
    pos, idat, header = 8, b"", None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + length]
        pos += 12 + length
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
    width, height, depth, colour, _, _, interlace = header
    channels = {0: 1, 4: 2, 2: 3, 6: 4}.get(colour)
    if depth != 8 or channels is None or interlace:
        raise SystemExit(f"{path}: only 8-bit non-interlaced grey/RGB(A) PNG is read")
    raw, stride = zlib.decompress(idat), width * channels
    rows, previous = [], bytearray(stride)
    for r in range(height):
        start = r * (stride + 1)
        kind, line = raw[start], bytearray(raw[start + 1:start + 1 + stride])
        for i in range(stride):
            left = line[i - channels] if i >= channels else 0
            up = previous[i]
            up_left = previous[i - channels] if i >= channels else 0
            if kind == 1:
                line[i] = (line[i] + left) & 0xFF
            elif kind == 2:
                line[i] = (line[i] + up) & 0xFF
            elif kind == 3:
                line[i] = (line[i] + (left + up) // 2) & 0xFF
            elif kind == 4:
                p = left + up - up_left
                pa, pb, pc = abs(p - left), abs(p - up), abs(p - up_left)
                predictor = left if pa <= pb and pa <= pc else up if pb <= pc else up_left
                line[i] = (line[i] + predictor) & 0xFF
        previous = line
        colour_channels = 1 if channels <= 2 else 3
        rows.append(bytes(
            sum(line[c * channels:c * channels + colour_channels]) // colour_channels
            for c in range(width)
        ))
    return width, height, rows


def write_png(path, rows):
    height, width = len(rows), len(rows[0])
    raw = b"".join(b"\x00" + bytes(c for px in row for c in px) for row in rows)

    def chunk(kind, body):
        crc = zlib.crc32(kind + body) & 0xFFFFFFFF
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", crc)

    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n")
        f.write(chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)))
        f.write(chunk(b"IDAT", zlib.compress(raw, 9)))
        f.write(chunk(b"IEND", b""))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("map", help="a map_server YAML")
    parser.add_argument("--out", required=True, help="output path without extension")
    parser.add_argument("--tile", type=float, default=4.0, help="region size, metres")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()

    meta = read_yaml(args.map)
    image = os.path.join(os.path.dirname(os.path.abspath(args.map)), meta["image"])
    if image.lower().endswith(".png"):
        width, height, rows = read_png(image)
    else:
        width, height, rows = read_pgm(image)
    res = meta["resolution"]
    # Classes by map_server's rule; rows[0] is the top of the picture.
    cls = []
    for row in rows:
        out = []
        for value in row:
            p = value / 255.0 if meta["negate"] else (255 - value) / 255.0
            out.append(2 if p > meta["occupied_thresh"] else 0 if p < meta["free_thresh"] else 1)
        cls.append(out)

    rng = random.Random(args.seed)
    names = sorted(MATERIALS)
    tiles = {}
    tile_cells = max(1, round(args.tile / res))
    picture = []
    for r in range(height):
        line = []
        for c in range(width):
            k = cls[r][c]
            if k == 0:
                line.append(FREE)
            elif k == 1:
                line.append(OTHER)
            else:
                tile = (c // tile_cells, (height - 1 - r) // tile_cells)
                if tile not in tiles:
                    tiles[tile] = rng.choice(names)
                line.append(MATERIALS[tiles[tile]])
        picture.append(line)

    # Clearance (chamfer, cells) from anything not free and from the picture's edge, then the
    # largest free region.
    dist = [
        [0 if cls[r][c] != 0 else min(r + 1, c + 1, height - r, width - c) for c in range(width)]
        for r in range(height)
    ]
    for r in range(height):
        for c in range(width):
            d = dist[r][c]
            if c > 0:
                d = min(d, dist[r][c - 1] + 1)
            if r > 0:
                d = min(d, dist[r - 1][c] + 1)
            dist[r][c] = d
    for r in range(height - 1, -1, -1):
        for c in range(width - 1, -1, -1):
            d = dist[r][c]
            if c + 1 < width:
                d = min(d, dist[r][c + 1] + 1)
            if r + 1 < height:
                d = min(d, dist[r + 1][c] + 1)
            dist[r][c] = d
    label = [[-1] * width for _ in range(height)]
    best = None  # (region size, clearance, row, column)
    regions = 0
    for r0 in range(height):
        for c0 in range(width):
            if cls[r0][c0] != 0 or label[r0][c0] >= 0:
                continue
            queue, cells = deque([(r0, c0)]), []
            label[r0][c0] = regions
            while queue:
                r, c = queue.popleft()
                cells.append((r, c))
                for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                    nr, nc = r + dr, c + dc
                    if 0 <= nr < height and 0 <= nc < width and cls[nr][nc] == 0 and label[nr][nc] < 0:
                        label[nr][nc] = regions
                        queue.append((nr, nc))
            regions += 1
            r, c = max(cells, key=lambda rc: dist[rc[0]][rc[1]])
            candidate = (len(cells), dist[r][c], r, c)
            if best is None or candidate > best:
                best = candidate
    if best is None:
        raise SystemExit(f"{args.map}: no free cell")
    _, _, r, c = best
    start_x = meta["origin"][0] + (c + 0.5) * res
    start_y = meta["origin"][1] + (height - 1 - r + 0.5) * res

    write_png(args.out + ".png", picture)
    name = os.path.basename(args.out)
    used = sorted(set(tiles.values()))
    with open(args.out + ".yaml", "w") as f:
        f.write(
            f"# Made by worlds/from_map.py from {os.path.basename(args.map)} "
            f"(tiles of {args.tile} m, seed {args.seed})\n"
            f"image: {name}.png\nresolution: {res}\n"
            f"origin: [{meta['origin'][0]}, {meta['origin'][1]}, 0.0]\n"
            f"start: [{start_x:.3f}, {start_y:.3f}, 0.0]\n"
            f"description: \"{os.path.basename(args.map)} with walls of {', '.join(used)}\"\n"
        )
    print(f"{args.out}.yaml: {width} x {height} cells, start ({start_x:.2f}, {start_y:.2f}), "
          f"materials {', '.join(used)}")


if __name__ == "__main__":
    main()

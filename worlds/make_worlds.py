#!/usr/bin/env python3
"""Draws tapmap's shipped worlds: worlds/<name>.png + worlds/<name>.yaml.

Standard library only. Each world is a list of shapes in metres (the map frame: x right, y up,
origin at the picture's lower-left corner) painted in the paper's material palette; the YAML
names the picture, its resolution, where the robot starts, and per-object sizes (which change
the simulated sound). Edit a world here, or draw one in any image editor: see worlds/README.md.

    python3 worlds/make_worlds.py
"""
import math
import os
import struct
import zlib

RES = 0.05
PALETTE = {
    "free": (255, 255, 255),
    "other": (0, 0, 0),
    "metal": (135, 206, 235),
    "plastic": (0, 166, 81),
    "concrete": (237, 28, 36),
    "glass": (128, 0, 128),
    "cardboard": (0, 0, 255),
    "wall": (255, 215, 0),
    "wood": (150, 90, 40),
}
T = 0.15  # wall thickness


class World:
    def __init__(self, name, width_m, height_m, start, description):
        self.name, self.start, self.description = name, start, description
        self.w = round(width_m / RES)
        self.h = round(height_m / RES)
        self.px = [[PALETTE["free"]] * self.w for _ in range(self.h)]
        self.objects = []

    def rect(self, x0, y0, x1, y1, material, name=None, size=None):
        c = PALETTE[material]
        for row in range(round(y0 / RES), round(y1 / RES)):
            for col in range(round(x0 / RES), round(x1 / RES)):
                if 0 <= row < self.h and 0 <= col < self.w:
                    self.px[self.h - 1 - row][col] = c
        if name:
            self.objects.append((name, (x0, y0, x1, y1), size or 1.0))

    def disc(self, cx, cy, r, material, name=None, size=None):
        c = PALETTE[material]
        for row in range(round((cy - r) / RES) - 1, round((cy + r) / RES) + 1):
            for col in range(round((cx - r) / RES) - 1, round((cx + r) / RES) + 1):
                x, y = (col + 0.5) * RES, (row + 0.5) * RES
                if math.hypot(x - cx, y - cy) <= r and 0 <= row < self.h and 0 <= col < self.w:
                    self.px[self.h - 1 - row][col] = c
        if name:
            self.objects.append((name, (cx - r, cy - r, cx + r, cy + r), size or 1.0))

    def room(self, x0, y0, x1, y1, material):
        """Walls of `material` around the interior [x0, x1] x [y0, y1]."""
        self.rect(x0 - T, y0 - T, x1 + T, y0, material)
        self.rect(x0 - T, y1, x1 + T, y1 + T, material)
        self.rect(x0 - T, y0, x0, y1, material)
        self.rect(x1, y0, x1 + T, y1, material)

    def save(self, folder):
        raw = b"".join(b"\x00" + bytes(v for p in row for v in p) for row in self.px)

        def chunk(kind, data):
            body = kind + data
            return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)

        png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", self.w, self.h, 8, 2, 0, 0, 0))
               + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))
        with open(os.path.join(folder, self.name + ".png"), "wb") as f:
            f.write(png)
        lines = [
            f"# {self.description}",
            "# Drawn by worlds/make_worlds.py; colours are the paper's palette (see worlds/README.md).",
            f"image: {self.name}.png",
            f"resolution: {RES}",
            "origin: [0.0, 0.0, 0.0]",
            f"start: [{self.start[0]}, {self.start[1]}, {self.start[2]}]",
            f"description: \"{self.description}\"",
        ]
        if self.objects:
            lines.append("objects:")
            for name, (x0, y0, x1, y1), size in self.objects:
                lines.append(f"  - {{name: {name}, box: [{x0:.2f}, {y0:.2f}, {x1:.2f}, {y1:.2f}], size: {size}}}")
        with open(os.path.join(folder, self.name + ".yaml"), "w") as f:
            f.write("\n".join(lines) + "\n")


def hallway():
    """After the paper's first experiment (Section VI-A, Fig. 6a-b): an isolated hallway with
    doors, two of them flush with the wall, metal cabinets, a cylinder, a wooden frame, a
    concrete wall along the bottom, and a cardboard box the robot cannot reach (next to a
    cabinet)."""
    w = World("hallway", 21.0, 4.6, (1.5, 2.2, 0.0),
              "Indoor hallway after the paper's Section VI-A: doors (two flush with the wall), "
              "metal cabinets, a cylinder, a wooden frame, a concrete wall, an unreachable box")
    x0, y0, x1, y1 = 0.5, 0.5, 20.5, 4.0
    # Top: hardboard wall; bottom and the far end: concrete; the near end: hardboard.
    w.rect(x0 - T, y1, x1 + T, y1 + T, "wall")
    w.rect(x0 - T, y0 - T, x1 + T, y0, "concrete")
    w.rect(x0 - T, y0, x0, y1, "wall")
    w.rect(x1, y0, x1 + T, y1, "concrete")
    # Doors flush with the walls.
    w.rect(3.0, y1, 4.0, y1 + T, "wood", "door-flush-1", 1.4)
    w.rect(11.0, y1, 12.0, y1 + T, "wood", "door-flush-2", 1.4)
    w.rect(15.0, y0 - T, 16.0, y0, "metal", "door-metal", 1.35)
    # A recessed door: an alcove in the top wall with a wooden door at its back.
    w.rect(7.0, y1, 8.2, y1 + T, "free")
    w.rect(7.0 - T, y1, 7.0, 4.55, "wall")
    w.rect(8.2, y1, 8.2 + T, 4.55, "wall")
    w.rect(7.0, 4.4, 8.2, 4.55, "wood", "door-recessed", 1.4)
    # A metal cabinet on the bottom wall, a pillar, and the cardboard box wedged between them.
    w.rect(5.5, y0, 6.5, 1.5, "metal", "cabinet-1", 1.2)
    w.rect(6.5, y0, 6.75, 0.75, "cardboard", "box-unreachable", 0.75)
    w.rect(6.75, y0, 7.05, 1.5, "concrete")
    # A metal gas cylinder in the hallway, a wooden frame and a second cabinet on the top wall.
    w.disc(9.5, 3.1, 0.18, "metal", "cylinder", 0.7)
    w.rect(14.0, 3.8, 15.5, y1, "wood", "frame", 1.0)
    w.rect(17.0, 3.45, 18.0, y1, "metal", "cabinet-2", 1.2)
    return w


def gateway():
    """After the paper's second experiment (Section VI-B): the dark gateway of a building with
    metal doors, plastic trash bins, wooden cabinets, a cardboard box and concrete walls."""
    w = World("gateway", 12.0, 9.6, (2.0, 1.6, 0.0),
              "Building gateway after the paper's Section VI-B: metal doors, plastic trash bins, "
              "wooden cabinets, a cardboard box, concrete walls")
    x0, y0, x1, y1 = 0.5, 0.5, 11.5, 9.0
    w.room(x0, y0, x1, y1, "concrete")
    # The inner wall between the gateway and the lobby, with a wide opening.
    w.rect(x0, 5.0, 4.5, 5.0 + T, "concrete")
    w.rect(7.5, 5.0, x1, 5.0 + T, "concrete")
    # Metal doors flush with the walls.
    w.rect(5.0, y1, 7.0, y1 + T, "metal", "doors-main", 1.4)
    w.rect(x1, 2.5, x1 + T, 3.7, "metal", "door-side", 1.4)
    w.rect(x0 - T, 6.5, x0, 7.5, "metal", "door-lobby", 1.4)
    # Plastic trash bins.
    w.disc(2.0, 8.4, 0.3, "plastic", "bin-1", 0.9)
    w.disc(10.0, 1.2, 0.3, "plastic", "bin-2", 0.9)
    # Wooden cabinets.
    w.rect(x0, 2.0, 1.1, 3.6, "wood", "cabinet-1", 1.3)
    w.rect(6.0, y0, 7.6, 1.0, "wood", "cabinet-2", 1.3)
    # A cardboard box in the lobby.
    w.rect(8.5, 6.6, 9.1, 7.2, "cardboard", "box", 1.0)
    return w


def office():
    """Two rooms off a corridor: a glass partition, wooden desks, a metal filing cabinet, a
    plastic chair and cardboard boxes, hardboard walls and wooden doors."""
    w = World("office", 14.0, 9.0, (2.0, 1.4, 0.0),
              "Two offices off a corridor: glass partition, desks, filing cabinet, chair, boxes")
    x0, y0, x1, y1 = 0.5, 0.5, 13.5, 8.5
    w.room(x0, y0, x1, y1, "wall")
    # The corridor's north wall, with a doorway into each office, and the wall between them.
    w.rect(x0, 2.5, 2.5, 2.5 + T, "wall")
    w.rect(3.6, 2.5, 8.5, 2.5 + T, "wall")
    w.rect(9.6, 2.5, x1, 2.5 + T, "wall")
    w.rect(7.0, 2.5, 7.0 + T, 5.0, "wall")
    w.rect(7.0, 5.0, 7.0 + T, y1, "glass", "partition", 1.35)
    # A wooden door flush in the corridor's south wall, and one at its east end.
    w.rect(5.0, y0 - T, 6.0, y0, "wood", "door-south", 1.4)
    w.rect(x1, 1.0, x1 + T, 2.0, "wood", "door-east", 1.4)
    # West office: a desk and a filing cabinet; east office: a desk, a chair and boxes.
    w.rect(2.0, 6.5, 4.0, 7.3, "wood", "desk-1", 1.2)
    w.rect(0.5, 4.0, 1.0, 5.0, "metal", "filing-cabinet", 1.1)
    w.rect(10.0, 6.8, 12.0, 7.6, "wood", "desk-2", 1.2)
    w.disc(9.0, 4.5, 0.25, "plastic", "chair", 0.8)
    w.rect(12.6, 3.0, 13.5, 3.6, "cardboard", "box-1", 0.9)
    w.rect(12.9, 3.6, 13.5, 4.1, "cardboard", "box-2", 0.7)
    return w


def warehouse():
    """An open store room: rows of metal shelving, wooden pallets, cardboard stacks, plastic
    crates, concrete pillars, a glass window, and a box behind the shelves out of reach."""
    w = World("warehouse", 16.0, 12.0, (1.5, 1.5, 0.0),
              "Store room: metal shelving rows, pallets, cardboard stacks, crates, pillars")
    x0, y0, x1, y1 = 0.5, 0.5, 15.5, 11.5
    w.room(x0, y0, x1, y1, "concrete")
    w.rect(6.0, y1, 9.0, y1 + T, "glass", "window", 1.4)
    for i, y in enumerate([3.5, 6.0, 8.5]):
        w.rect(3.0, y, 12.0, y + 0.5, "metal", f"shelf-{i + 1}", 1.35)
    # A box in the gap between shelf 3 and the wall: too narrow to stand in.
    w.rect(12.0, 8.5, 12.3, 9.0, "cardboard", "box-hidden", 0.75)
    w.rect(12.3, 8.2, 12.6, 9.3, "concrete")
    w.rect(13.3, 1.5, 14.5, 2.7, "wood", "pallet-1", 1.1)
    w.rect(1.0, 9.5, 2.2, 10.7, "wood", "pallet-2", 1.1)
    w.rect(13.5, 9.8, 14.4, 10.7, "cardboard", "stack", 1.3)
    w.rect(7.0, 1.0, 7.6, 1.6, "plastic", "crate-1", 0.8)
    w.rect(1.0, 5.0, 1.6, 5.6, "plastic", "crate-2", 0.8)
    w.rect(14.0, 5.5, 14.4, 5.9, "concrete")
    return w


def small():
    """A 5 m x 2.5 m room for quick end-to-end tests: hardboard walls, a metal cabinet, a
    wooden door flush with the wall."""
    w = World("small", 6.0, 3.5, (1.2, 1.5, 0.0),
              "Test room: hardboard walls, a metal cabinet, a flush wooden door")
    x0, y0, x1, y1 = 0.5, 0.5, 5.5, 3.0
    w.room(x0, y0, x1, y1, "wall")
    w.rect(2.2, 2.3, 3.4, y1, "metal", "cabinet", 1.2)
    w.rect(3.5, y0 - T, 4.7, y0, "wood", "door", 1.4)
    return w


def campus(cols=15, blocks=5, seed=1):
    """A large floor for scaling runs, not shipped: `blocks` double-loaded corridors, each with
    `cols` rooms above and below, joined by corridors at both ends and in the middle. Every room
    has a doorway (1.6 m) onto its corridor, walls of a material drawn per room, and one to three pieces
    of furniture drawn from the palette. `--campus COLS BLOCKS --seed S --out DIR` draws one."""
    import random

    rng = random.Random(seed)
    room_w, room_h, corridor, door = 5.0, 4.0, 2.2, 1.6
    block_h = 2 * room_h + corridor
    x0, y0 = 0.5, 0.5
    side = 2.4  # the corridors at both ends
    x1 = x0 + 2 * side + cols * room_w
    y1 = y0 + blocks * block_h
    w = World(f"campus-{cols}x{blocks}-s{seed}", x1 + 0.5, y1 + 0.5, (x0 + side / 2, y0 + room_h + corridor / 2, 0.0),
              f"Scaling floor: {blocks} corridors of {2 * cols} rooms, furniture drawn with seed {seed}")
    w.room(x0, y0, x1, y1, "concrete")
    walls = ["wall", "wall", "concrete", "wood", "glass"]
    furniture = ["metal", "wood", "plastic", "cardboard", "metal", "wood"]
    middle = cols // 2
    for b in range(blocks):
        by = y0 + b * block_h
        cy0, cy1 = by + room_h, by + room_h + corridor
        for row, (ry0, ry1, door_y) in enumerate([(by, cy0, cy0), (cy1, by + block_h, cy1)]):
            for c in range(cols):
                if c == middle:
                    continue  # the middle corridor runs through this column
                rx0 = x0 + side + c * room_w
                rx1 = rx0 + room_w
                material = rng.choice(walls)
                # Side walls (shared with the neighbour: drawn once per room, west side).
                w.rect(rx0 - T / 2, ry0, rx0 + T / 2, ry1, material)
                w.rect(rx1 - T / 2, ry0, rx1 + T / 2, ry1, rng.choice(walls))
                # The wall onto the corridor, with a doorway at a drawn place.
                dx = rng.uniform(rx0 + 0.5, rx1 - 0.5 - door)
                wy0 = door_y - T / 2
                w.rect(rx0, wy0, dx, wy0 + T, material)
                w.rect(dx + door, wy0, rx1, wy0 + T, material)
                # The back wall between this row and the next block's (blocks share it).
                back = ry0 if row == 0 else ry1
                w.rect(rx0, back - T / 2, rx1, back + T / 2, material)
                for k in range(rng.randint(1, 3)):
                    name = f"b{b}r{row}c{c}-{k}"
                    mat = rng.choice(furniture)
                    fw, fh = rng.uniform(0.4, 1.4), rng.uniform(0.4, 0.9)
                    far = ry0 + 0.2 if row == 0 else ry1 - 0.2 - fh
                    fx = rng.uniform(rx0 + 0.3, rx1 - 0.3 - fw)
                    if rng.random() < 0.3:
                        w.disc(fx + fw / 2, far + fh / 2, min(fw, fh) / 2, mat, name, round(rng.uniform(0.7, 1.3), 2))
                    else:
                        w.rect(fx, far, fx + fw, far + fh, mat, name, round(rng.uniform(0.7, 1.3), 2))
    return w


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--campus", nargs=2, type=int, metavar=("COLS", "BLOCKS"),
                        help="draw only a scaling floor of BLOCKS corridors with 2 x COLS rooms each")
    parser.add_argument("--seed", type=int, default=1, help="the campus's furniture and materials")
    parser.add_argument("--out", help="the campus's folder (default: worlds/)")
    options = parser.parse_args()
    if options.campus:
        world = campus(options.campus[0], options.campus[1], options.seed)
        os.makedirs(options.out or ".", exist_ok=True)
        world.save(options.out or os.path.dirname(os.path.abspath(__file__)))
        print(f"{world.name}: {world.w} x {world.h} px, {len(world.objects)} objects")
        raise SystemExit(0)
    folder = os.path.dirname(os.path.abspath(__file__))
    for make in (hallway, gateway, office, warehouse, small):
        world = make()
        world.save(folder)
        print(f"{world.name}: {world.w} x {world.h} px")

"""The world the ROS stand-ins (`ros1_standin.py`, `ros2_standin.py`) drive a robot in: a
map_server map (or a synthetic one), planar pose arithmetic, a ray-cast LiDAR and a straight-line
drive. Standard library and PyYAML only, so both Debian's python3 (rospy) and the ROS 2 venv
import it."""

import math
import random

OCCUPIED = 65  # cells at or above this are obstacles (costmap's lethal threshold)


def compose(a, b):
    """a * b for planar poses (x, y, yaw)."""
    ax, ay, ayaw = a
    bx, by, byaw = b
    c, s = math.cos(ayaw), math.sin(ayaw)
    return (ax + c * bx - s * by, ay + s * bx + c * by, ayaw + byaw)


def inverse(a):
    x, y, yaw = a
    c, s = math.cos(yaw), math.sin(yaw)
    return (-(c * x + s * y), s * x - c * y, -yaw)


def read_pgm(path):
    with open(path, "rb") as f:
        data = f.read()
    fields, i = [], 0
    while len(fields) < 4:
        while data[i : i + 1].isspace():
            i += 1
        if data[i : i + 1] == b"#":
            while data[i : i + 1] not in (b"\n", b""):
                i += 1
            continue
        j = i
        while not data[j : j + 1].isspace():
            j += 1
        fields.append(data[i:j])
        i = j
    if fields[0] != b"P5" or int(fields[3]) > 255:
        raise ValueError("%s: only 8-bit binary PGM (P5) maps are read" % path)
    width, height = int(fields[1]), int(fields[2])
    pixels = data[i + 1 : i + 1 + width * height]
    if len(pixels) != width * height:
        raise ValueError("%s: truncated" % path)
    return width, height, pixels


def load_map_server_yaml(path):
    import os

    import yaml

    with open(path) as f:
        meta = yaml.safe_load(f)
    image = os.path.join(os.path.dirname(path), meta["image"])
    width, height, pixels = read_pgm(image)
    negate = int(meta.get("negate", 0))
    occupied, free = float(meta["occupied_thresh"]), float(meta["free_thresh"])
    cells = bytearray(width * height)
    lookup = []
    for value in range(256):
        p = value / 255.0 if negate else (255 - value) / 255.0
        lookup.append(100 if p > occupied else (0 if p < free else 0xFF))
    for row in range(height):
        # The image's top row is the map's last row.
        source = pixels[(height - 1 - row) * width : (height - row) * width]
        cells[row * width : (row + 1) * width] = bytes(lookup[v] for v in source)
    origin = [float(v) for v in meta["origin"]]
    return width, height, float(meta["resolution"]), origin, bytes(cells)


def synthetic_map(width, height, resolution, seed):
    """Unknown everywhere (as a fresh GMapping map), a free room in the middle with walls, and
    seeded noise so that a single shifted or lost cell shows."""
    rng = random.Random(seed)
    cells = bytearray(b"\xff" * (width * height))
    x0, x1 = width // 2 - min(200, width // 3), width // 2 + min(200, width // 3)
    y0, y1 = height // 2 - min(200, height // 3), height // 2 + min(200, height // 3)
    for row in range(y0, y1):
        line = bytearray(rng.choice((0, 0, 0, 0, 1, 2, 3)) for _ in range(x1 - x0))
        if row in (y0, y1 - 1):
            line = bytearray(b"\x64" * (x1 - x0))
        line[0] = line[-1] = 100
        cells[row * width + x0 : row * width + x1] = line
    origin = [-width * resolution / 2.0, -height * resolution / 2.0, 0.0]
    return width, height, resolution, origin, bytes(cells)



class World:
    """A map's cells and what a robot on it sees."""

    def __init__(self, width, height, resolution, origin, cells):
        self.width, self.height, self.resolution = width, height, resolution
        self.origin, self.cells = origin, cells

    def cell(self, x, y):
        """The occupancy at map point (x, y), or None outside the map."""
        ox, oy, oyaw = self.origin
        c, s = math.cos(-oyaw), math.sin(-oyaw)
        dx, dy = x - ox, y - oy
        col = int(math.floor((c * dx - s * dy) / self.resolution))
        row = int(math.floor((s * dx + c * dy) / self.resolution))
        if not (0 <= col < self.width and 0 <= row < self.height):
            return None
        value = self.cells[row * self.width + col]
        return value - 256 if value > 127 else value

    def ray_cast(self, map_from_laser, beams=360, range_max=8.0):
        """Ranges of a full sweep from angle -pi in the laser's frame (inf: no return)."""
        lx, ly, lyaw = map_from_laser
        step = self.resolution / 2.0
        ranges = []
        for i in range(beams):
            angle = lyaw - math.pi + i * 2.0 * math.pi / beams
            c, s = math.cos(angle), math.sin(angle)
            r, hit = 0.0, float("inf")
            while r < range_max:
                value = self.cell(lx + c * r, ly + s * r)
                if value is None:
                    break
                if value >= OCCUPIED:
                    hit = r
                    break
                r += step
            ranges.append(hit)
        return ranges

    def refuse_goal(self, x, y):
        """Why a goal at (x, y) cannot be reached, or None."""
        value = self.cell(x, y)
        if value is None:
            return "goal (%.2f, %.2f) is outside the map" % (x, y)
        if value >= OCCUPIED:
            return "goal (%.2f, %.2f) is inside an obstacle" % (x, y)
        return None


def drive_step(pose, target, distance):
    """The pose after driving `distance` straight towards `target` (x, y, yaw), and whether it
    arrived (then it takes the target's heading)."""
    x, y, _ = pose
    tx, ty, tyaw = target
    dx, dy = tx - x, ty - y
    if math.hypot(dx, dy) <= distance:
        return (tx, ty, tyaw), True
    heading = math.atan2(dy, dx)
    return (x + distance * math.cos(heading), y + distance * math.sin(heading), heading), False

#!/usr/bin/python3
"""A rospy node standing in for GMapping and move_base (neither is packaged for Debian).

It does what they do on the wire, with Debian's real rospy and actionlib:
  * /map (nav_msgs/OccupancyGrid, latched), from a map_server YAML + PGM the way map_server
    reads it (trinary), or a synthetic map of any size (GMapping's default is 4000 x 4000);
    optionally published again every --map-every seconds, as GMapping does;
  * /tf: map -> odom (a fixed, non-trivial correction) and odom -> base_link (odometry) at
    20 Hz; /tf_static: base_link -> base_laser;
  * /scan (sensor_msgs/LaserScan in base_laser), ray cast on the map;
  * move_base: an actionlib.SimpleActionServer for MoveBaseAction that drives the robot in a
    straight line to the goal at --speed m/s, aborts goals outside the map or inside an
    obstacle, and honours preemption (cancel, or a newer goal).

It prints READY on stdout once everything is advertised. --dump PATH writes the published map's
cells (int8 bytes, row-major) to PATH and its metadata to PATH.json.

Run with Debian's /usr/bin/python3 (rospy imports only there) and ROS_MASTER_URI, ROS_IP set.
"""

import argparse
import json
import math
import random
import sys
import threading

import actionlib
import rospy
from geometry_msgs.msg import Quaternion, TransformStamped
from move_base_msgs.msg import MoveBaseAction, MoveBaseFeedback
from nav_msgs.msg import OccupancyGrid
from sensor_msgs.msg import LaserScan
from tf2_msgs.msg import TFMessage

OCCUPIED = 65  # cells at or above this are obstacles (costmap's lethal threshold)


def quaternion(yaw):
    return Quaternion(0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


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


class StandIn:
    def __init__(self, args):
        if args.map_yaml:
            w, h, res, origin, cells = load_map_server_yaml(args.map_yaml)
        else:
            w, h, res, origin, cells = synthetic_map(args.width, args.height, args.resolution, args.seed)
        self.width, self.height, self.resolution, self.origin, self.cells = w, h, res, origin, cells
        self.speed = args.speed
        self.lock = threading.Lock()
        # The map -> odom correction (what GMapping publishes) and odometry.
        self.map_from_odom = tuple(args.map_from_odom)
        self.map_from_base = tuple(args.start)
        self.base_from_laser = (0.12, 0.0, 0.0)
        if args.dump:
            with open(args.dump, "wb") as f:
                f.write(cells)
            with open(args.dump + ".json", "w") as f:
                json.dump({"width": w, "height": h, "resolution": res, "origin": origin}, f)

        self.map_pub = rospy.Publisher("/map", OccupancyGrid, queue_size=1, latch=True)
        self.tf_pub = rospy.Publisher("/tf", TFMessage, queue_size=100)
        self.tf_static_pub = rospy.Publisher("/tf_static", TFMessage, queue_size=10, latch=True)
        self.scan_pub = rospy.Publisher("/scan", LaserScan, queue_size=2)
        self.server = actionlib.SimpleActionServer(
            "move_base", MoveBaseAction, execute_cb=self.execute, auto_start=False
        )
        self.map_msg = self.make_map()

    def make_map(self):
        msg = OccupancyGrid()
        msg.header.frame_id = "map"
        msg.info.resolution = self.resolution
        msg.info.width, msg.info.height = self.width, self.height
        msg.info.origin.position.x, msg.info.origin.position.y = self.origin[0], self.origin[1]
        msg.info.origin.orientation = quaternion(self.origin[2])
        # int8[] takes a sequence of ints; a memoryview of signed bytes is one without copying
        # 16 million Python ints.
        msg.data = memoryview(self.cells).cast("b")
        return msg

    def publish_map(self):
        now = rospy.Time.now()
        self.map_msg.header.stamp = now
        self.map_msg.info.map_load_time = now
        self.map_pub.publish(self.map_msg)

    def transform(self, parent, child, pose, stamp):
        t = TransformStamped()
        t.header.stamp = stamp
        t.header.frame_id = parent
        t.child_frame_id = child
        t.transform.translation.x, t.transform.translation.y = pose[0], pose[1]
        t.transform.rotation = quaternion(pose[2])
        return t

    def publish_tf(self):
        with self.lock:
            map_from_base = self.map_from_base
        odom_from_base = compose(inverse(self.map_from_odom), map_from_base)
        stamp = rospy.Time.now()
        self.tf_pub.publish(
            TFMessage(
                [
                    self.transform("map", "odom", self.map_from_odom, stamp),
                    self.transform("odom", "base_link", odom_from_base, stamp),
                ]
            )
        )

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

    def publish_scan(self, beams=360, range_max=8.0):
        with self.lock:
            map_from_base = self.map_from_base
        lx, ly, lyaw = compose(map_from_base, self.base_from_laser)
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
        scan = LaserScan()
        scan.header.stamp = rospy.Time.now()
        scan.header.frame_id = "base_laser"
        scan.angle_min, scan.angle_max = -math.pi, math.pi - 2.0 * math.pi / beams
        scan.angle_increment = 2.0 * math.pi / beams
        scan.range_min, scan.range_max = 0.05, range_max
        scan.ranges = ranges
        self.scan_pub.publish(scan)

    def execute(self, goal):
        target = goal.target_pose.pose
        tx, ty = target.position.x, target.position.y
        q = target.orientation
        tyaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
        value = self.cell(tx, ty)
        if value is None:
            self.server.set_aborted(text="goal (%.2f, %.2f) is outside the map" % (tx, ty))
            return
        if value >= OCCUPIED:
            self.server.set_aborted(text="goal (%.2f, %.2f) is inside an obstacle" % (tx, ty))
            return
        rate = rospy.Rate(50)
        dt = 1.0 / 50.0
        while not rospy.is_shutdown():
            if self.server.is_preempt_requested():
                self.server.set_preempted(text="preempted")
                return
            with self.lock:
                x, y, yaw = self.map_from_base
                dx, dy = tx - x, ty - y
                distance = math.hypot(dx, dy)
                if distance <= self.speed * dt:
                    self.map_from_base = (tx, ty, tyaw)
                    break
                heading = math.atan2(dy, dx)
                self.map_from_base = (
                    x + self.speed * dt * math.cos(heading),
                    y + self.speed * dt * math.sin(heading),
                    heading,
                )
            feedback = MoveBaseFeedback()
            feedback.base_position.header.frame_id = "map"
            feedback.base_position.pose.position.x = self.map_from_base[0]
            feedback.base_position.pose.position.y = self.map_from_base[1]
            self.server.publish_feedback(feedback)
            rate.sleep()
        # Let a tf with the final pose out before the result, as the real robot's tf keeps
        # streaming while move_base reports.
        self.publish_tf()
        self.server.set_succeeded(text="reached")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--map-yaml", help="a map_server YAML (with a P5 PGM)")
    parser.add_argument("--width", type=int, default=400)
    parser.add_argument("--height", type=int, default=300)
    parser.add_argument("--resolution", type=float, default=0.05)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--start", type=float, nargs=3, default=[0.5, -0.25, 0.3], metavar=("X", "Y", "YAW"))
    parser.add_argument("--map-from-odom", type=float, nargs=3, default=[0.4, -0.3, 0.1], metavar=("X", "Y", "YAW"))
    parser.add_argument("--speed", type=float, default=2.0, help="driving speed, m/s")
    parser.add_argument("--scan-hz", type=float, default=5.0, help="0: no /scan")
    parser.add_argument("--map-every", type=float, default=0.0, help="republish /map every S seconds (0: latched once)")
    parser.add_argument("--dump", help="write the published cells here")
    parser.add_argument(
        "--server-delay",
        type=float,
        default=0.0,
        help="start move_base's action server S seconds after READY (goals sent before are lost)",
    )
    args = parser.parse_args(rospy.myargv()[1:])

    rospy.init_node("gmapping_move_base_standin", disable_signals=True)
    node = StandIn(args)
    node.tf_static_pub.publish(
        TFMessage([node.transform("base_link", "base_laser", node.base_from_laser, rospy.Time.now())])
    )
    node.publish_map()
    node.publish_tf()
    if args.server_delay > 0:
        threading.Timer(args.server_delay, node.server.start).start()
    else:
        node.server.start()

    def every(period, work):
        def loop():
            rate = rospy.Rate(1.0 / period)
            while not rospy.is_shutdown():
                work()
                rate.sleep()

        threading.Thread(target=loop, daemon=True).start()

    every(0.05, node.publish_tf)
    if args.scan_hz > 0:
        every(1.0 / args.scan_hz, node.publish_scan)
    if args.map_every > 0:
        every(args.map_every, node.publish_map)
    print("READY", flush=True)
    try:
        # Until the test kills it, or its stdin closes (the test process died).
        sys.stdin.read()
    finally:
        rospy.signal_shutdown("stdin closed")


if __name__ == "__main__":
    main()

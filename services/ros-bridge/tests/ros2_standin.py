#!/usr/bin/env python3
"""A ROS 2 robot as rmw_zenoh puts it on Zenoh, standing in for slam_toolbox (or Nav2's
map_server) and the robot's tf and LiDAR drivers. It is built only on real pieces: rclpy's own
CDR serializer (`rclpy.serialization.serialize_message`, the ros-jazzy wheels from PyPI), the
`rosbags` serializer for tf2_msgs (which PyPI's wheels lack), the type hashes of the installed
message packages' type descriptions, and eclipse-zenoh's Python API (advanced publishers for
transient-local topics, liveliness tokens).

What a real robot does and this one does too:
- every node and endpoint is a liveliness token under @ros2_lv/<domain>/..., and every sample
  carries rmw_zenoh's 33-byte attachment (sequence number, timestamp, GID);
- `--mode slam`: `/map` is published (once a second) only while some node holds a subscription
  token for it, as slam_toolbox does through `get_subscription_count()`;
- `--mode map_server`: `/map` is published once at start, transient local, and never again, as
  Nav2's map_server does; a node that joins later gets it from the publisher's cache;
- `/tf` (map -> odom -> base_link) at 20 Hz, `/tf_static` (base_link -> laser, 0.2 m ahead,
  turned round) once, `/scan` (sensor data QoS, in the laser's frame) at 10 Hz.

It reads the graph as rmw_zenoh's graph cache does, with its own parser, and prints JSON lines:
{"ready": true}, {"node": {...}} for each node token it sees, {"endpoint": {...}} for each
endpoint, {"map_published": n}. On stdin, "bad" makes it publish one of each kind of bad
traffic (no attachment, a truncated attachment, malformed CDR, an unknown type hash, a map
whose cells do not match its size), then {"bad_sent": 5}; "quit" ends it.

Usage: ros2_standin.py --connect ENDPOINT [--domain N] [--mode slam|map_server] [--side N]
"""

import argparse
import array
import json
import math
import struct
import sys
import threading
import time
from pathlib import Path

import zenoh
import zenoh.ext
from nav_msgs.msg import OccupancyGrid
from rclpy.serialization import serialize_message
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import LaserScan

SHARE = Path(sys.prefix) / "share"
ROSBAGS = get_typestore(Stores.ROS2_JAZZY)


def type_hash(package, name):
    """The RIHS01 hash from the installed type description (rosidl's own output)."""
    path = SHARE / package / "msg" / f"{name}.json"
    if path.exists():
        return json.loads(path.read_text())["type_hashes"][0]["hash_string"]
    return ROSBAGS.hash_rihs01(f"{package}/msg/{name}")


def dds_name(package, name):
    return f"{package}::msg::dds_::{name}_"


def mangle(name):
    return name.replace("/", "%") if name else "%"


def demangle(name):
    return name.replace("%", "/")


def qos_field(reliability=None, durability=None, depth=None):
    """rmw_zenoh's QoS field with its defaults (reliable, volatile, keep last 42) left empty."""
    rel = "" if reliability in (None, 1) else str(reliability)
    dur = "" if durability in (None, 2) else str(durability)
    dep = "" if depth in (None, 42) else str(depth)
    return f"{rel}:{dur}:,{dep}:,:,:,,"


def parse_qos(field):
    parts = field.split(":")
    if len(parts) < 6:
        return None
    history = parts[2].split(",")
    if len(history) < 2:
        return None
    return {
        "reliability": "best_effort" if parts[0] == "2" else "reliable",
        "durability": "transient_local" if parts[1] == "1" else "volatile",
        "depth": int(history[1]) if history[1] else 42,
    }


def parse_token(key):
    """rmw_zenoh's Entity::make(keyexpr), written again."""
    parts = key.split("/")
    if len(parts) < 9 or any(p == "" for p in parts) or parts[0] != "@ros2_lv":
        return None
    kinds = {"NN": "node", "MP": "publisher", "MS": "subscription", "SS": "service", "SC": "client"}
    kind = kinds.get(parts[5])
    if kind is None:
        return None
    entity = {
        "kind": kind,
        "domain": int(parts[1]),
        "zid": parts[2],
        "node_id": parts[3],
        "id": parts[4],
        "enclave": demangle(parts[6]),
        "namespace": demangle(parts[7]),
        "node": demangle(parts[8]),
    }
    if kind != "node":
        if len(parts) < 13:
            return None
        qos = parse_qos(parts[12])
        if qos is None:
            return None
        entity.update(
            topic=demangle(parts[9]), type=demangle(parts[10]), hash=demangle(parts[11]), qos=qos
        )
    return entity


def stamp_now():
    now = time.time_ns()
    return now // 1_000_000_000, now % 1_000_000_000


class Robot:
    def __init__(self, session, domain):
        self.session = session
        self.domain = domain
        self.zid = str(session.zid())
        self.tokens = []
        self.next_id = 1
        self.node = ("/", "slam_toolbox")
        self.tokens.append(
            session.liveliness().declare_token(
                f"@ros2_lv/{domain}/{self.zid}/0/0/NN/%/%/{self.node[1]}"
            )
        )
        self.lock = threading.Lock()

    def publisher(self, topic, package, name, qos, latched_depth=None, big=False):
        """A publisher as rmw_zenoh declares one: its token, and an advanced publisher with a
        cache when transient local."""
        eid = self.next_id
        self.next_id += 1
        hash_ = type_hash(package, name)
        token = (
            f"@ros2_lv/{self.domain}/{self.zid}/0/{eid}/MP/%/%/{self.node[1]}/{mangle(topic)}/"
            f"{dds_name(package, name)}/{hash_}/{qos}"
        )
        self.tokens.append(self.session.liveliness().declare_token(token))
        key = f"{self.domain}/{topic.strip('/')}/{dds_name(package, name)}/{hash_}"
        options = {
            "reliability": zenoh.Reliability.RELIABLE,
            # Large messages must not be dropped under load (rmw_zenoh #543, #696).
            "congestion_control": zenoh.CongestionControl.BLOCK
            if big
            else zenoh.CongestionControl.DROP,
        }
        if latched_depth is not None:
            publisher = zenoh.ext.declare_advanced_publisher(
                self.session,
                key,
                cache=zenoh.ext.CacheConfig(max_samples=latched_depth),
                sample_miss_detection=zenoh.ext.MissDetectionConfig(sporadic_heartbeat=0.5),
                publisher_detection=True,
                **options,
            )
        else:
            publisher = self.session.declare_publisher(key, **options)
        return Publisher(publisher, key, token)


class Publisher:
    def __init__(self, publisher, key, token):
        self.publisher = publisher
        self.key = key
        self.gid = bytes(range(16))
        self.token = token
        self.sequence = 0

    def attachment(self):
        self.sequence += 1
        return struct.pack("<qqB", self.sequence, time.time_ns(), 16) + self.gid

    def put(self, payload):
        self.publisher.put(payload, attachment=self.attachment())


def occupancy_grid(side):
    sec, nanosec = stamp_now()
    grid = OccupancyGrid()
    grid.header.stamp.sec = sec
    grid.header.stamp.nanosec = nanosec
    grid.header.frame_id = "map"
    grid.info.resolution = 0.05
    grid.info.width = side
    grid.info.height = side // 2 + 1
    grid.info.origin.position.x = -2.5
    grid.info.origin.position.y = -1.0
    grid.info.origin.orientation.w = 1.0
    cells = bytearray(grid.info.width * grid.info.height)
    for i in range(0, len(cells), 7):
        cells[i] = 100
    for i in range(3, len(cells), 11):
        cells[i] = 255  # -1, unknown
    grid.data = array.array("b", bytes(cells))
    return grid


def tf_message(static):
    T = ROSBAGS.types
    sec, nanosec = stamp_now()

    def stamped(parent, child, x, y, z, w):
        return T["geometry_msgs/msg/TransformStamped"](
            header=T["std_msgs/msg/Header"](
                stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=parent
            ),
            child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=x, y=y, z=0.0),
                rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=z, w=w),
            ),
        )

    if static:
        transforms = [stamped("base_link", "laser", 0.2, 0.0, 1.0, 0.0)]
    else:
        transforms = [
            stamped("map", "odom", 0.4, -0.3, 0.6, 0.8),
            stamped("odom", "base_link", 1.25, 0.5, -0.28, 0.96),
        ]
    message = T["tf2_msgs/msg/TFMessage"](transforms=transforms)
    return bytes(ROSBAGS.serialize_cdr(message, "tf2_msgs/msg/TFMessage"))


def laser_scan():
    sec, nanosec = stamp_now()
    scan = LaserScan()
    scan.header.stamp.sec = sec
    scan.header.stamp.nanosec = nanosec
    scan.header.frame_id = "laser"
    scan.angle_min = -math.pi
    scan.angle_increment = 2 * math.pi / 360
    scan.angle_max = scan.angle_min + 359 * scan.angle_increment
    scan.range_min = 0.1
    scan.range_max = 12.0
    scan.ranges = [2.0] * 360
    return serialize_message(scan)


def say(**line):
    print(json.dumps(line), flush=True)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--connect", required=True)
    parser.add_argument("--domain", type=int, default=0)
    parser.add_argument("--mode", choices=["slam", "map_server"], default="slam")
    parser.add_argument("--side", type=int, default=64, help="map width in cells")
    args = parser.parse_args()

    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([args.connect]))
    config.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(config)
    robot = Robot(session, args.domain)

    map_subscribers = set()
    seen = set()

    def on_token(sample):
        key = str(sample.key_expr)
        entity = parse_token(key)
        if entity is None or entity["zid"] == robot.zid:
            return
        alive = sample.kind == zenoh.SampleKind.PUT
        if entity["kind"] == "subscription" and entity["topic"] == "/map":
            with robot.lock:
                (map_subscribers.add if alive else map_subscribers.discard)(key)
        if alive and key not in seen:
            seen.add(key)
            say(**{"node" if entity["kind"] == "node" else "endpoint": entity})

    graph = session.liveliness().declare_subscriber(
        f"@ros2_lv/{args.domain}/**", on_token, history=True
    )

    big = args.side > 1000
    maps = robot.publisher(
        "/map", "nav_msgs", "OccupancyGrid", qos_field(durability=1, depth=1), 1, big=big
    )
    tf = robot.publisher("/tf", "tf2_msgs", "TFMessage", qos_field(depth=100))
    tf_static = robot.publisher(
        "/tf_static", "tf2_msgs", "TFMessage", qos_field(durability=1, depth=1), 1
    )
    scans = robot.publisher("/scan", "sensor_msgs", "LaserScan", qos_field(2, depth=5))
    tf_static.put(tf_message(static=True))

    published = 0
    if args.mode == "map_server":
        maps.put(serialize_message(occupancy_grid(args.side)))
        published = 1
        say(map_published=published)
        # Let the publisher's sporadic heartbeat (0.5 s, sent only after a change) go out
        # before anyone listens: a node that joins now gets the map from the cache alone.
        time.sleep(2.0)
    say(ready=True)

    commands = []

    def read_commands():
        for line in sys.stdin:
            commands.append(line.strip())
        commands.append("quit")

    threading.Thread(target=read_commands, daemon=True).start()
    tick = 0
    while True:
        while commands:
            command = commands.pop(0)
            if command == "quit":
                graph.undeclare()
                session.close()
                return
            if command == "bad":
                send_bad(session, args.domain, maps, tf, scans)
                say(bad_sent=5)
        tf.put(tf_message(static=False))
        if tick % 2 == 0:
            scans.put(laser_scan())
        if args.mode == "slam" and tick % 20 == 0:
            with robot.lock:
                wanted = bool(map_subscribers)
            if wanted:
                maps.put(serialize_message(occupancy_grid(args.side)))
                published += 1
                say(map_published=published)
        tick += 1
        time.sleep(0.05)


def send_bad(session, domain, maps, tf, scans):
    good_tf = tf_message(static=False)
    # 1. No attachment at all.
    session.put(tf.key, good_tf)
    # 2. A truncated attachment.
    session.put(tf.key, good_tf, attachment=tf.attachment()[:20])
    # 3. Malformed CDR: a scan cut in the middle of its ranges.
    scan = laser_scan()
    session.put(scans.key, scan[: len(scan) // 2], attachment=scans.attachment())
    # 4. A type hash the bridge does not know (another version of the type).
    session.put(
        tf.key.rsplit("/", 1)[0] + "/RIHS01_" + "0" * 64, good_tf, attachment=tf.attachment()
    )
    # 5. A map whose cells do not match its size.
    grid = occupancy_grid(16)
    grid.info.width = 17
    session.put(maps.key, serialize_message(grid), attachment=maps.attachment())


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Reference CDR for the ros-bridge's ROS 2 messages, from the `rosbags` package (its own
serializer and type hashes, ROS 2 Jazzy definitions). Prints JSON:
{name: {"type": ..., "hash": "RIHS01_...", "cdr": hex}} for the fixture messages that
tests/ros2_rmw_zenoh.rs builds in Rust too."""

import json

import numpy as np
from rosbags.typesys import Stores, get_typestore

store = get_typestore(Stores.ROS2_JAZZY)
T = store.types
Time = T["builtin_interfaces/msg/Time"]
Header = T["std_msgs/msg/Header"]
Point = T["geometry_msgs/msg/Point"]
Quaternion = T["geometry_msgs/msg/Quaternion"]
Vector3 = T["geometry_msgs/msg/Vector3"]
Pose = T["geometry_msgs/msg/Pose"]
Transform = T["geometry_msgs/msg/Transform"]
TransformStamped = T["geometry_msgs/msg/TransformStamped"]
MapMetaData = T["nav_msgs/msg/MapMetaData"]
OccupancyGrid = T["nav_msgs/msg/OccupancyGrid"]
TFMessage = T["tf2_msgs/msg/TFMessage"]

SEC = 1765000000

grid = OccupancyGrid(
    header=Header(stamp=Time(sec=SEC, nanosec=123456789), frame_id="map"),
    info=MapMetaData(
        map_load_time=Time(sec=SEC, nanosec=5),
        resolution=0.05,
        width=7,
        height=5,
        origin=Pose(
            position=Point(x=-3.5, y=-2.25, z=0.0),
            orientation=Quaternion(x=0.0, y=0.0, z=0.6, w=0.8),
        ),
    ),
    data=np.array([(i * 37) % 102 - 1 for i in range(35)], dtype=np.int8),
)


def stamped(parent, child, nanosec, x, y, z, w):
    return TransformStamped(
        header=Header(stamp=Time(sec=SEC, nanosec=nanosec), frame_id=parent),
        child_frame_id=child,
        transform=Transform(
            translation=Vector3(x=x, y=y, z=0.0),
            rotation=Quaternion(x=0.0, y=0.0, z=z, w=w),
        ),
    )


tf = TFMessage(
    transforms=[
        stamped("map", "odom", 200, 0.4, -0.3, 0.6, 0.8),
        stamped("odom", "base_link", 300, 1.25, 0.5, -0.28, 0.96),
    ]
)

out = {}
for name, message, typename in [
    ("occupancy_grid", grid, "nav_msgs/msg/OccupancyGrid"),
    ("tf_message", tf, "tf2_msgs/msg/TFMessage"),
]:
    out[name] = {
        "type": typename,
        "hash": store.hash_rihs01(typename),
        "cdr": bytes(store.serialize_cdr(message, typename)).hex(),
    }
print(json.dumps(out))

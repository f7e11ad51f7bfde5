#!/usr/bin/env python3
"""The ros-bridge's CDR against rclpy's own (ROS 2 Jazzy's wheels). Reads JSON lines on stdin,
{"type": "pkg/msg/Name", "fields": {...}, "cdr": hex}: a message the bridge wrote, with its
fields as the bridge holds them. For each, rclpy builds the message from the fields and
serialises it, and deserialises the bridge's bytes; it prints
{"type": ..., "equal": bool, "same_length": bool, "differing": [offsets]}: whether rclpy read
the bridge's bytes as the message rclpy built, and the offsets where rclpy's bytes differ from
the bridge's other than alignment padding (which rclpy's serializer, Fast CDR, leaves
uninitialised and the bridge writes as zeros).
"""

import importlib
import json
import sys

from action_msgs.msg import GoalStatusArray
from action_msgs.srv import CancelGoal
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import LaserScan
from visualization_msgs.msg import MarkerArray

TYPES = {
    "sensor_msgs/msg/LaserScan": LaserScan,
    "nav_msgs/msg/OccupancyGrid": OccupancyGrid,
    "geometry_msgs/msg/PoseStamped": PoseStamped,
    "action_msgs/msg/GoalStatusArray": GoalStatusArray,
    "action_msgs/srv/CancelGoal_Request": CancelGoal.Request,
    "action_msgs/srv/CancelGoal_Response": CancelGoal.Response,
    "visualization_msgs/msg/MarkerArray": MarkerArray,
}


def message_class(type_name):
    """'geometry_msgs/Point' -> the generated class."""
    package, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def build(cls, fields):
    message = cls()
    types = cls.get_fields_and_field_types()
    for name, value in fields.items():
        kind = types[name]
        element = kind[len("sequence<") : -1] if kind.startswith("sequence<") else kind
        nested = "/" in element
        if kind.startswith("sequence<") and nested:
            value = [build(message_class(element), v) for v in value]
        elif nested:
            value = build(message_class(kind), value)
        setattr(message, name, value)
    return message


for line in sys.stdin:
    if not line.strip():
        continue
    item = json.loads(line)
    cls = TYPES[item["type"]]
    ours = bytes.fromhex(item["cdr"])
    expected = build(cls, item["fields"])
    theirs = serialize_message(expected)
    read = deserialize_message(ours, cls)
    print(
        json.dumps(
            {
                "type": item["type"],
                "equal": read == expected,
                "same_length": len(theirs) == len(ours),
                "differing": [
                    i for i, (a, b) in enumerate(zip(ours, theirs)) if a != b and a != 0
                ],
            }
        ),
        flush=True,
    )

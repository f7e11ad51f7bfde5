#!/usr/bin/env python3
"""Nav2's NavigateToPose action, as Humble and Jazzy define it (nav2_msgs/action/
NavigateToPose.action; PyPI has no nav2_msgs), for the ROS 2 stand-in and the type-hash test:

- `jazzy_hashes()`: the RIHS01 hashes of its types, from ROS 2's own type-description generator
  (rosidl_adapter turns the .action into IDL, rosidl_generator_type_description hashes it with
  the installed packages' descriptions of geometry_msgs, action_msgs, ...);
- `typestore(distro)`: a rosbags typestore that serialises its messages (rclpy cannot without
  generated code).

Run as a script it prints {type name: hash} as JSON, with the installed action_msgs hashes.
"""

import contextlib
import json
import sys
import tempfile
from pathlib import Path

from rosbags.typesys import Stores, get_typestore, get_types_from_msg

SHARE = Path(sys.prefix) / "share"

GOAL = "geometry_msgs/PoseStamped pose\nstring behavior_tree\n"
FEEDBACK = """geometry_msgs/PoseStamped current_pose
builtin_interfaces/Duration navigation_time
builtin_interfaces/Duration estimated_time_remaining
int16 number_of_recoveries
float32 distance_remaining
"""
RESULT = {
    "jazzy": """# Error codes
uint16 NONE=0
uint16 UNKNOWN=9000
uint16 error_code
string error_msg
""",
    "humble": "std_msgs/Empty result\n",
}


def action_text(distro):
    return f"#goal definition\n{GOAL}---\n#result definition\n{RESULT[distro]}---\n{FEEDBACK}"


def jazzy_hashes():
    from rosidl_adapter.action import convert_action_to_idl
    from rosidl_generator_type_description import generate_type_hash

    hashes = {}
    # The generators say what they read and write on stdout, which carries JSON here.
    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(sys.stderr):
        tmp = Path(tmp)
        package = tmp / "nav2_msgs"
        (package / "action").mkdir(parents=True)
        (package / "action" / "NavigateToPose.action").write_text(action_text("jazzy"))
        idl = tmp / "idl" / "action"
        idl.mkdir(parents=True)
        convert_action_to_idl(
            package, "nav2_msgs", Path("action/NavigateToPose.action"), idl
        )
        dependencies = [
            "geometry_msgs",
            "std_msgs",
            "builtin_interfaces",
            "unique_identifier_msgs",
            "action_msgs",
            "service_msgs",
        ]
        arguments = {
            "package_name": "nav2_msgs",
            "output_dir": str(tmp / "out"),
            "idl_tuples": [f"{tmp / 'idl'}:action/NavigateToPose.idl"],
            "include_paths": [f"{d}:{SHARE / d}" for d in dependencies],
        }
        (tmp / "arguments.json").write_text(json.dumps(arguments))
        generate_type_hash(str(tmp / "arguments.json"))
        for description in (tmp / "out").rglob("*.json"):
            for entry in json.loads(description.read_text())["type_hashes"]:
                hashes[entry["type_name"]] = entry["hash_string"]
    return hashes


def installed_hash(type_name):
    package, kind, name = type_name.split("/")
    path = SHARE / package / kind / f"{name}.json"
    for entry in json.loads(path.read_text())["type_hashes"]:
        if entry["type_name"] == type_name:
            return entry["hash_string"]
    raise KeyError(type_name)


def typestore(distro):
    store = get_typestore(Stores.ROS2_JAZZY)
    prefix = "nav2_msgs/action/NavigateToPose_"
    definitions = {
        f"{prefix}Goal": GOAL,
        f"{prefix}Result": RESULT[distro],
        f"{prefix}Feedback": FEEDBACK,
        f"{prefix}SendGoal_Request": f"unique_identifier_msgs/UUID goal_id\n{prefix}Goal goal\n",
        f"{prefix}SendGoal_Response": "bool accepted\nbuiltin_interfaces/Time stamp\n",
        f"{prefix}GetResult_Request": "unique_identifier_msgs/UUID goal_id\n",
        f"{prefix}GetResult_Response": f"int8 status\n{prefix}Result result\n",
        f"{prefix}FeedbackMessage": f"unique_identifier_msgs/UUID goal_id\n{prefix}Feedback feedback\n",
    }
    types = {}
    for name, text in definitions.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


if __name__ == "__main__":
    out = {
        name: value
        for name, value in jazzy_hashes().items()
        if name.startswith("nav2_msgs/action/NavigateToPose")
    }
    for name in ["action_msgs/srv/CancelGoal", "action_msgs/msg/GoalStatusArray"]:
        out[name] = installed_hash(name)
    print(json.dumps(out))

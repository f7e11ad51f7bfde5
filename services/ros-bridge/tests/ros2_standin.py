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

With `--nav2 jazzy|humble` it also runs Nav2's NavigateToPose action server (bt_navigator) as
rmw_zenoh carries an action: send_goal, get_result and cancel_goal queryables that read and echo
rmw_zenoh's attachment, a transient-local status topic and a feedback topic, with Jazzy's type
hashes (from ROS 2's own type-description generator) or Humble's `TypeHashNotSupported` and
Humble's empty result. A goal succeeds 0.3 s after it starts, is rejected when x < 0, aborts
(error 9000, "no valid path") when y < 0, and runs until cancelled when x >= 5. A send_goal for a
goal id it already has is what crashes rclcpp_action's server: it prints {"duplicate_goal": id}.
`--drop-first-reply` accepts the first goal but never answers its send_goal;
`--wrong-first-reply` answers it with another request's sequence number; `--no-feedback` sends
none (the status topic then says nothing while a goal runs); `--nav2-late`
starts the server only on "start_nav2"; "restart_nav2" drops the server with its goals (its
tokens go) and starts a new one.

It subscribes what tapmap sends back (as RViz2 would, transient local, asking the publisher's
cache): `/material_markers` and `/material_layer`, decoded with rclpy, checked against rosbags'
serializer byte for byte and for rmw_zenoh's attachment, and printed as {"markers": {...}} and
{"layer": {...}}.

It reads the graph as rmw_zenoh's graph cache does, with its own parser, and prints JSON lines:
{"ready": true}, {"node": {...}} for each node token it sees, {"endpoint": {...}} for each
endpoint, {"map_published": n}. On stdin, "bad" makes it publish one of each kind of bad
traffic (no attachment, a truncated attachment, malformed CDR, an unknown type hash, a map
whose cells do not match its size), then {"bad_sent": 5}; "quit" ends it.

Usage: ros2_standin.py --connect ENDPOINT [--domain N] [--mode slam|map_server] [--side N]
                        [--nav2 none|jazzy|humble] [--nav2-late]
                        [--drop-first-reply | --wrong-first-reply]
                        [--map-yaml MAP.yaml --start X Y YAW --speed M_PER_S]

With --map-yaml the robot lives in that map_server map: /map is the map, tf follows the robot,
/scan is ray cast on the map, and Nav2 drives it in a straight line at --speed to each goal
(aborting goals outside the map or in an obstacle, and a goal when a newer one comes).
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

import nav2_types
import numpy as np
import standin_world
import zenoh
import zenoh.ext
from action_msgs.msg import GoalInfo, GoalStatus, GoalStatusArray
from action_msgs.srv import CancelGoal
from nav_msgs.msg import OccupancyGrid
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import MarkerArray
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


NEXT_ENTITY_ID = [0]


def next_entity_id():
    NEXT_ENTITY_ID[0] += 1
    return NEXT_ENTITY_ID[0]


class Robot:
    """One ROS 2 node of the robot's, in this Zenoh session."""

    def __init__(self, session, domain, node="slam_toolbox"):
        self.session = session
        self.domain = domain
        self.zid = str(session.zid())
        self.tokens = []
        self.node_id = next_entity_id()
        self.node = ("/", node)
        self.publishers = []
        self.tokens.append(
            session.liveliness().declare_token(
                f"@ros2_lv/{domain}/{self.zid}/{self.node_id}/{self.node_id}/NN/%/%/{node}"
            )
        )
        self.lock = threading.Lock()

    def token(self, kind, topic, dds_type, hash_, qos):
        key = (
            f"@ros2_lv/{self.domain}/{self.zid}/{self.node_id}/{next_entity_id()}/{kind}/%/%/"
            f"{self.node[1]}/{mangle(topic)}/{dds_type}/{hash_}/{qos}"
        )
        self.tokens.append(self.session.liveliness().declare_token(key))
        return f"{self.domain}/{topic.strip('/')}/{dds_type}/{hash_}"

    def publisher(
        self, topic, package, name, qos, latched_depth=None, big=False, hash_=None, dds=None
    ):
        """A publisher as rmw_zenoh declares one: its token, and an advanced publisher with a
        cache when transient local."""
        hash_ = hash_ or type_hash(package, name)
        key = self.token("MP", topic, dds or dds_name(package, name), hash_, qos)
        token = key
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
        self.publishers.append(publisher)
        return Publisher(publisher, key, token)

    def close(self):
        for token in self.tokens:
            token.undeclare()
        for publisher in self.publishers:
            publisher.undeclare()
        self.tokens, self.publishers = [], []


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


class Body:
    """Where the robot is (map -> base_link), and the world it drives in (None: it stands
    still at the fixture pose and every goal takes 0.3 s)."""

    MAP_FROM_ODOM = (0.4, -0.3, 2.0 * math.atan2(0.6, 0.8))
    BASE_FROM_LASER = (0.2, 0.0, math.pi)

    def __init__(self, world=None, start=None, speed=1.0):
        self.world = world
        self.speed = speed
        self.lock = threading.Lock()
        odom_from_base = (1.25, 0.5, 2.0 * math.atan2(-0.28, 0.96))
        self.map_from_base = (
            tuple(start) if start else standin_world.compose(self.MAP_FROM_ODOM, odom_from_base)
        )

    def pose(self):
        with self.lock:
            return self.map_from_base


def world_grid(world):
    sec, nanosec = stamp_now()
    grid = OccupancyGrid()
    grid.header.stamp.sec = sec
    grid.header.stamp.nanosec = nanosec
    grid.header.frame_id = "map"
    grid.info.resolution = world.resolution
    grid.info.width, grid.info.height = world.width, world.height
    grid.info.origin.position.x, grid.info.origin.position.y = world.origin[0], world.origin[1]
    grid.info.origin.orientation.z = math.sin(world.origin[2] / 2.0)
    grid.info.origin.orientation.w = math.cos(world.origin[2] / 2.0)
    grid.data = array.array("b", bytes(world.cells))
    return grid


def occupancy_grid(side, height=None):
    sec, nanosec = stamp_now()
    grid = OccupancyGrid()
    grid.header.stamp.sec = sec
    grid.header.stamp.nanosec = nanosec
    grid.header.frame_id = "map"
    grid.info.resolution = 0.05
    grid.info.width = side
    grid.info.height = height or side // 2 + 1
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


def tf_message(static, body=None):
    T = ROSBAGS.types
    sec, nanosec = stamp_now()

    def planar(parent, child, pose):
        x, y, yaw = pose
        return stamped(parent, child, x, y, math.sin(yaw / 2.0), math.cos(yaw / 2.0))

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
    elif body is not None and body.world is not None:
        odom_from_base = standin_world.compose(
            standin_world.inverse(Body.MAP_FROM_ODOM), body.pose()
        )
        transforms = [
            planar("map", "odom", Body.MAP_FROM_ODOM),
            planar("odom", "base_link", odom_from_base),
        ]
    else:
        transforms = [
            stamped("map", "odom", 0.4, -0.3, 0.6, 0.8),
            stamped("odom", "base_link", 1.25, 0.5, -0.28, 0.96),
        ]
    message = T["tf2_msgs/msg/TFMessage"](transforms=transforms)
    return bytes(ROSBAGS.serialize_cdr(message, "tf2_msgs/msg/TFMessage"))


def laser_scan(body=None):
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
    if body is not None and body.world is not None:
        map_from_laser = standin_world.compose(body.pose(), Body.BASE_FROM_LASER)
        scan.ranges = body.world.ray_cast(map_from_laser, 360, scan.range_max)
    else:
        scan.ranges = [2.0] * 360
    return serialize_message(scan)



def uuid_hex(uuid):
    return bytes(uuid).hex()


def parse_attachment(query):
    """rmw_zenoh's attachment of a request: refused (None) when missing or not 33 bytes."""
    attachment = query.attachment
    if attachment is None:
        return None
    data = attachment.to_bytes()
    if len(data) != 33 or data[16] != 16:
        return None
    return data


class Nav2:
    """bt_navigator's NavigateToPose action server, as rmw_zenoh carries it."""

    def __init__(
        self, session, domain, distro, drop_first_reply, jazzy, body, wrong_first_reply=False,
        feedback=True,
    ):
        self.session = session
        self.sends_feedback = feedback
        self.wrong_first_reply = wrong_first_reply
        self.body = body
        self.distro = distro
        self.store = nav2_types.typestore(distro)
        self.drop_first_reply = drop_first_reply
        self.node = Robot(session, domain, node="bt_navigator")
        self.lock = threading.Lock()
        self.goals = {}  # uuid hex -> {"status", "started", "x", "y", "info"}
        self.sent_goal_requests = {}
        self.waiting_results = {}  # uuid hex -> [(query, attachment)]
        self.queryables = []
        prefix = "nav2_msgs::action::dds_::NavigateToPose_"

        def hash_of(name):
            return "TypeHashNotSupported" if distro == "humble" else jazzy[name]

        services_qos = qos_field(depth=10)
        action = "/navigate_to_pose/_action"
        for which, dds, hash_, handler in [
            ("send_goal", prefix + "SendGoal_", hash_of("nav2_msgs/action/NavigateToPose_SendGoal"), self.on_send_goal),
            ("get_result", prefix + "GetResult_", hash_of("nav2_msgs/action/NavigateToPose_GetResult"), self.on_get_result),
            (
                "cancel_goal",
                "action_msgs::srv::dds_::CancelGoal_",
                "TypeHashNotSupported" if distro == "humble" else nav2_types.installed_hash("action_msgs/srv/CancelGoal"),
                self.on_cancel,
            ),
        ]:
            key = self.node.token("SS", f"{action}/{which}", dds, hash_, services_qos)
            # rmw_zenoh declares service queryables complete; its clients query ALL_COMPLETE.
            # A channel, not a callback: a query taken from it lives (and may be answered
            # later) until it is dropped.
            queryable = session.declare_queryable(key, complete=True)
            self.queryables.append(queryable)
            threading.Thread(target=self.serve, args=(queryable, handler), daemon=True).start()
        status_hash = (
            "TypeHashNotSupported"
            if distro == "humble"
            else nav2_types.installed_hash("action_msgs/msg/GoalStatusArray")
        )
        self.status = self.node.publisher(
            f"{action}/status", None, None, qos_field(durability=1, depth=1), 1,
            hash_=status_hash, dds="action_msgs::msg::dds_::GoalStatusArray_",
        )
        self.feedback = self.node.publisher(
            f"{action}/feedback", None, None, qos_field(depth=10),
            hash_=hash_of("nav2_msgs/action/NavigateToPose_FeedbackMessage"),
            dds=prefix + "FeedbackMessage_",
        )
        self.publish_status()

    def close(self):
        for queryable in self.queryables:
            queryable.undeclare()
        self.queryables = []
        self.node.close()
        with self.lock:
            self.goals.clear()
            self.waiting_results.clear()

    @staticmethod
    def serve(queryable, handler):
        try:
            for query in queryable:
                handler(query)
        except zenoh.ZError:
            pass  # undeclared: a restart

    def reply(self, query, attachment, payload):
        query.reply(query.key_expr, payload, attachment=attachment)

    def on_send_goal(self, query):
        attachment = parse_attachment(query)
        if attachment is None or query.payload is None:
            say(refused="send_goal without rmw_zenoh's attachment or payload")
            return
        request = self.store.deserialize_cdr(
            query.payload.to_bytes(), "nav2_msgs/action/NavigateToPose_SendGoal_Request"
        )
        uuid = uuid_hex(request.goal_id.uuid)
        position = request.goal.pose.pose.position
        orientation = request.goal.pose.pose.orientation
        with self.lock:
            if uuid in self.goals:
                say(duplicate_goal=uuid)
                return
            world = self.body.world
            refusal = world.refuse_goal(position.x, position.y) if world else None
            accepted = world is not None or position.x >= 0
            if accepted and world is not None:
                # Nav2 runs one goal at a time: a new one ends the one before.
                for other in self.goals.values():
                    if other["status"] in (GoalStatus.STATUS_ACCEPTED, GoalStatus.STATUS_EXECUTING):
                        other["status"] = GoalStatus.STATUS_ABORTED
                        other["error"] = "preempted by a newer goal"
            sec, nanosec = stamp_now()
            if accepted:
                self.goals[uuid] = {
                    "status": GoalStatus.STATUS_ACCEPTED,
                    "started": time.monotonic(),
                    "x": position.x,
                    "y": position.y,
                    "stamp": (sec, nanosec),
                    "uuid": bytes(request.goal_id.uuid),
                    "yaw": 2.0 * math.atan2(orientation.z, orientation.w),
                    "error": refusal,
                }
            first = not self.sent_goal_requests
            self.sent_goal_requests[uuid] = self.sent_goal_requests.get(uuid, 0) + 1
        say(goal_received={"uuid": uuid, "x": position.x, "y": position.y, "accepted": accepted})
        if accepted:
            self.publish_status()
        T = self.store.types
        response = T["nav2_msgs/action/NavigateToPose_SendGoal_Response"](
            accepted=accepted, stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
        )
        if first and self.drop_first_reply:
            say(reply_dropped=uuid)
            return
        if first and self.wrong_first_reply:
            # Another request's sequence number: a reply to a request the client never sent.
            sequence = struct.unpack("<q", attachment[:8])[0] + 1000
            attachment = struct.pack("<q", sequence) + attachment[8:]
            say(reply_mismatched=uuid)
        self.reply(
            query,
            attachment,
            bytes(self.store.serialize_cdr(response, "nav2_msgs/action/NavigateToPose_SendGoal_Response")),
        )

    def result_payload(self, goal):
        T = self.store.types
        if self.distro == "humble":
            result = T["nav2_msgs/action/NavigateToPose_Result"](
                result=T["std_msgs/msg/Empty"]()
            )
        elif goal["status"] == GoalStatus.STATUS_ABORTED:
            result = T["nav2_msgs/action/NavigateToPose_Result"](
                error_code=9000, error_msg=goal.get("error") or "no valid path"
            )
        else:
            result = T["nav2_msgs/action/NavigateToPose_Result"](error_code=0, error_msg="")
        response = T["nav2_msgs/action/NavigateToPose_GetResult_Response"](
            status=goal["status"], result=result
        )
        return bytes(
            self.store.serialize_cdr(response, "nav2_msgs/action/NavigateToPose_GetResult_Response")
        )

    def on_get_result(self, query):
        attachment = parse_attachment(query)
        if attachment is None or query.payload is None:
            say(refused="get_result without rmw_zenoh's attachment or payload")
            return
        request = self.store.deserialize_cdr(
            query.payload.to_bytes(), "nav2_msgs/action/NavigateToPose_GetResult_Request"
        )
        uuid = uuid_hex(request.goal_id.uuid)
        with self.lock:
            goal = self.goals.get(uuid)
            if goal is None or goal["status"] < GoalStatus.STATUS_SUCCEEDED:
                # Answered when the goal ends (or never, for a goal this server does not have).
                self.waiting_results.setdefault(uuid, []).append((query, attachment))
                return
            payload = self.result_payload(goal)
        self.reply(query, attachment, payload)

    def on_cancel(self, query):
        attachment = parse_attachment(query)
        if attachment is None or query.payload is None:
            say(refused="cancel_goal without rmw_zenoh's attachment or payload")
            return
        request = deserialize_message(query.payload.to_bytes(), CancelGoal.Request)
        uuid = uuid_hex(request.goal_info.goal_id.uuid)
        response = CancelGoal.Response()
        with self.lock:
            goal = self.goals.get(uuid)
            if goal is None:
                response.return_code = CancelGoal.Response.ERROR_UNKNOWN_GOAL_ID
            elif goal["status"] >= GoalStatus.STATUS_SUCCEEDED:
                response.return_code = CancelGoal.Response.ERROR_GOAL_TERMINATED
            else:
                goal["status"] = GoalStatus.STATUS_CANCELING
                info = GoalInfo()
                info.goal_id.uuid = list(goal["uuid"])
                response.goals_canceling = [info]
        say(cancel_received=uuid)
        self.reply(query, attachment, serialize_message(response))
        self.publish_status()

    def publish_status(self):
        array = GoalStatusArray()
        with self.lock:
            for goal in self.goals.values():
                status = GoalStatus()
                status.goal_info.goal_id.uuid = list(goal["uuid"])
                status.goal_info.stamp.sec, status.goal_info.stamp.nanosec = goal["stamp"]
                status.status = goal["status"]
                array.status_list.append(status)
        self.status.put(serialize_message(array))

    def step(self):
        """Moves every goal on: accepted -> executing -> succeeded or aborted; canceling ->
        canceled. Answers the get_results waiting for goals that ended."""
        changed, ended = False, []
        T = self.store.types
        with self.lock:
            for uuid, goal in self.goals.items():
                status = goal["status"]
                if status == GoalStatus.STATUS_ACCEPTED:
                    goal["status"] = GoalStatus.STATUS_EXECUTING
                    changed = True
                elif status == GoalStatus.STATUS_EXECUTING and self.body.world is not None:
                    if goal["error"]:
                        goal["status"] = GoalStatus.STATUS_ABORTED
                        changed = True
                    else:
                        with self.body.lock:
                            self.body.map_from_base, arrived = standin_world.drive_step(
                                self.body.map_from_base,
                                (goal["x"], goal["y"], goal["yaw"]),
                                self.body.speed * 0.05,
                            )
                        if arrived:
                            goal["status"] = GoalStatus.STATUS_SUCCEEDED
                            changed = True
                elif status == GoalStatus.STATUS_EXECUTING:
                    runs_on = goal["x"] >= 5
                    if not runs_on and time.monotonic() - goal["started"] > 0.3:
                        goal["status"] = (
                            GoalStatus.STATUS_ABORTED if goal["y"] < 0 else GoalStatus.STATUS_SUCCEEDED
                        )
                        changed = True
                elif status == GoalStatus.STATUS_CANCELING:
                    goal["status"] = GoalStatus.STATUS_CANCELED
                    changed = True
                if goal["status"] == GoalStatus.STATUS_EXECUTING and self.sends_feedback:
                    feedback = T["nav2_msgs/action/NavigateToPose_FeedbackMessage"](
                        goal_id=T["unique_identifier_msgs/msg/UUID"](
                            uuid=np.frombuffer(goal["uuid"], dtype=np.uint8)
                        ),
                        feedback=T["nav2_msgs/action/NavigateToPose_Feedback"](
                            current_pose=T["geometry_msgs/msg/PoseStamped"](
                                header=T["std_msgs/msg/Header"](
                                    stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
                                    frame_id="map",
                                ),
                                pose=T["geometry_msgs/msg/Pose"](
                                    position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                    orientation=T["geometry_msgs/msg/Quaternion"](
                                        x=0.0, y=0.0, z=0.0, w=1.0
                                    ),
                                ),
                            ),
                            navigation_time=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
                            estimated_time_remaining=T["builtin_interfaces/msg/Duration"](
                                sec=1, nanosec=0
                            ),
                            number_of_recoveries=0,
                            distance_remaining=1.0,
                        ),
                    )
                    self.feedback.put(
                        bytes(
                            self.store.serialize_cdr(
                                feedback, "nav2_msgs/action/NavigateToPose_FeedbackMessage"
                            )
                        )
                    )
                if goal["status"] >= GoalStatus.STATUS_SUCCEEDED and uuid in self.waiting_results:
                    ended.append((self.waiting_results.pop(uuid), self.result_payload(goal)))
            statuses = {uuid: goal["status"] for uuid, goal in self.goals.items()}
        if changed:
            self.publish_status()
            for uuid, status in statuses.items():
                if status >= GoalStatus.STATUS_SUCCEEDED:
                    say(goal_status={"uuid": uuid, "status": status})
        for waiting, payload in ended:
            for query, attachment in waiting:
                self.reply(query, attachment, payload)
                query.drop()

def follow_material(session, domain):
    """RViz2's side of tapmap's material map."""

    def checked(sample, type_name):
        data = sample.payload.to_bytes()
        attachment = sample.attachment
        attached = attachment is not None and len(attachment.to_bytes()) == 33
        again = bytes(ROSBAGS.serialize_cdr(ROSBAGS.deserialize_cdr(data, type_name), type_name))
        hash_ = str(sample.key_expr).rsplit("/", 1)[-1]
        return data, {
            "attachment": attached,
            "rosbags_identical": again == data,
            "hash_ok": hash_ == ROSBAGS.hash_rihs01(type_name),
        }

    def on_markers(sample):
        data, checks = checked(sample, "visualization_msgs/msg/MarkerArray")
        array = deserialize_message(data, MarkerArray)
        say(
            markers=dict(
                checks,
                spheres=sum(1 for m in array.markers if m.type == 2),
                texts=[m.text for m in array.markers if m.type == 9],
                lines=sum(1 for m in array.markers if m.type == 4),
                first_action=array.markers[0].action if array.markers else None,
                frame=array.markers[-1].header.frame_id if array.markers else None,
            )
        )

    def on_layer(sample):
        data, checks = checked(sample, "nav_msgs/msg/OccupancyGrid")
        grid = deserialize_message(data, OccupancyGrid)
        cells = np.frombuffer(bytes(grid.data), dtype=np.int8)
        say(
            layer=dict(
                checks,
                width=grid.info.width,
                height=grid.info.height,
                known=int((cells >= 1).sum()),
                classes=sorted(set(int(c) for c in cells if c >= 1)),
            )
        )

    history = lambda: zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1)
    return [
        zenoh.ext.declare_advanced_subscriber(
            session,
            f"{domain}/{topic}/{dds}/*",
            handler,
            history=history(),
            recovery=zenoh.ext.RecoveryConfig(heartbeat=True),
            subscriber_detection=True,
        )
        for topic, dds, handler in [
            ("material_markers", "visualization_msgs::msg::dds_::MarkerArray_", on_markers),
            ("material_layer", "nav_msgs::msg::dds_::OccupancyGrid_", on_layer),
        ]
    ]


SAY = threading.Lock()
# The real stdout: ROS 2's code generators (empy) swap sys.stdout while they run.
OUT = sys.stdout


def say(**line):
    # Zenoh's callbacks run on their own threads: one whole line at a time.
    with SAY:
        OUT.write(json.dumps(line) + "\n")
        OUT.flush()


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--connect", required=True)
    parser.add_argument("--domain", type=int, default=0)
    parser.add_argument("--mode", choices=["slam", "map_server"], default="slam")
    parser.add_argument("--side", type=int, default=64, help="map width in cells")
    parser.add_argument("--height", type=int, help="map height in cells (default side / 2 + 1)")
    parser.add_argument("--nav2", choices=["none", "jazzy", "humble"], default="none")
    parser.add_argument("--nav2-late", action="store_true")
    parser.add_argument("--drop-first-reply", action="store_true")
    parser.add_argument("--wrong-first-reply", action="store_true")
    parser.add_argument("--no-feedback", action="store_true")
    parser.add_argument("--map-yaml", help="a map_server map: the world the robot drives in")
    parser.add_argument("--start", type=float, nargs=3, metavar=("X", "Y", "YAW"))
    parser.add_argument("--speed", type=float, default=1.0, help="m/s")
    args = parser.parse_args()
    world = None
    if args.map_yaml:
        world = standin_world.World(*standin_world.load_map_server_yaml(args.map_yaml))
    body = Body(world, args.start, args.speed)
    # Before any thread writes to stdout (the generators take it over while they run).
    jazzy = nav2_types.jazzy_hashes() if args.nav2 != "none" else {}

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
    material = follow_material(session, args.domain)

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

    nav2 = None

    def start_nav2():
        return Nav2(
            session, args.domain, args.nav2, args.drop_first_reply, jazzy, body,
            args.wrong_first_reply, not args.no_feedback,
        )

    if args.nav2 != "none" and not args.nav2_late:
        nav2 = start_nav2()

    published = 0
    if args.mode == "map_server":
        maps.put(serialize_message(world_grid(world) if world else occupancy_grid(args.side, args.height)))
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
            if command == "start_nav2" and nav2 is None:
                nav2 = start_nav2()
                say(nav2_started=True)
            if command == "restart_nav2" and nav2 is not None:
                nav2.close()
                say(nav2_stopped=True)
                time.sleep(1.0)
                nav2 = start_nav2()
                say(nav2_started=True)
        if nav2 is not None:
            nav2.step()
        tf.put(tf_message(static=False, body=body))
        # A ray-cast sweep costs more: 5 Hz on a world, 10 Hz otherwise.
        if tick % (4 if world else 2) == 0:
            scans.put(laser_scan(body))
        if args.mode == "slam" and tick % 20 == 0:
            with robot.lock:
                wanted = bool(map_subscribers)
            if wanted:
                grid = world_grid(world) if world else occupancy_grid(args.side, args.height)
                maps.put(serialize_message(grid))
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

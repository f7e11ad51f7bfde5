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
import sys
import threading

import actionlib
import rospy
from geometry_msgs.msg import Quaternion, TransformStamped
from move_base_msgs.msg import MoveBaseAction, MoveBaseFeedback
from nav_msgs.msg import OccupancyGrid
from sensor_msgs.msg import LaserScan
from tf2_msgs.msg import TFMessage

from standin_world import (
    OCCUPIED,
    World,
    compose,
    drive_step,
    inverse,
    load_map_server_yaml,
    synthetic_map,
)


def quaternion(yaw):
    return Quaternion(0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


class StandIn:
    def __init__(self, args):
        if args.map_yaml:
            w, h, res, origin, cells = load_map_server_yaml(args.map_yaml)
        else:
            w, h, res, origin, cells = synthetic_map(args.width, args.height, args.resolution, args.seed)
        self.width, self.height, self.resolution, self.origin, self.cells = w, h, res, origin, cells
        self.world = World(w, h, res, origin, cells)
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

    def publish_scan(self, beams=360, range_max=8.0):
        with self.lock:
            map_from_base = self.map_from_base
        ranges = self.world.ray_cast(compose(map_from_base, self.base_from_laser), beams, range_max)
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
        refusal = self.world.refuse_goal(tx, ty)
        if refusal is not None:
            self.server.set_aborted(text=refusal)
            return
        rate = rospy.Rate(50)
        dt = 1.0 / 50.0
        while not rospy.is_shutdown():
            if self.server.is_preempt_requested():
                self.server.set_preempted(text="preempted")
                return
            with self.lock:
                self.map_from_base, arrived = drive_step(
                    self.map_from_base, (tx, ty, tyaw), self.speed * dt
                )
            if arrived:
                break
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

"""Two-process DDS check: one process publishes ntv_msgs/GroundForces, another receives it.

    groundforces_ping.py talk [--duration S]
        wait for a subscriber, then publish one known message every 0.1 s for S seconds
        (repeated because the first samples can race the end of discovery)
    groundforces_ping.py listen [--timeout S] [--expect-known]
        print the first message received as one line of JSON and exit 0; exit 1 when
        nothing came within S seconds; with --expect-known exit 3 when it differs
        from the message `talk` sends

Run in the workspace environment (source ros_ws/install/setup.bash) with the venv's
interpreter. Used by tools/demo.sh and tests/test_msgs_dds.py.
"""
import argparse
import json
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy

from ntv_msgs.msg import GroundForces

TOPIC = '/ntv/ground_forces'
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def known_message() -> GroundForces:
    """Return the message `talk` publishes: distinct, exactly representable values."""
    msg = GroundForces()
    msg.header.stamp.sec = 1234
    msg.header.stamp.nanosec = 567_890_000
    msg.header.frame_id = 'base_link'
    msg.front.x, msg.front.y, msg.front.z = 1.5, -2.25, 812.0
    msg.rear.x, msg.rear.y, msg.rear.z = 0.5, 0.25, 640.125
    msg.left.x, msg.left.y, msg.left.z = -3.0, 12.5, 410.0
    msg.right.x, msg.right.y, msg.right.z = 0.0, -7.75, 0.0
    msg.f1, msg.f2, msg.f3, msg.f4 = 101.0, 202.0, 303.0, -404.0
    msg.heave, msg.pitch, msg.roll_deflection = -0.0125, 0.03125, -0.0625
    msg.front_contact, msg.rear_contact = True, True
    msg.left_contact, msg.right_contact = True, False
    msg.acceleration.x, msg.acceleration.y, msg.acceleration.z = 0.125, -1.5, 9.8125
    msg.theta_d, msg.theta_m, msg.l_mo = 0.2, -0.05, 0.375
    msg.method = 'paper'
    msg.status = GroundForces.STATUS_TIRE_LIFTED
    return msg


def to_plain(msg):
    """Message -> dict of plain Python values (rosidl_runtime_py is not on PyPI)."""
    if hasattr(msg, 'get_fields_and_field_types'):
        return {name: to_plain(getattr(msg, name)) for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple)) or hasattr(msg, 'tolist'):
        return [to_plain(v) for v in (msg.tolist() if hasattr(msg, 'tolist') else msg)]
    return msg


def talk(node, duration_s: float) -> int:
    pub = node.create_publisher(GroundForces, TOPIC, QOS)
    deadline = time.monotonic() + duration_s
    while pub.get_subscription_count() == 0:
        if time.monotonic() > deadline:
            node.get_logger().error(f'no subscriber on {TOPIC} within {duration_s} s')
            return 1
        rclpy.spin_once(node, timeout_sec=0.05)
    msg = known_message()
    while time.monotonic() < deadline:
        pub.publish(msg)
        rclpy.spin_once(node, timeout_sec=0.1)
    return 0


def listen(node, timeout_s: float, expect_known: bool) -> int:
    received = []
    node.create_subscription(GroundForces, TOPIC, received.append, QOS)
    deadline = time.monotonic() + timeout_s
    while not received:
        if time.monotonic() > deadline:
            print(f'listen: no {TOPIC} message within {timeout_s} s', file=sys.stderr)
            return 1
        rclpy.spin_once(node, timeout_sec=0.1)
    got = to_plain(received[0])
    print(json.dumps(got, sort_keys=True), flush=True)
    if expect_known and got != to_plain(known_message()):
        print('listen: received message differs from the one sent', file=sys.stderr)
        return 3
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='mode', required=True)
    p_talk = sub.add_parser('talk')
    p_talk.add_argument('--duration', type=float, default=30.0, help='seconds')
    p_listen = sub.add_parser('listen')
    p_listen.add_argument('--timeout', type=float, default=30.0, help='seconds')
    p_listen.add_argument('--expect-known', action='store_true')
    args = parser.parse_args(argv)

    rclpy.init()
    node = rclpy.create_node(f'groundforces_{args.mode}')
    rc = 1
    try:
        if args.mode == 'talk':
            rc = talk(node, args.duration)
        else:
            rc = listen(node, args.timeout, args.expect_known)
    except (KeyboardInterrupt, ExternalShutdownException):
        rc = 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return rc


if __name__ == '__main__':
    sys.exit(main())

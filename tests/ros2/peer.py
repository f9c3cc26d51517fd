"""ROS 2 and DDS peers for the pushsense-ros2 interop tests (tests/tests/ros2.rs).

Each mode is an independent implementation of the other side: real rclpy (rmw_fastrtps_cpp,
Fast DDS) or a bare Eclipse Cyclone DDS participant with the ROS types written in IDL. A
mode prints one JSON object per line on stdout (``{"ready": true}`` once its entity exists,
then one line per message) and exits 0 after --count messages, or --idle seconds without a
message once one arrived, or 3 on --timeout. "Ready" waits until the peer has discovered the
other side's endpoint (discovery takes about a second), so nothing published after it is missed.
"""

import argparse
import json
import os
import sys
import time


def emit(obj):
    print(json.dumps(obj), flush=True)


def rclpy_node(name):
    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    import rclpy

    rclpy.init()
    return rclpy, rclpy.create_node(name)


def spin_until(rclpy, node, done, timeout_s):
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline:
            return False
        rclpy.spin_once(node, timeout_sec=0.01)
    return True


def ready_when_published(rclpy, node, args):
    """Spins until a publisher of --topic is discovered, then says ready; False on timeout."""
    if not spin_until(rclpy, node, lambda: node.count_publishers(args.topic) > 0, args.timeout):
        return False
    emit({"ready": True})
    return True


class Received:
    """Counts messages; done after --count, or --idle seconds after the last one."""

    def __init__(self, args):
        self.count, self.idle, self.n, self.last = args.count, args.idle, 0, None

    def got(self):
        self.n += 1
        self.last = time.monotonic()

    def done(self):
        if self.n >= self.count:
            return True
        return self.idle is not None and self.last is not None and (
            time.monotonic() - self.last > self.idle
        )


def wrench_line(m):
    return {
        "recv_ns": time.monotonic_ns(),
        "recv_unix_ns": time.time_ns(),
        "sec": m.header.stamp.sec,
        "nanosec": m.header.stamp.nanosec,
        "frame_id": m.header.frame_id,
        "fx": m.wrench.force.x,
        "fy": m.wrench.force.y,
        "fz": m.wrench.force.z,
        "tz": m.wrench.torque.z,
    }


def rclpy_wrench(args):
    rclpy, node = rclpy_node("pushsense_test_wrench")
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import qos_profile_sensor_data

    got = Received(args)

    def on_wrench(m):
        got.got()
        emit(wrench_line(m))

    node.create_subscription(WrenchStamped, args.topic, on_wrench, qos_profile_sensor_data)
    if not ready_when_published(rclpy, node, args):
        return False
    return spin_until(rclpy, node, got.done, args.timeout)


def rclpy_diagnostics(args):
    rclpy, node = rclpy_node("pushsense_test_diagnostics")
    from diagnostic_msgs.msg import DiagnosticArray

    got = Received(args)

    def on_array(m):
        got.got()
        emit(
            {
                "recv_ns": time.monotonic_ns(),
                "sec": m.header.stamp.sec,
                "status": [
                    {
                        "level": int.from_bytes(s.level, "little")
                        if isinstance(s.level, bytes)
                        else int(s.level),
                        "name": s.name,
                        "message": s.message,
                        "hardware_id": s.hardware_id,
                        "values": {kv.key: kv.value for kv in s.values},
                    }
                    for s in m.status
                ],
            }
        )

    node.create_subscription(DiagnosticArray, args.topic, on_array, 10)
    if not ready_when_published(rclpy, node, args):
        return False
    return spin_until(rclpy, node, got.done, args.timeout)


def publish_count(args, node_name, msg_type, fill, period_s):
    """Publishes --count messages of msg_type, each filled by fill(msg, node), every period_s
    once pushsense-ros2 subscribes."""
    rclpy, node = rclpy_node(node_name)
    pub = node.create_publisher(msg_type, args.topic, 10)
    if not spin_until(rclpy, node, lambda: pub.get_subscription_count() > 0, args.timeout):
        return False
    emit({"ready": True})
    for i in range(args.count):
        m = msg_type()
        fill(m, node)
        pub.publish(m)
        emit({"sent": i})
        rclpy.spin_once(node, timeout_sec=period_s)
    return True


def rclpy_cmd_vel(args):
    """Publishes --count Twists at 50 Hz once pushsense-ros2 subscribes."""
    from geometry_msgs.msg import Twist

    def fill(t, _node):
        t.linear.x = args.vx
        t.linear.y = args.vy
        t.angular.z = args.wz

    return publish_count(args, "pushsense_test_cmd_vel", Twist, fill, 0.02)


def stamp(m, node):
    m.header.frame_id = "base_link"
    m.header.stamp = node.get_clock().now().to_msg()


def rclpy_imu(args):
    """Publishes --count sensor_msgs/Imu at 100 Hz (frame base_link) once pushsense-ros2
    subscribes: linear acceleration (--vx, --vy, 9.81), angular velocity (0.5, 0, --wz)."""
    from sensor_msgs.msg import Imu

    def fill(m, node):
        stamp(m, node)
        m.linear_acceleration.x = args.vx
        m.linear_acceleration.y = args.vy
        m.linear_acceleration.z = 9.81
        m.angular_velocity.x = 0.5
        m.angular_velocity.z = args.wz
        m.orientation.w = 1.0
        m.orientation_covariance[0] = -1.0

    return publish_count(args, "pushsense_test_imu", Imu, fill, 0.01)


def rclpy_force_sensor(args):
    """Publishes --count geometry_msgs/WrenchStamped at 100 Hz (frame base_link) once
    pushsense-ros2 subscribes: force (--vx, --vy, 5.0), torque (0.1, 0, --wz)."""
    from geometry_msgs.msg import WrenchStamped

    def fill(m, node):
        stamp(m, node)
        m.wrench.force.x = args.vx
        m.wrench.force.y = args.vy
        m.wrench.force.z = 5.0
        m.wrench.torque.x = 0.1
        m.wrench.torque.z = args.wz

    return publish_count(args, "pushsense_test_force_sensor", WrenchStamped, fill, 0.01)


def cyclone_wrench(args):
    from dataclasses import dataclass

    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.idl import IdlStruct
    from cyclonedds.idl.types import float64, int32, uint32
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    @dataclass
    class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
        sec: int32
        nanosec: uint32

    @dataclass
    class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
        stamp: Time
        frame_id: str

    @dataclass
    class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
        x: float64
        y: float64
        z: float64

    @dataclass
    class Wrench(IdlStruct, typename="geometry_msgs::msg::dds_::Wrench_"):
        force: Vector3
        torque: Vector3

    @dataclass
    class WrenchStamped(IdlStruct, typename="geometry_msgs::msg::dds_::WrenchStamped_"):
        header: Header
        wrench: Wrench

    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    # ROS topic /x is DDS topic rt/x.
    topic = Topic(dp, "rt" + args.topic, WrenchStamped)
    qos = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(100))
    reader = DataReader(dp, topic, qos=qos)
    deadline = time.monotonic() + args.timeout
    while reader.get_subscription_matched_status().current_count == 0:
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    emit({"ready": True})
    got = Received(args)
    while not got.done():
        if time.monotonic() > deadline:
            return False
        for m in reader.take(N=100):
            got.got()
            emit(wrench_line(m))
        time.sleep(0.001)
    return True


def rclpy_wrench_latency(args):
    """For --duration seconds: how long after its sample's time each wrench reached the
    callback (ROS time = the system clock on both sides), and gaps in the stamps."""
    rclpy, node = rclpy_node("pushsense_bench_wrench")
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import qos_profile_sensor_data

    lat_us, stamps = [], []

    def on_wrench(m):
        stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        lat_us.append((time.time_ns() - stamp) / 1e3)
        stamps.append(stamp)

    node.create_subscription(WrenchStamped, args.topic, on_wrench, qos_profile_sensor_data)
    if not ready_when_published(rclpy, node, args):
        return False
    end = time.monotonic() + args.duration
    spin_until(rclpy, node, lambda: time.monotonic() > end, args.duration + 5)
    lat_us.sort()
    steps = sorted(b - a for a, b in zip(stamps, stamps[1:]))
    pct = lambda v, p: v[min(len(v) - 1, int(p / 100 * len(v)))] if v else None
    emit(
        {
            "messages": len(lat_us),
            "sample_to_callback_p50_us": pct(lat_us, 50),
            "sample_to_callback_p99_us": pct(lat_us, 99),
            "sample_to_callback_max_us": lat_us[-1] if lat_us else None,
            "stamp_steps_over_1_5_ms": sum(1 for s in steps if s > 1_500_000),
        }
    )
    return True


MODES = {
    "rclpy-wrench-latency": rclpy_wrench_latency,
    "rclpy-wrench": rclpy_wrench,
    "rclpy-diagnostics": rclpy_diagnostics,
    "rclpy-cmd-vel": rclpy_cmd_vel,
    "rclpy-imu": rclpy_imu,
    "rclpy-force-sensor": rclpy_force_sensor,
    "cyclone-wrench": cyclone_wrench,
}


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("mode", choices=sorted(MODES))
    p.add_argument("--topic", required=True)
    p.add_argument("--count", type=int, default=1)
    p.add_argument("--idle", type=float, default=None)
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--timeout", type=float, default=30.0)
    p.add_argument("--vx", type=float, default=0.0)
    p.add_argument("--vy", type=float, default=0.0)
    p.add_argument("--wz", type=float, default=0.0)
    args = p.parse_args()
    ok = MODES[args.mode](args)
    sys.exit(0 if ok else 3)


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Interop check of riskshare's ROS 2 topics with an independent DDS implementation.

Eclipse Cyclone DDS (Python binding) stands in for rclpy tools: it

  1. subscribes to rt/<odom-agent>/odom as nav_msgs::msg::dds_::Odometry_ and checks
     the samples are sane (frame "world", child frame = the agent, finite, moving clock);
  2. reads rt/<risk-agent>/risk as riskshare_msgs::msg::dds_::RiskState_ and checks it;
  3. publishes geometry_msgs::msg::dds_::TwistStamped_ on rt/<cmd-agent>/cmd_vel (an
     agent with no agent process) and checks, on that agent's odometry, that the
     simulator applied it (the agent moves along +x).

RustDDS speaks XCDR1 only, so every type is declared `final`. Cyclone returns invalid
samples (no data) when a writer leaves: they are skipped. Run it inside a network
namespace with a loopback-only CYCLONEDDS_URI (see run_cyclone_check.sh).
Prints one JSON line with what it saw; exits 0 when every check passed.
"""

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import final
from cyclonedds.idl.types import array, float64, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@final
@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@final
@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@final
@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@final
@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@final
@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@final
@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose = field(default_factory=Pose)
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)


@final
@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@final
@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@final
@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist = field(default_factory=Twist)
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)


@final
@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


@final
@dataclass
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


@final
@dataclass
class RiskState(IdlStruct, typename="riskshare_msgs::msg::dds_::RiskState_"):
    header: Header = field(default_factory=Header)
    name: str = ""
    risk: float64 = 0.0
    neighbour_ids: sequence[str] = field(default_factory=list)
    neighbour_risks: sequence[float64] = field(default_factory=list)
    neighbour_shares: sequence[float64] = field(default_factory=list)
    neighbour_bounds: sequence[float64] = field(default_factory=list)
    neighbour_allowances: sequence[float64] = field(default_factory=list)
    nominal: Vector3 = field(default_factory=Vector3)
    command: Vector3 = field(default_factory=Vector3)
    status: uint8 = 0
    solve_time_us: float64 = 0.0
    allocation: str = ""
    share_gate: float64 = 0.0
    split: str = ""
    relaxation: str = ""
    alpha: float64 = 0.0
    c: float64 = 0.0
    sensing_range: float64 = 0.0


def valid(samples):
    """Cyclone hands out invalid samples (no data) when a writer leaves: drop them."""
    return [s for s in samples if getattr(s, "sample_info", None) is not None and s.sample_info.valid_data]


def finite(*xs):
    return all(math.isfinite(x) for x in xs)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--odom-agent", default="agent_0")
    ap.add_argument("--risk-agent", default="agent_0")
    ap.add_argument("--cmd-agent", default="agent_1")
    ap.add_argument("--speed", type=float, default=0.5, help="commanded +x speed (m/s)")
    ap.add_argument("--min-travel", type=float, default=0.2, help="required +x travel (m)")
    ap.add_argument("--timeout", type=float, default=30.0, help="seconds")
    ap.add_argument("--domain", type=int, default=0)
    args = ap.parse_args()

    qos = Qos(
        Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(1),
    )
    dp = DomainParticipant(args.domain)
    odom_reader = DataReader(dp, Topic(dp, f"rt/{args.odom_agent}/odom", Odometry), qos=qos)
    risk_reader = DataReader(dp, Topic(dp, f"rt/{args.risk_agent}/risk", RiskState), qos=qos)
    cmd_odom_reader = DataReader(dp, Topic(dp, f"rt/{args.cmd_agent}/odom", Odometry), qos=qos)
    cmd_writer = DataWriter(dp, Topic(dp, f"rt/{args.cmd_agent}/cmd_vel", TwistStamped), qos=qos)

    seen = {"odom": 0, "risk": 0, "cmd_sent": 0, "problems": []}
    last_stamp = None
    first_cmd_pos = None
    cmd_pos = None
    cmd_stamp = Time()
    deadline = time.monotonic() + args.timeout
    moved = False

    def problem(text):
        if text not in seen["problems"]:
            seen["problems"].append(text)

    while time.monotonic() < deadline:
        for s in valid(odom_reader.take(N=64)):
            seen["odom"] += 1
            p = s.pose.pose.position
            v = s.twist.twist.linear
            if s.header.frame_id != "world":
                problem(f"odom frame_id {s.header.frame_id!r}")
            if s.child_frame_id != args.odom_agent:
                problem(f"odom child_frame_id {s.child_frame_id!r}")
            if not finite(p.x, p.y, v.x, v.y) or abs(p.x) > 1e4 or abs(p.y) > 1e4:
                problem(f"odom values insane: {p} {v}")
            stamp = s.header.stamp.sec * 10**9 + s.header.stamp.nanosec
            if last_stamp is not None and stamp < last_stamp:
                problem("odom stamps go backwards")
            last_stamp = stamp
            seen["odom_last"] = [p.x, p.y]
        for s in valid(risk_reader.take(N=64)):
            seen["risk"] += 1
            n = len(s.neighbour_ids)
            if s.name != args.risk_agent:
                problem(f"risk name {s.name!r}")
            if s.status not in (0, 1, 2, 3):
                problem(f"risk status {s.status}")
            if s.allocation not in ("gated", "paper", "equal") or s.split not in ("relclip", "world", "relative"):
                problem(f"risk method {s.allocation!r} / {s.split!r}")
            if any(len(a) != n for a in (s.neighbour_risks, s.neighbour_shares, s.neighbour_bounds, s.neighbour_allowances)):
                problem("risk arrays of different lengths")
            if not all(0.0 <= w <= 1.0 for w in s.neighbour_shares):
                problem(f"risk shares outside [0, 1]: {list(s.neighbour_shares)}")
            if not finite(s.risk, s.command.x, s.command.y, s.nominal.x, s.nominal.y):
                problem("risk values not finite")
            seen["risk_neighbours"] = n
        for s in valid(cmd_odom_reader.take(N=64)):
            cmd_pos = (s.pose.pose.position.x, s.pose.pose.position.y)
            cmd_stamp = s.header.stamp
            if first_cmd_pos is None:
                first_cmd_pos = cmd_pos
        if first_cmd_pos is not None:
            # Answer the newest observation of the commanded agent, as an agent would.
            cmd_writer.write(
                TwistStamped(
                    header=Header(stamp=Time(cmd_stamp.sec, cmd_stamp.nanosec), frame_id="world"),
                    twist=Twist(linear=Vector3(args.speed, 0.0, 0.0)),
                )
            )
            seen["cmd_sent"] += 1
            if cmd_pos[0] - first_cmd_pos[0] >= args.min_travel:
                moved = True
        if moved and seen["odom"] >= 5 and seen["risk"] >= 5:
            break
        time.sleep(0.02)

    if seen["odom"] < 5:
        problem(f"received only {seen['odom']} odometry samples of {args.odom_agent}")
    if seen["risk"] < 5:
        problem(f"received only {seen['risk']} RiskState samples of {args.risk_agent}")
    if first_cmd_pos is None:
        problem(f"no odometry of {args.cmd_agent}")
    elif not moved:
        problem(
            f"{args.cmd_agent} did not follow the Cyclone command: from {first_cmd_pos} to {cmd_pos}"
        )
    seen["cmd_agent_from"] = first_cmd_pos
    seen["cmd_agent_to"] = cmd_pos
    seen["ok"] = not seen["problems"]
    print(json.dumps(seen))
    return 0 if seen["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())

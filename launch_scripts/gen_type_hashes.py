#!/usr/bin/env python3
"""Prints the table of src/ros/type_hash.rs: the ROS 2 type hash (REP 2011, RIHS01) of
every message and service type that riskshare's endpoints announce, read from the type
description files (`share/<pkg>/<msg|srv>/<Type>.json`) that ROS 2's own generator
(rosidl_generator_type_description) wrote: the rclpy wheels' ones in the virtual
environment, and riskshare_msgs' own from launch_scripts/build_msgs_python.sh.

    target/pyenv/bin/python launch_scripts/gen_type_hashes.py \
        target/pyenv/share target/riskshare_msgs_py/share > table.rs

tests/type_hashes.rs checks the committed table against these files.
"""
import json
import os
import sys

# The ROS 2 types riskshare's nodes publish, subscribe or serve, by interface name.
MESSAGES = [
    "builtin_interfaces/msg/Time",
    "diagnostic_msgs/msg/DiagnosticArray",
    "geometry_msgs/msg/AccelStamped",
    "geometry_msgs/msg/TwistStamped",
    "nav_msgs/msg/Odometry",
    "rcl_interfaces/msg/Log",
    "rcl_interfaces/msg/ParameterEvent",
    "riskshare_msgs/msg/AgentSpec",
    "riskshare_msgs/msg/RiskState",
    "rmw_dds_common/msg/ParticipantEntitiesInfo",
    "rosgraph_msgs/msg/Clock",
    "visualization_msgs/msg/MarkerArray",
]
SERVICES = [
    "rcl_interfaces/srv/DescribeParameters",
    "rcl_interfaces/srv/GetParameterTypes",
    "rcl_interfaces/srv/GetParameters",
    "rcl_interfaces/srv/ListParameters",
    "rcl_interfaces/srv/SetParameters",
    "rcl_interfaces/srv/SetParametersAtomically",
]


def type_hash(shares, name, file_of=None):
    """The hash of `name`, from the description file of `file_of` (default: `name`)."""
    pkg, kind, ty = (file_of or name).split("/")
    for share in shares:
        path = os.path.join(share, pkg, kind, ty + ".json")
        if os.path.exists(path):
            with open(path) as f:
                for entry in json.load(f)["type_hashes"]:
                    if entry["type_name"] == name:
                        return entry["hash_string"]
            sys.exit(f"gen_type_hashes: {path} has no hash of {name}")
    sys.exit(f"gen_type_hashes: no {pkg}/{kind}/{ty}.json under {', '.join(shares)}")


def dds_name(name, suffix=""):
    pkg, kind, ty = name.split("/")
    return f"{pkg}::{kind}::dds_::{ty}{suffix}_"


def main():
    shares = sys.argv[1:]
    if not shares:
        sys.exit(__doc__)
    rows = [(dds_name(m), type_hash(shares, m)) for m in MESSAGES]
    for s in SERVICES:
        # rmw_fastrtps announces the request's and the response's own hashes on a
        # service's request and reply topics (a packet capture of rclpy shows it).
        for part in ("_Request", "_Response"):
            rows.append((dds_name(s, part), type_hash(shares, s + part, s)))
    for dds, h in sorted(rows):
        print(f'    ("{dds}", "{h}"),')


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Check a riskshare bag with two independent Python readers, and recompute its
minimum pairwise distance.

1. mcap + mcap-ros2-support: decode EVERY message through the schema text stored in
   the bag and re-encode it through the same text: the bytes must come back identical
   (so the ros2msg text must describe the CDR bytes exactly).
2. rosbags: open the file with rosbags.rosbag2.Reader (which checks the rosbag2
   conventions: ros2 profile, cdr, offered_qos_profiles), register the message types
   from the bag's own definitions and deserialize every message again.

Both readers must agree message for message on the odometry. From the odometry the
script recomputes, per stamp, the smallest centre distance over all pairs of agents
and the smallest |d| - (r_i + r_j) (radii from the spec topics), and prints JSON:

  {"messages": N, "topics": {topic: count}, "types": {topic: type}, "steps": S,
   "min_distance_m": D, "min_margin_m": M}

where each topic's type is the one both readers agree on (e.g.
geometry_msgs/msg/AccelStamped for a double integrator's /<agent>/cmd_accel).

Exit status 0 when every check passes, 1 (with a message on stderr) otherwise.
"""

import itertools
import json
import math
import sys
from collections import defaultdict
from pathlib import Path


def fail(msg):
    print(f"check_bag: {msg}", file=sys.stderr)
    sys.exit(1)


def read_with_mcap(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    # mcap-ros2-support's decoder ignores bytes left over after the last field, so a
    # schema text that misses a field could still "decode". Re-encoding every decoded
    # message through the same schema text and comparing bytes closes that gap.
    from mcap_ros2._dynamic import serialize_dynamic

    encoders = {}

    odom = {}  # (stamp_ns, agent) -> (x, y)
    radius = {}
    topics = defaultdict(int)
    total = 0
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        if header.profile != "ros2":
            fail(f"header profile is {header.profile!r}, not 'ros2'")
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            fail("no summary statistics (the bag was not finished)")
        for schema in summary.schemas.values():
            if schema.encoding != "ros2msg":
                fail(f"schema {schema.name} has encoding {schema.encoding!r}")
        live = any(c.topic.endswith(("/cmd_vel_applied", "/cmd_accel_applied"))
                   for c in summary.channels.values())
        types = {c.topic: summary.schemas[c.schema_id].name
                 for c in summary.channels.values()}
        for channel in summary.channels.values():
            if channel.message_encoding != "cdr":
                fail(f"{channel.topic}: message encoding {channel.message_encoding!r}")
            qos = channel.metadata.get("offered_qos_profiles")
            if not qos:
                fail(f"{channel.topic}: no offered_qos_profiles")
            for key in ("history", "depth", "reliability", "durability", "deadline",
                        "lifespan", "liveliness", "liveliness_lease_duration",
                        "avoid_ros_namespace_conventions"):
                if f"{key}:" not in qos:
                    fail(f"{channel.topic}: offered_qos_profiles lacks {key}")
        for schema, channel, message, ros_msg in reader.iter_decoded_messages():
            total += 1
            topics[channel.topic] += 1
            if schema.id not in encoders:
                encoders[schema.id] = serialize_dynamic(schema.name, schema.data.decode())[
                    schema.name
                ]
            if bytes(encoders[schema.id](ros_msg)) != bytes(message.data):
                fail(f"{channel.topic}: message {message.sequence} does not re-encode to "
                     "its own bytes through the schema text")
            stamp = None
            if hasattr(ros_msg, "header"):
                stamp = ros_msg.header.stamp.sec * 10**9 + ros_msg.header.stamp.nanosec
            elif schema.name == "rosgraph_msgs/msg/Clock":
                stamp = ros_msg.clock.sec * 10**9 + ros_msg.clock.nanosec
            # What the recorder published itself (odometry, /clock, the simulator's applied
            # commands and diagnostics) is logged at its own stamp. What it received from
            # the agents (live recordings: cmd_vel or cmd_accel, risk) is logged at the sim
            # time it arrived, never before the stamp it answers; specs carry their
            # publication time.
            received = live and channel.topic.endswith(("/cmd_vel", "/cmd_accel", "/risk"))
            if schema.name == "riskshare_msgs/msg/AgentSpec" and live:
                stamp = None
            if stamp is not None and received:
                if stamp > message.log_time:
                    fail(f"{channel.topic}: answers stamp {stamp}, logged earlier at "
                         f"{message.log_time}")
            elif stamp is not None and stamp != message.log_time:
                fail(f"{channel.topic}: stamp {stamp} != log time {message.log_time}")
            if schema.name == "nav_msgs/msg/Odometry":
                p = ros_msg.pose.pose.position
                odom[(message.log_time, ros_msg.child_frame_id)] = (p.x, p.y)
            elif schema.name == "riskshare_msgs/msg/AgentSpec":
                radius[ros_msg.name] = ros_msg.radius
        counted = summary.statistics.message_count
        if counted != total:
            fail(f"statistics count {counted} messages, decoded {total}")
    return odom, radius, dict(topics), types, total


def read_with_rosbags(path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    store = get_typestore(Stores.EMPTY)
    odom = {}
    types_rb = {}
    total = 0
    with Reader(Path(path)) as reader:
        types = {}
        for conn in reader.connections:
            if conn.ext.serialization_format != "cdr":
                fail(f"rosbags: {conn.topic} is {conn.ext.serialization_format}")
            if not conn.ext.offered_qos_profiles:
                fail(f"rosbags: {conn.topic} has no offered QoS profile")
            types_rb[conn.topic] = conn.msgtype
            # The bag's own (ros2msg) definition, dependencies included.
            sections = conn.msgdef.data.split("=" * 80 + "\n")
            name = conn.msgtype
            for i, text in enumerate(sections):
                if i > 0:
                    first, _, text = text.partition("\n")
                    name = first.removeprefix("MSG: ").strip()
                    pkg, _, leaf = name.partition("/")
                    name = f"{pkg}/msg/{leaf}" if "/msg/" not in name else name
                types.update(get_types_from_msg(text, name))
        store.register(types)
        for conn, stamp, raw in reader.messages():
            total += 1
            msg = store.deserialize_cdr(raw, conn.msgtype)
            if conn.msgtype == "nav_msgs/msg/Odometry":
                p = msg.pose.pose.position
                odom[(stamp, msg.child_frame_id)] = (p.x, p.y)
        if reader.message_count != total:
            fail(f"rosbags: metadata says {reader.message_count} messages, read {total}")
    return odom, types_rb, total


def main():
    if len(sys.argv) != 2:
        print("usage: check_bag.py BAG.mcap", file=sys.stderr)
        sys.exit(2)
    path = sys.argv[1]
    odom, radius, topics, types, total = read_with_mcap(path)
    odom_rb, types_rb, total_rb = read_with_rosbags(path)
    if total_rb != total:
        fail(f"mcap read {total} messages, rosbags {total_rb}")
    if types_rb != types:
        fail(f"mcap and rosbags see different topic types: {types} vs {types_rb}")
    if odom_rb != odom:
        fail("mcap and rosbags decode different odometry")
    by_stamp = defaultdict(dict)
    for (stamp, agent), xy in odom.items():
        by_stamp[stamp][agent] = xy
    min_d = math.inf
    min_margin = math.inf
    for agents in by_stamp.values():
        for (a, pa), (b, pb) in itertools.combinations(sorted(agents.items()), 2):
            d = math.hypot(pa[0] - pb[0], pa[1] - pb[1])
            min_d = min(min_d, d)
            if a in radius and b in radius:
                min_margin = min(min_margin, d - (radius[a] + radius[b]))
    print(json.dumps({
        "messages": total,
        "topics": topics,
        "types": types,
        "steps": len(by_stamp),
        "min_distance_m": min_d if math.isfinite(min_d) else None,
        "min_margin_m": min_margin if math.isfinite(min_margin) else None,
    }, sort_keys=True))


if __name__ == "__main__":
    main()

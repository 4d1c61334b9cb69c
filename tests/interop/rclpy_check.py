#!/usr/bin/env python3
"""riskshare's ROS 2 graph as real rclpy (rmw_fastrtps_cpp) sees it.

Started together with a riskshare run (simulator + agents), it

  1. echoes every agent's `odom` (nav_msgs/Odometry, reliable), the agents' `cmd_vel`
     (geometry_msgs/TwistStamped) and `/clock` (rosgraph_msgs/Clock, best effort, as
     rclcpp's ClockQoS), and, when riskshare_msgs for Python is importable, `spec`
     (transient local: it must arrive although it was published before we joined) and
     `risk`;
  2. checks the graph: every riskshare node by name, every topic with exactly the one
     type riskshare gives it (`/clock` included), and no endpoint of a riskshare topic
     left to `_CREATED_BY_BARE_DDS_APP_` (rclpy never learnt which node owns it), and
     every riskshare endpoint announcing the ROS 2 type hash of its type (REP 2011), as
     the type description files of the installed packages give it;
  3. with --params, lists, gets and sets an agent's parameters through rcl_interfaces
     services, and checks that a bad value is refused with a reason.

Run it inside a network namespace with only loopback and
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (see run_rclpy_check.sh). Prints one JSON line;
exits 0 when every check passed.
"""

import argparse
import json
import math
import sys
import time

import rclpy
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from rclpy.qos import (
    DurabilityPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rosgraph_msgs.msg import Clock

try:
    from riskshare_msgs.msg import AgentSpec, RiskState

    HAVE_MSGS = True
except ImportError:
    HAVE_MSGS = False

BARE = "_CREATED_BY_BARE_DDS_APP_"


def expected_hash(ros_type):
    """`RIHS01_...` of `pkg/msg/Type` from the package's type description file."""
    from ament_index_python.packages import get_package_share_directory

    pkg, kind, ty = ros_type.split("/")
    path = f"{get_package_share_directory(pkg)}/{kind}/{ty}.json"
    with open(path) as f:
        for entry in json.load(f)["type_hashes"]:
            if entry["type_name"] == ros_type:
                return entry["hash_string"]
    raise LookupError(f"{path} has no hash of {ros_type}")


def hash_string(h):
    """rclpy's TypeHash as `RIHS01_<hex>` (or `INVALID`)."""
    if h.version <= 0:
        return "INVALID"
    return f"RIHS{h.version:02d}_{h.value.hex()}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, required=True, help="agents agent_0..agent_{n-1}")
    ap.add_argument("--sim-node", default="riskshare_sim")
    ap.add_argument("--duration", type=float, default=8.0, help="seconds to listen")
    ap.add_argument("--graph-timeout", type=float, default=10.0,
                    help="seconds the graph may take to become complete")
    ap.add_argument("--until-complete", action="store_true",
                    help="stop listening as soon as the graph is complete and every topic "
                         "has delivered a message, instead of after --duration")
    ap.add_argument("--params", default="", help="agent whose parameters to exercise")
    ap.add_argument("--ready-file", default="",
                    help="write this file once rclpy's node and all its readers exist")
    ap.add_argument("--require-msgs", action="store_true",
                    help="fail when riskshare_msgs for Python is not importable")
    args = ap.parse_args()
    if args.require_msgs and not HAVE_MSGS:
        print(json.dumps({"ok": False, "error": "riskshare_msgs is not importable"}))
        return 1

    rclpy.init()
    node = rclpy.create_node("rclpy_check")
    agents = [f"agent_{k}" for k in range(args.agents)]
    counts = {}
    problems = []

    def counter(key, check=None):
        counts.setdefault(key, 0)

        def cb(msg):
            if check is not None:
                err = check(msg)
                if err:
                    problems.append(f"{key}: {err}")
                    return
            counts[key] += 1

        return cb

    def odom_check(name):
        def check(m):
            p = m.pose.pose.position
            if m.header.frame_id != "world" or m.child_frame_id != name:
                return f"frames {m.header.frame_id!r} / {m.child_frame_id!r}"
            if not all(math.isfinite(v) for v in (p.x, p.y, m.twist.twist.linear.x)):
                return "non-finite state"
            return None

        return check

    # Deep enough for a whole lockstep run (152 steps of swap6, published in about half
    # a second): the callbacks of one Python thread can fall behind that burst, and a
    # shallower history would drop the oldest samples unseen.
    reliable = QoSProfile(depth=1000)
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         reliability=ReliabilityPolicy.RELIABLE)
    subs = []
    for a in agents:
        subs.append(node.create_subscription(
            Odometry, f"/{a}/odom", counter(f"odom:{a}", odom_check(a)), reliable))
        subs.append(node.create_subscription(
            TwistStamped, f"/{a}/cmd_vel", counter(f"cmd_vel:{a}"), reliable))
        if HAVE_MSGS:
            subs.append(node.create_subscription(
                AgentSpec, f"/{a}/spec", counter(f"spec:{a}"), latched))
            subs.append(node.create_subscription(
                RiskState, f"/{a}/risk", counter(f"risk:{a}"), reliable))
    subs.append(node.create_subscription(
        Clock, "/clock", counter("clock"), qos_profile_sensor_data))
    if args.ready_file:
        # Once rclpy's participant and every reader exist (a tool already listening).
        with open(args.ready_file, "w") as f:
            f.write("ready\n")

    expected_types = {"/clock": ["rosgraph_msgs/msg/Clock"]}
    for a in agents:
        expected_types[f"/{a}/odom"] = ["nav_msgs/msg/Odometry"]
        expected_types[f"/{a}/cmd_vel"] = ["geometry_msgs/msg/TwistStamped"]
        expected_types[f"/{a}/spec"] = ["riskshare_msgs/msg/AgentSpec"]
        expected_types[f"/{a}/risk"] = ["riskshare_msgs/msg/RiskState"]
    expected_nodes = set(agents) | {args.sim_node}
    hashes = {t: expected_hash(ty[0]) for t, ty in expected_types.items()
              if HAVE_MSGS or not ty[0].startswith("riskshare_msgs/")}

    def graph_state():
        names = {n for n, _ns in node.get_node_names_and_namespaces()}
        topics = dict(node.get_topic_names_and_types())
        missing_nodes = sorted(expected_nodes - names)
        wrong_types = {t: topics.get(t) for t, ty in expected_types.items()
                       if topics.get(t) != ty}
        bare, wrong_hashes = [], {}
        for t in expected_types:
            infos = node.get_publishers_info_by_topic(t) + node.get_subscriptions_info_by_topic(t)
            bare += [t for i in infos if i.node_name == BARE]
            for i in infos:
                got = hash_string(i.topic_type_hash)
                if i.node_name != node.get_name() and t in hashes and got != hashes[t]:
                    wrong_hashes[f"{t} ({i.node_name})"] = got
        return missing_nodes, wrong_types, sorted(set(bare)), wrong_hashes

    start = time.monotonic()
    graph_ok_at = None
    state = graph_state()
    while time.monotonic() - start < max(args.duration, args.graph_timeout):
        rclpy.spin_once(node, timeout_sec=0.05)
        if graph_ok_at is None:
            state = graph_state()
            if not any(state):
                graph_ok_at = time.monotonic() - start
        if graph_ok_at is not None and time.monotonic() - start >= args.duration:
            break
        if graph_ok_at is not None and args.until_complete and all(counts.values()):
            break

    report = {"counts": counts, "have_msgs": HAVE_MSGS,
              "graph_complete_after_s": graph_ok_at}
    if graph_ok_at is None:
        missing_nodes, wrong_types, bare, wrong_hashes = state
        report.update(missing_nodes=missing_nodes, wrong_types=wrong_types, bare=bare,
                      wrong_hashes=dict(list(wrong_hashes.items())[:10]))
        problems.append("graph never complete")
    for key, n in counts.items():
        if n == 0:
            problems.append(f"nothing on {key}")

    if args.params:
        report["params"] = exercise_params(node, args.params, problems)

    report["problems"] = problems[:20]
    report["ok"] = not problems
    print(json.dumps(report))
    node.destroy_node()
    rclpy.shutdown()
    return 0 if report["ok"] else 1


def call(node, srv_type, name, request, timeout=5.0):
    client = node.create_client(srv_type, name)
    if not client.wait_for_service(timeout_sec=timeout):
        return None
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    node.destroy_client(client)
    return future.result()


def exercise_params(node, agent, problems):
    out = {}
    listed = call(node, ListParameters, f"/{agent}/list_parameters", ListParameters.Request())
    if listed is None:
        problems.append("list_parameters: no reply")
        return out
    out["names"] = sorted(listed.result.names)
    for needed in ("alpha", "allocation", "gamma"):
        if needed not in listed.result.names:
            problems.append(f"parameter {needed} not listed")
    got = call(node, GetParameters, f"/{agent}/get_parameters",
               GetParameters.Request(names=["alpha"]))
    if got is None or len(got.values) != 1 or got.values[0].type != ParameterType.PARAMETER_DOUBLE:
        problems.append(f"get alpha: {got}")
        return out
    out["alpha"] = got.values[0].double_value

    def set_one(name, value):
        p = Parameter(name=name, value=value)
        return call(node, SetParameters, f"/{agent}/set_parameters",
                    SetParameters.Request(parameters=[p]))

    ok = set_one("allocation", ParameterValue(type=ParameterType.PARAMETER_STRING,
                                              string_value="equal"))
    if ok is None or not ok.results or not ok.results[0].successful:
        problems.append(f"set allocation=equal refused: {ok}")
    back = call(node, GetParameters, f"/{agent}/get_parameters",
                GetParameters.Request(names=["allocation"]))
    if back is None or back.values[0].string_value != "equal":
        problems.append(f"allocation did not change: {back}")
    bad = set_one("alpha", ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                          double_value=1.5))
    if bad is None or not bad.results or bad.results[0].successful:
        problems.append(f"alpha=1.5 was not refused: {bad}")
    else:
        out["refused_reason"] = bad.results[0].reason
        if not bad.results[0].reason:
            problems.append("alpha=1.5 refused without a reason")
    return out


if __name__ == "__main__":
    sys.exit(main())

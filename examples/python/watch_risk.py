#!/usr/bin/env python3
"""Prints each agent's risk and responsibility shares live, from /<agent>/risk.

One line per RiskState: stamp, agent, its risk R_i, the method it ran (allocation), its
QP status, and its share towards each neighbour in its neighbourhood (w_ij: the part of
the pair's constraint it takes on). Agents are found in the ROS graph (every topic named
/<agent>/risk of type riskshare_msgs/msg/RiskState) unless --agents names them.
--count N exits after N lines (for scripts and tests); --json prints JSON lines instead.

Needs riskshare_msgs for Python (launch_scripts/build_msgs_python.sh, then
`. target/riskshare_msgs_py/setup.sh`).
"""

import argparse
import json
import sys
import time

import rclpy
from rclpy.qos import QoSProfile
from riskshare_msgs.msg import RiskState

STATUS = {RiskState.STATUS_OPTIMAL: "optimal", RiskState.STATUS_RELAXED: "relaxed",
          RiskState.STATUS_STALE: "stale", RiskState.STATUS_RELAXED_ALL: "relaxed_all"}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", nargs="*", help="agent names (default: found in the graph)")
    ap.add_argument("--count", type=int, default=0, help="exit after this many lines")
    ap.add_argument("--discover", type=float, default=3.0,
                    help="seconds to look for /<agent>/risk topics in the graph")
    ap.add_argument("--timeout", type=float, default=0.0,
                    help="exit after this many seconds (0: never)")
    ap.add_argument("--json", action="store_true", help="JSON lines")
    args = ap.parse_args()

    rclpy.init()
    node = rclpy.create_node("riskshare_watch")
    agents = list(args.agents or [])
    start = time.monotonic()
    while not agents and time.monotonic() - start < args.discover:
        rclpy.spin_once(node, timeout_sec=0.1)
        agents = sorted(t.split("/")[1] for t, types in node.get_topic_names_and_types()
                        if t.endswith("/risk") and t.count("/") == 2
                        and "riskshare_msgs/msg/RiskState" in types)
    if not agents:
        print("watch_risk: no /<agent>/risk topic found; is a run going?", file=sys.stderr)
        return 1
    printed = {"n": 0}

    def on_risk(msg: RiskState) -> None:
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        shares = dict(zip(msg.neighbour_ids, msg.neighbour_shares))
        if args.json:
            print(json.dumps({"t": t, "agent": msg.name, "risk": msg.risk,
                              "allocation": msg.allocation,
                              "status": STATUS.get(msg.status, msg.status),
                              "shares": shares}), flush=True)
        else:
            parts = " ".join(f"{k}:{v:.2f}" for k, v in shares.items())
            print(f"{t:8.2f}  {msg.name:<10} R={msg.risk:8.4f}  {msg.allocation or '-':<7} "
                  f"{STATUS.get(msg.status, msg.status):<8} {parts}", flush=True)
        printed["n"] += 1

    for a in agents:
        node.create_subscription(RiskState, f"/{a}/risk", on_risk, QoSProfile(depth=10))
    try:
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.1)
            if args.count and printed["n"] >= args.count:
                break
            if args.timeout and time.monotonic() - start > args.timeout:
                break
    except KeyboardInterrupt:
        pass
    node.destroy_node()
    rclpy.shutdown()
    return 0 if printed["n"] > 0 else 1


if __name__ == "__main__":
    sys.exit(main())

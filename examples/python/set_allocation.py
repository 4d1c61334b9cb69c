#!/usr/bin/env python3
"""Switches the share rule (`allocation`) of a running riskshare agent.

    set_allocation.py agent_0 equal        # or gated, paper

Calls the agent's /<agent>/set_parameters service (rcl_interfaces/srv/SetParameters),
prints whether the agent accepted the value and, if not, its reason, and exits 0 only
when it was accepted. The agent's next RiskState names the new rule. The same works for
every agent parameter (docs/ros.md, "Agent parameters"): see --name.
"""

import argparse
import sys

import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("agent", help="e.g. agent_0")
    ap.add_argument("value", help="gated, paper or equal (or the value of --name)")
    ap.add_argument("--name", default="allocation", help="the parameter (a string one)")
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the agent")
    args = ap.parse_args()

    rclpy.init()
    node = rclpy.create_node("riskshare_set_allocation")
    client = node.create_client(SetParameters, f"/{args.agent}/set_parameters")
    if not client.wait_for_service(timeout_sec=args.timeout):
        print(f"set_allocation: no /{args.agent}/set_parameters service within "
              f"{args.timeout} s; is the agent running?", file=sys.stderr)
        return 2
    value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=args.value)
    future = client.call_async(SetParameters.Request(
        parameters=[Parameter(name=args.name, value=value)]))
    rclpy.spin_until_future_complete(node, future, timeout_sec=args.timeout)
    reply = future.result()
    node.destroy_node()
    rclpy.shutdown()
    if reply is None or not reply.results:
        print(f"set_allocation: no reply from /{args.agent}", file=sys.stderr)
        return 2
    result = reply.results[0]
    if result.successful:
        print(f"{args.agent}: {args.name} = {args.value}")
        return 0
    print(f"{args.agent}: refused {args.name} = {args.value}: {result.reason}", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())

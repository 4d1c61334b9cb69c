#!/usr/bin/env python3
"""An rclpy agent that stands in for one riskshare agent (move-to-goal, no safety layer).

It speaks the agent side of riskshare's protocol (docs/ros.md), which is what a
third-party robot needs to join a run:

- publishes its specification once on /<name>/spec (riskshare_msgs/AgentSpec, reliable,
  transient local), so that the riskshare agents see its radius and noise;
- subscribes to every agent's odometry (/<agent>/odom, nav_msgs/Odometry, --agents): a
  lockstep simulator starts only once every odometry topic has a reader in every agent;
- for every odometry sample of its own, answers with
  /<name>/cmd_vel (geometry_msgs/TwistStamped) and /<name>/risk (riskshare_msgs/RiskState),
  both stamped with the odometry's stamp: a lockstep simulator integrates step k once it
  has both, stamped k, from every agent. Its RiskState names no method (`allocation` is
  empty): it reports the command and its nominal (the same here), zero risk and no
  neighbours, and `riskshare report` does not try to recompute its decisions.

The command is move-to-goal, `u = k (goal - x)` clipped to `u_max` in norm: it ignores
everyone else, as a non-cooperative robot would; the riskshare agents around it keep
the distance. Waits for its first odometry as long as it takes, then exits when its
odometry has been silent for --exit-after seconds (as riskshare-agent does).

Needs riskshare_msgs for Python (launch_scripts/build_msgs_python.sh, then
`. target/riskshare_msgs_py/setup.sh`).
"""

import argparse
import math
import sys
import time

import rclpy
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from riskshare_msgs.msg import AgentSpec, RiskState


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--name", required=True, help="the agent it replaces, e.g. agent_5")
    ap.add_argument("--agents", nargs="+", required=True,
                    help="every agent of the run (its own name included)")
    ap.add_argument("--goal", type=float, nargs=2, required=True, metavar=("X", "Y"))
    ap.add_argument("--gain", type=float, default=1.0, help="move-to-goal gain (1/s)")
    ap.add_argument("--u-max", type=float, default=1.0, help="speed bound (m/s)")
    ap.add_argument("--radius", type=float, default=0.4, help="m")
    ap.add_argument("--gamma", type=float, default=1.0, help="its CBF gain, as announced (1/s)")
    ap.add_argument("--noise-var", type=float, default=1e-4,
                    help="variance (m/s)^2 of each axis of its motion noise, as announced")
    ap.add_argument("--exit-after", type=float, default=5.0,
                    help="exit after this many seconds without own odometry, counted from "
                         "the first one")
    args = ap.parse_args()
    for what, v in (("--gain", args.gain), ("--u-max", args.u_max), ("--radius", args.radius),
                    ("--gamma", args.gamma), ("--exit-after", args.exit_after)):
        if not (math.isfinite(v) and v > 0):
            ap.error(f"{what} must be finite and > 0, got {v}")
    if not (math.isfinite(args.noise_var) and args.noise_var >= 0):
        ap.error(f"--noise-var must be finite and >= 0, got {args.noise_var}")

    rclpy.init()
    node = rclpy.create_node(args.name)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    spec_pub = node.create_publisher(AgentSpec, f"/{args.name}/spec", latched)
    cmd_pub = node.create_publisher(TwistStamped, f"/{args.name}/cmd_vel", QoSProfile(depth=10))
    risk_pub = node.create_publisher(RiskState, f"/{args.name}/risk", QoSProfile(depth=10))

    spec = AgentSpec()
    spec.name = args.name
    spec.radius = args.radius
    spec.gamma = args.gamma
    spec.u_max = args.u_max
    spec.noise_mean = [0.0, 0.0]
    spec.noise_cov = [args.noise_var, 0.0, 0.0, args.noise_var]
    spec.dynamics = AgentSpec.SINGLE_INTEGRATOR
    spec_pub.publish(spec)

    state = {"last": None, "steps": 0}

    def on_odom(msg: Odometry) -> None:
        p = msg.pose.pose.position
        ux, uy = args.gain * (args.goal[0] - p.x), args.gain * (args.goal[1] - p.y)
        norm = math.hypot(ux, uy)
        if norm > args.u_max:
            ux, uy = ux * args.u_max / norm, uy * args.u_max / norm
        cmd = TwistStamped()
        cmd.header.stamp = msg.header.stamp
        cmd.header.frame_id = "world"
        cmd.twist.linear.x, cmd.twist.linear.y = ux, uy
        cmd_pub.publish(cmd)
        risk = RiskState()
        risk.header.stamp = msg.header.stamp
        risk.header.frame_id = "world"
        risk.name = args.name
        risk.nominal.x, risk.nominal.y = ux, uy
        risk.command.x, risk.command.y = ux, uy
        risk.status = RiskState.STATUS_OPTIMAL
        risk_pub.publish(risk)
        state["last"] = time.monotonic()
        state["steps"] += 1

    if args.name not in args.agents:
        ap.error(f"--agents must include its own name {args.name}")
    for a in args.agents:
        # Only its own odometry drives it; the others' readers are part of the protocol.
        cb = on_odom if a == args.name else (lambda _msg: None)
        node.create_subscription(Odometry, f"/{a}/odom", cb, QoSProfile(depth=10))
    try:
        # No deadline before the first odometry: discovery on a loaded host can take
        # longer than --exit-after, and the simulator waits for every agent.
        while rclpy.ok() and (state["last"] is None
                              or time.monotonic() - state["last"] < args.exit_after):
            rclpy.spin_once(node, timeout_sec=0.05)
    except KeyboardInterrupt:
        pass
    print(f"{args.name}: answered {state['steps']} odometry samples", file=sys.stderr)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

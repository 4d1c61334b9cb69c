"""ROS 2 launch file: the riskshare simulator and one agent node per scenario agent.

    ros2 launch launch_scripts/riskshare.launch.py scenario:=scenarios/swap6.toml \
        mode:=lockstep controller:=risk seed:=1 [pin_cpus:=true] \
        [allocation:=gated|paper|equal] [split:=relclip|world|relative]

`controller:=risk` runs every agent with the scenario's share rule (gated by default),
`controller:=equal` with shares 1/2; `allocation:=` and `split:=` override the scenario's
rule and split for every agent (empty: the scenario's).

The binaries are the release builds of this repository (`cargo build --release`), or
set `bin_dir:=...`. Agent names come from `riskshare-sim --list-agents`. The
simulator prints the JSON summary on stdout when the run ends; the launch shuts down
with it. `pin_cpus:=true` pins each process to one CPU round robin (`taskset -c`), as
`launch.sh --pin-cpus` does: the simulator on the first allowed CPU, agent k on the
(k+1)-th modulo their number.
"""

import os
import subprocess

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.actions import ExecuteProcess
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration

HERE = os.path.dirname(os.path.abspath(__file__))


def _nodes(context, *args, **kwargs):
    scenario = LaunchConfiguration("scenario").perform(context)
    mode = LaunchConfiguration("mode").perform(context)
    controller = LaunchConfiguration("controller").perform(context)
    if controller not in ("risk", "equal"):
        raise ValueError(f"controller must be risk or equal (the agents are decentralized), got {controller!r}")
    method = ["--allocation", "equal"] if controller == "equal" else []
    for key in ("allocation", "split"):
        value = LaunchConfiguration(key).perform(context)
        if value:
            method += [f"--{key}", value]
    seed = LaunchConfiguration("seed").perform(context)
    bin_dir = LaunchConfiguration("bin_dir").perform(context)
    pin = LaunchConfiguration("pin_cpus").perform(context).lower() in ("1", "true", "yes")
    cpus = sorted(os.sched_getaffinity(0))

    def prefix(i):
        return f"taskset -c {cpus[i % len(cpus)]}" if pin else None
    common = ["--scenario", scenario]
    if seed:
        common += ["--seed", seed]
    sim_bin = os.path.join(bin_dir, "riskshare-sim")
    agent_bin = os.path.join(bin_dir, "riskshare-agent")
    names = subprocess.run(
        [sim_bin, *common, "--list-agents"], check=True, capture_output=True, text=True
    ).stdout.split()
    sim = ExecuteProcess(
        cmd=[sim_bin, *common, "--mode", mode, "--controller", controller],
        name="riskshare_sim",
        output="screen",
        prefix=prefix(0),
    )
    agents = [
        ExecuteProcess(
            cmd=[agent_bin, *common, "--name", n, "--mode", mode, *method],
            name=n,
            output="screen",
            prefix=prefix(k + 1),
        )
        for k, n in enumerate(names)
    ]
    done = RegisterEventHandler(
        OnProcessExit(target_action=sim, on_exit=[EmitEvent(event=Shutdown(reason="simulation finished"))])
    )
    return [sim, *agents, done]


def generate_launch_description():
    return LaunchDescription(
        [
            DeclareLaunchArgument("scenario", default_value=os.path.join(HERE, "..", "scenarios", "swap6.toml")),
            DeclareLaunchArgument("mode", default_value="lockstep"),
            DeclareLaunchArgument("controller", default_value="risk"),
            DeclareLaunchArgument("allocation", default_value=""),
            DeclareLaunchArgument("split", default_value=""),
            DeclareLaunchArgument("seed", default_value=""),
            DeclareLaunchArgument("pin_cpus", default_value="false"),
            DeclareLaunchArgument("bin_dir", default_value=os.path.join(HERE, "..", "target", "release")),
            OpaqueFunction(function=_nodes),
        ]
    )

#!/usr/bin/env python3
"""Check of riskshare_msgs as built for real rclpy by launch_scripts/build_msgs_python.sh.

With the generated package sourced (. target/riskshare_msgs_py/setup.sh), it

  1. imports riskshare_msgs.msg.AgentSpec and RiskState and compares each one's fields
     (names, order, types) and constants with msgs/msg/*.msg;
  2. constructs one of each with every field set to a value other than its default;
  3. round-trips each through rclpy.serialization.serialize_message /
     deserialize_message (the rmw's CDR) and checks the result equals the original;
     where rosbags is importable (target/pyenv has it), also decodes rclpy's bytes with
     rosbags' own CDR code from the .msg text, and decodes rosbags' encoding with rclpy;
  4. unless --no-dds: publishes a RiskState (reliable) and an AgentSpec (transient
     local, published before the subscription exists) between two rclpy nodes in this
     process and checks what arrives equals what was sent.

Step 4 creates DDS participants, so it runs only inside a private network namespace
that has nothing but loopback, with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and
RMW_IMPLEMENTATION=rmw_fastrtps_cpp; otherwise it refuses (exit 2). Run as root:

  unshare -n bash -c 'ip link set lo up; . target/riskshare_msgs_py/setup.sh;
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST RMW_IMPLEMENTATION=rmw_fastrtps_cpp
    python3 tests/interop/rclpy_msgs_check.py'

Steps 1-3 alone (no participant, no traffic): python3 tests/interop/rclpy_msgs_check.py --no-dds
Prints one JSON line with what it checked, then "rclpy_msgs_check: N passed, N failed";
exits 0 when every check passed.
"""

import argparse
import json
import os
import re
import socket
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PRIMITIVES = {
    "bool": "boolean", "byte": "octet", "char": "uint8",
    "float32": "float", "float64": "double",
    "int8": "int8", "uint8": "uint8", "int16": "int16", "uint16": "uint16",
    "int32": "int32", "uint32": "uint32", "int64": "int64", "uint64": "uint64",
    "string": "string", "wstring": "wstring",
}
# The package of a .msg file's own types: a bare name (no '/') is one of these, Header
# being std_msgs's by ROS convention.
PACKAGE = "riskshare_msgs"


def parse_msg(path):
    """Fields [(name, type)] and constants {name: (type, value)} of a .msg file."""
    fields, constants = [], {}
    for raw in path.read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        typ, rest = line.split(None, 1)
        if "=" in rest:
            name, value = (s.strip() for s in rest.split("=", 1))
            constants[name] = (typ, value)
        else:
            fields.append((rest.split()[0], typ))
    return fields, constants


def rosidl_type(msg_type):
    """The string get_fields_and_field_types() gives for a .msg field type."""
    m = re.fullmatch(r"([\w/]+)(<=\d+)?(\[(<=)?(\d*)\])?", msg_type)
    if not m:
        raise ValueError(f"unparsed .msg type {msg_type!r}")
    base, strbound, array, upper, size = m.groups()
    if base in PRIMITIVES:
        t = PRIMITIVES[base] + (f"<{strbound[2:]}>" if strbound else "")
    elif "/" in base:
        t = base
    elif base == "Header":
        t = "std_msgs/Header"
    else:
        t = f"{PACKAGE}/{base}"
    if array is None:
        return t
    if upper:
        return f"sequence<{t}, {size}>"
    if size:
        return f"{t}[{size}]"
    return f"sequence<{t}>"


class Values:
    """Distinct non-default values, one per call, for a .msg field type."""

    def __init__(self):
        self.n = 0

    def next(self):
        self.n += 1
        return self.n

    def scalar(self, base):
        from builtin_interfaces.msg import Time
        from geometry_msgs.msg import Vector3
        from std_msgs.msg import Header
        k = self.next()
        if base == "bool":
            return True
        if base in ("float32", "float64"):
            return k + 0.25
        if base in ("string", "wstring"):
            return f"v{k}"
        if base in PRIMITIVES:
            return k % 100 + 1
        if base in ("Header", "std_msgs/Header"):
            return Header(stamp=Time(sec=1000 + k, nanosec=k * 1000), frame_id=f"frame{k}")
        if base == "builtin_interfaces/Time":
            return Time(sec=2000 + k, nanosec=k * 7)
        if base == "geometry_msgs/Vector3":
            return Vector3(x=k + 0.5, y=-(k + 0.75), z=0.125 * k)
        raise ValueError(f"no value for type {base}")

    def field(self, msg_type):
        m = re.fullmatch(r"([\w/]+)(?:<=\d+)?(?:\[(?:<=)?(\d*)\])?", msg_type)
        base, size = m.group(1), m.group(2)
        if "[" not in msg_type:
            return self.scalar(base)
        n = int(size) if size else 3
        return [self.scalar(base) for _ in range(n)]


def same(a, b):
    """Equality that treats lists, array.array (sequences of numbers) and numpy arrays
    (fixed-size arrays of numbers) alike."""
    import array
    import numpy
    if isinstance(a, (array.array, numpy.ndarray)) or isinstance(b, (array.array, numpy.ndarray)):
        return list(a) == list(b)
    if hasattr(a, "get_fields_and_field_types"):
        return type(a) is type(b) and all(
            same(getattr(a, f), getattr(b, f)) for f in a.get_fields_and_field_types())
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a == b


def like_rosbags(ours, theirs):
    """Compare an rclpy message with the rosbags object decoded from its bytes."""
    if hasattr(ours, "get_fields_and_field_types"):
        return all(like_rosbags(getattr(ours, f), getattr(theirs, f))
                   for f in ours.get_fields_and_field_types())
    if hasattr(ours, "__len__") and not isinstance(ours, str):
        return len(ours) == len(theirs) and all(like_rosbags(x, y) for x, y in zip(ours, theirs))
    return ours == theirs


class Checks:
    def __init__(self):
        self.passed, self.failed, self.report = 0, 0, {}

    def check(self, name, ok, detail=""):
        if ok:
            self.passed += 1
        else:
            self.failed += 1
            print(f"rclpy_msgs_check: FAIL {name}: {detail}", file=sys.stderr)
        self.report[name] = bool(ok)


def offline_checks(checks, msg_dir):
    from rclpy.serialization import deserialize_message, serialize_message
    import riskshare_msgs.msg as rmsg

    built = {}
    values = Values()
    for name in ("AgentSpec", "RiskState"):
        cls = getattr(rmsg, name)
        fields, constants = parse_msg(msg_dir / f"{name}.msg")
        want = [(f, rosidl_type(t)) for f, t in fields]
        got = list(cls.get_fields_and_field_types().items())
        checks.check(f"{name}.fields", got == want, f"generated {got} != .msg {want}")
        bad = [c for c, (_, v) in constants.items() if getattr(cls, c, None) != int(v)]
        checks.check(f"{name}.constants", not bad, f"constants differ: {bad}")

        kwargs = {f: values.field(t) for f, t in fields}
        try:
            # check_fields: refuse unknown keywords and check each value's type and range.
            msg = cls(check_fields=True, **kwargs)
        except (AssertionError, TypeError, ValueError) as e:
            checks.check(f"{name}.construct", False, f"{type(e).__name__}: {e}")
            continue
        default = cls()
        unset = [f for f in kwargs if not same(getattr(msg, f), kwargs[f])]
        at_default = [f for f in kwargs if same(getattr(msg, f), getattr(default, f))]
        checks.check(f"{name}.construct", not unset and not at_default,
                     f"not as given: {unset}; still default: {at_default}")

        raw = serialize_message(msg)
        back = deserialize_message(raw, cls)
        checks.check(f"{name}.roundtrip", back == msg and same(back, msg),
                     f"{back} != {msg}")
        checks.check(f"{name}.cdr_header", raw[:2] == b"\x00\x01", f"encapsulation {raw[:4]!r}")
        checks.report[f"{name}.bytes"] = len(raw)
        built[name] = (msg, raw)

    try:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    except ImportError:
        checks.report["rosbags"] = "not installed: independent CDR decode skipped"
        return built
    store = get_typestore(Stores.ROS2_HUMBLE)
    for name in ("AgentSpec", "RiskState"):
        store.register(get_types_from_msg((msg_dir / f"{name}.msg").read_text(),
                                          f"{PACKAGE}/msg/{name}"))
    for name, (msg, raw) in built.items():
        typename = f"{PACKAGE}/msg/{name}"
        theirs = store.deserialize_cdr(bytes(raw), typename)
        checks.check(f"{name}.rosbags_decode", like_rosbags(msg, theirs), f"{theirs}")
        # And the other way: rosbags' encoding decodes in rclpy to the same message. (The
        # bytes themselves differ in CDR padding, which Fast CDR leaves unset.)
        again = bytes(store.serialize_cdr(theirs, typename))
        ours = deserialize_message(again, type(msg))
        checks.check(f"{name}.rosbags_encode", len(again) == len(raw) and ours == msg,
                     f"rosbags {len(again)} bytes vs rclpy {len(raw)}; decoded {ours}")
    return built


def isolated():
    """Why DDS may not run here, or None when it may."""
    # The interfaces of this process's network namespace (/sys/class/net would show the
    # namespace sysfs was mounted in).
    ifaces = sorted(name for _, name in socket.if_nameindex())
    if ifaces != ["lo"]:
        return f"network interfaces {ifaces}: not a private namespace with loopback only"
    if os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
        return "ROS_AUTOMATIC_DISCOVERY_RANGE is not LOCALHOST"
    if os.environ.get("RMW_IMPLEMENTATION") != "rmw_fastrtps_cpp":
        return "RMW_IMPLEMENTATION is not rmw_fastrtps_cpp"
    return None


def dds_checks(checks, built, timeout):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    import riskshare_msgs.msg as rmsg

    risk_msg, _ = built["RiskState"]
    spec_msg, _ = built["AgentSpec"]
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    got = {"risk": [], "spec": []}
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        talker = rclpy.create_node("riskshare_check_talker", context=context)
        listener = rclpy.create_node("riskshare_check_listener", context=context)
        spec_pub = talker.create_publisher(rmsg.AgentSpec, "/riskshare_check/spec", latched)
        spec_pub.publish(spec_msg)  # before anyone subscribes: transient local keeps it
        risk_pub = talker.create_publisher(rmsg.RiskState, "/riskshare_check/risk", reliable)
        listener.create_subscription(rmsg.RiskState, "/riskshare_check/risk",
                                     got["risk"].append, reliable)
        listener.create_subscription(rmsg.AgentSpec, "/riskshare_check/spec",
                                     got["spec"].append, latched)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(talker)
        executor.add_node(listener)
        start = time.monotonic()
        sent = 0
        while time.monotonic() - start < timeout and not (got["risk"] and got["spec"]):
            risk_pub.publish(risk_msg)
            sent += 1
            end = time.monotonic() + 0.1
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.02)
        checks.report["dds_seconds"] = round(time.monotonic() - start, 2)
        checks.report["risk_sent"] = sent
        checks.report["risk_received"] = len(got["risk"])
        topics = dict(listener.get_topic_names_and_types())
        checks.check("dds.graph_types",
                     topics.get("/riskshare_check/risk") == ["riskshare_msgs/msg/RiskState"]
                     and topics.get("/riskshare_check/spec") == ["riskshare_msgs/msg/AgentSpec"],
                     f"graph: {topics}")
        checks.check("dds.RiskState", bool(got["risk"]) and all(m == risk_msg for m in got["risk"]),
                     f"received {len(got['risk'])} in {timeout} s, equal to sent: "
                     f"{[m == risk_msg for m in got['risk']]}")
        checks.check("dds.AgentSpec_transient_local",
                     len(got["spec"]) == 1 and got["spec"][0] == spec_msg,
                     f"received {len(got['spec'])}")
        executor.shutdown()
        talker.destroy_node()
        listener.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--no-dds", action="store_true",
                    help="only the type, construction and serialization checks (no DDS)")
    ap.add_argument("--msg-dir", type=Path, default=REPO / "msgs" / "msg")
    ap.add_argument("--timeout", type=float, default=20.0,
                    help="seconds to wait for the samples (default 20)")
    args = ap.parse_args()

    if not args.no_dds:
        why = isolated()
        if why:
            print(f"rclpy_msgs_check: refusing to start DDS: {why}. Run it as\n"
                  "  unshare -n bash -c 'ip link set lo up; . target/riskshare_msgs_py/setup.sh; "
                  "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST RMW_IMPLEMENTATION=rmw_fastrtps_cpp "
                  "python3 tests/interop/rclpy_msgs_check.py'\n"
                  "or pass --no-dds.", file=sys.stderr)
            return 2
    try:
        import riskshare_msgs.msg  # noqa: F401
    except ImportError as e:
        print(f"rclpy_msgs_check: cannot import riskshare_msgs ({e}); build it with "
              "launch_scripts/build_msgs_python.sh and source target/riskshare_msgs_py/setup.sh",
              file=sys.stderr)
        return 2

    checks = Checks()
    built = offline_checks(checks, args.msg_dir)
    if not args.no_dds:
        if len(built) == 2:
            dds_checks(checks, built, args.timeout)
        else:
            checks.check("dds", False, "not run: a message could not be constructed")
    print(json.dumps(checks.report, sort_keys=True))
    print(f"rclpy_msgs_check: {checks.passed} passed, {checks.failed} failed")
    return 0 if checks.failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())

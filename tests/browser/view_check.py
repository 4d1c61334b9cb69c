#!/usr/bin/env python3
"""Opens a `riskshare view` page in headless Chromium and checks it against its bag.

Drives Chromium over the Chrome DevTools Protocol (websocket-client), with the network
off (`--no-proxy-server`, every host name unresolvable; the caller runs it inside
`unshare -n` with only loopback up). Checks, from the page itself
(`window.riskshareView`):

- the page loads without a script error or console error, and requests nothing but its
  own file:// document;
- stepping the slider (input events on it) through every kept step, each agent's drawn
  position equals the bag's odometry at that step's stamp (as float32, the page's
  encoding), read from the bag here with mcap-ros2-support;
- every agent's fill colour is the risk map's viridis of log(1 + R_i) / log(1 + R_max),
  R_i from the bag's RiskState (within 1 of 255 per channel);
- the conflict lines are exactly the pairs that some agent's RiskState lists as a
  neighbour with L_ij > 0 (recomputed here from the odometry and the published specs),
  with the lower agent's share;
- a click on an agent selects it (the plots follow), hovering shows its numbers, the
  arrow key steps, and Play advances the slider;
- times a draw of every step (performance.now around each frame).

Prints one JSON object; exits 1 with the reason on the first failed check.

    view_check.py --page run.html --bag run.mcap [--screenshot out.png] [--sample K]
"""

import argparse
import base64
import json
import math
import os
import shutil
import statistics
import struct
import subprocess
import sys
import tempfile
import time
import urllib.request

import websocket
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

# src/report/riskmap.rs's viridis anchors at 0, 1/8, ..., 1.
VIRIDIS = [
    (68, 1, 84), (71, 44, 122), (59, 81, 139), (44, 113, 142), (33, 144, 141),
    (39, 173, 129), (92, 200, 99), (170, 220, 50), (253, 231, 37),
]


def fail(why):
    print(f"view_check: FAILED: {why}", file=sys.stderr)
    sys.exit(1)


def viridis(v):
    v = min(1.0, max(0.0, v))
    x = v * 8
    k = min(int(math.floor(x)), 7)
    f = x - k
    return tuple(round(a + (b - a) * f) for a, b in zip(VIRIDIS[k], VIRIDIS[k + 1]))


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def stamp_ns(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def read_bag(path, stamps=None):
    """Odometry, RiskStates and specs per stamp, straight from the MCAP file (only the
    messages logged at `stamps`, and every spec, when `stamps` is given)."""
    odom, risk, specs = {}, {}, {}
    factory, decoders = DecoderFactory(), {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            if not topic.endswith(("/odom", "/risk", "/spec")):
                continue
            if stamps is not None and not topic.endswith("/spec") and message.log_time not in stamps:
                continue
            if channel.id not in decoders:
                decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
            m = decoders[channel.id](message.data)
            if topic.endswith("/odom"):
                p, v = m.pose.pose.position, m.twist.twist.linear
                odom.setdefault(stamp_ns(m.header), {})[m.child_frame_id] = (p.x, p.y, v.x, v.y)
            elif topic.endswith("/risk") and stamp_ns(m.header) == message.log_time:
                risk.setdefault(stamp_ns(m.header), {})[m.name] = m
            elif topic.endswith("/spec"):
                specs[m.name] = m
    return odom, risk, specs


def pair_loss(a, b, sa, sb, alpha, c):
    """L_ij = max(0, -2 d.(v_i - v_j) + 2 cvar - g h + c), method.md's pairwise loss."""
    nd = statistics.NormalDist()
    k_alpha = nd.pdf(nd.inv_cdf(alpha)) / (1 - alpha)
    dx, dy = a[0] - b[0], a[1] - b[1]
    dvx, dvy = a[2] - b[2], a[3] - b[3]
    r = sa.radius + sb.radius
    h = dx * dx + dy * dy - r * r
    g = min(sa.gamma, sb.gamma)
    mx = sa.noise_mean[0] - sb.noise_mean[0]
    my = sa.noise_mean[1] - sb.noise_mean[1]
    s = [sa.noise_cov[k] + sb.noise_cov[k] for k in range(4)]
    s2 = dx * dx * s[0] + dx * dy * (s[1] + s[2]) + dy * dy * s[3]
    cvar = -(dx * mx + dy * my) + math.sqrt(max(s2, 0.0)) * k_alpha
    return max(0.0, -2 * (dx * dvx + dy * dvy) + 2 * cvar - g * h + c)


class Cdp:
    """A minimal Chrome DevTools Protocol session on one page target."""

    def __init__(self, ws_url):
        self.ws = websocket.create_connection(ws_url, timeout=120, suppress_origin=True)
        self.next_id = 0
        self.events = []

    def call(self, method, **params):
        self.next_id += 1
        mid = self.next_id
        self.ws.send(json.dumps({"id": mid, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == mid:
                if "error" in msg:
                    fail(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def wait_for(self, event, timeout=60):
        deadline = time.time() + timeout
        while time.time() < deadline:
            for e in self.events:
                if e.get("method") == event:
                    return e
            self.ws.settimeout(max(0.1, deadline - time.time()))
            try:
                self.events.append(json.loads(self.ws.recv()))
            except websocket.WebSocketTimeoutException:
                break
        fail(f"no {event} within {timeout} s")

    def js(self, expr):
        r = self.call("Runtime.evaluate", expression=expr, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            fail(f"script error evaluating {expr[:80]!r}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def mouse(self, kind, x, y, button="none", clicks=0):
        self.call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button=button, clickCount=clicks)

    def click(self, x, y):
        self.mouse("mouseMoved", x, y)
        self.mouse("mousePressed", x, y, "left", 1)
        self.mouse("mouseReleased", x, y, "left", 1)


def start_chromium(chromium, profile, width, height):
    args = [
        chromium, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
        "--no-default-browser-check", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--disable-extensions",
        "--disable-default-apps", "--mute-audio", "--no-proxy-server",
        "--host-resolver-rules=MAP * ~NOTFOUND", "--disable-quic",
        f"--user-data-dir={profile}", "--remote-debugging-port=0",
        f"--window-size={width},{height}", "about:blank",
    ]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    port_file = os.path.join(profile, "DevToolsActivePort")
    deadline = time.time() + 60
    while not os.path.exists(port_file) or os.path.getsize(port_file) == 0:
        if proc.poll() is not None:
            fail(f"{chromium} exited with {proc.returncode} before opening DevTools")
        if time.time() > deadline:
            proc.kill()
            fail("Chromium did not open its DevTools port within 60 s")
        time.sleep(0.05)
    port = int(open(port_file).read().split()[0])
    # Chromium's own DevTools endpoint on loopback (no proxy, whatever the environment says).
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
    for _ in range(100):
        targets = json.load(opener.open(f"http://127.0.0.1:{port}/json/list", timeout=10))
        pages = [t for t in targets if t.get("type") == "page"]
        if pages:
            return proc, pages[0]["webSocketDebuggerUrl"]
        time.sleep(0.05)
    fail("Chromium has no page target")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--page", required=True)
    ap.add_argument("--bag", required=True)
    ap.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    ap.add_argument("--screenshot", help="write a PNG of the page at its busiest step")
    ap.add_argument("--screenshot-at", type=float,
                    help="sim time (s) of the screenshot's step (default: the step with most conflicts)")
    ap.add_argument("--sample", type=int, default=1, help="check every K-th kept step")
    ap.add_argument("--width", type=int, default=1000)
    args = ap.parse_args()
    page = os.path.abspath(args.page)
    page_url = "file://" + page
    report = {"page": page, "size_bytes": os.path.getsize(page)}

    profile = tempfile.mkdtemp(prefix="riskshare-view-chromium-")
    proc, ws_url = start_chromium(args.chromium, profile, args.width, 1400)
    try:
        cdp = Cdp(ws_url)
        for domain in ("Page", "Runtime", "Network", "Log"):
            cdp.call(f"{domain}.enable")
        cdp.call("Emulation.setDeviceMetricsOverride", width=args.width, height=1400,
                 deviceScaleFactor=1, mobile=False)
        t0 = time.time()
        cdp.call("Page.navigate", url=page_url)
        cdp.wait_for("Page.loadEventFired", timeout=120)
        report["load_s"] = round(time.time() - t0, 2)
        if not cdp.js("typeof window.riskshareView === 'object'"):
            fail("the page defines no window.riskshareView")
        meta = cdp.js("riskshareView.meta()")
        names = meta["names"]
        n, steps = len(names), meta["steps"]
        report.update(agents=n, steps=steps, recorded_steps=meta["recorded_steps"],
                      stride=meta["stride"])

        ks = list(range(0, steps, args.sample))
        if ks[-1] != steps - 1:
            ks.append(steps - 1)
        t0 = time.time()
        sampled = args.sample > 1
        odom, risk, specs = read_bag(
            args.bag, {meta["stamps_ns"][k] for k in ks} if sampled else None)
        report["bag_read_s"] = round(time.time() - t0, 2)

        # The kept steps are the bag's odometry stamps, every stride-th (and the last).
        if not sampled:
            stamps = sorted(odom)
            if meta["stride"] == 1 and meta["stamps_ns"] != stamps:
                fail(f"page stamps {meta['stamps_ns'][:5]}... differ from the bag's {stamps[:5]}...")
            if meta["recorded_steps"] != len(stamps):
                fail(f"page says {meta['recorded_steps']} steps, the bag has {len(stamps)}")
        missing = [meta["stamps_ns"][k] for k in ks if meta["stamps_ns"][k] not in odom]
        if missing:
            fail(f"page steps at stamps the bag has no odometry for: {missing[:5]}")
        risk_max = max((m.risk for per in risk.values() for m in per.values()), default=0.0)
        if sampled:
            # Only some steps were read: the page's maximum is at least theirs.
            if risk_max > meta["risk_max"]:
                fail(f"page R_max {meta['risk_max']} < {risk_max} at a sampled step")
            risk_max = meta["risk_max"]
        elif abs(meta["risk_max"] - risk_max) > 1e-12 * max(1.0, risk_max):
            fail(f"page R_max {meta['risk_max']} != the bag's {risk_max}")

        # Step the slider through the run (input events on the range element).
        states = cdp.js(
            "(() => { const s = document.getElementById('slider'); const out = [];"
            f" for (const k of {json.dumps(ks)}) {{ s.value = String(k);"
            " s.dispatchEvent(new Event('input', {bubbles: true}));"
            " const st = riskshareView.state(); out.push({step: st.step, stamp: st.stamp_ns,"
            " x: st.agents.map(a => a.x), y: st.agents.map(a => a.y), fill: st.agents.map(a => a.fill),"
            " names: st.agents.map(a => a.name), pairs: st.pairs}); } return out; })()"
        )
        log_rmax = math.log1p(risk_max)
        checked = pos_checked = col_checked = pairs_checked = 0
        for k, st in zip(ks, states):
            if st["step"] != k:
                fail(f"slider at {k} drew step {st['step']}")
            stamp = meta["stamps_ns"][k]
            if st["stamp"] != stamp:
                fail(f"step {k}: drawn stamp {st['stamp']} != {stamp}")
            if st["names"] != names:
                fail(f"step {k}: drawn agents {st['names'][:3]}... != {names[:3]}...")
            at = odom[stamp]
            for a, name in enumerate(names):
                x, y = at[name][0], at[name][1]
                if st["x"][a] != f32(x) or st["y"][a] != f32(y):
                    fail(f"step {k} ({stamp} ns): {name} drawn at ({st['x'][a]}, {st['y'][a]}), "
                         f"odometry ({x}, {y})")
                pos_checked += 1
                m = risk.get(stamp, {}).get(name)
                if m is not None:
                    want = viridis(math.log1p(max(m.risk, 0.0)) / log_rmax if log_rmax > 0 else 0.0)
                    got = tuple(int(c) for c in st["fill"][a][4:-1].split(","))
                    if max(abs(p - q) for p, q in zip(got, want)) > 1:
                        fail(f"step {k}: {name} with R_i {m.risk} filled {got}, the risk map's colour is {want}")
                    col_checked += 1
            # Conflict pairs: listed by some RiskState, L_ij > 0 from the recorded state.
            idx = {nm: i for i, nm in enumerate(names)}
            want_pairs = {}
            for name, m in risk.get(stamp, {}).items():
                i = idx[name]
                for nb, w in zip(m.neighbour_ids, m.neighbour_shares):
                    j = idx[nb]
                    lo, hi = min(i, j), max(i, j)
                    share = w if i < j else 1.0 - w
                    if (lo, hi) in want_pairs and not (i < j):
                        continue
                    l = pair_loss(at[names[lo]], at[names[hi]], specs[names[lo]], specs[names[hi]], m.alpha, m.c)
                    want_pairs[(lo, hi)] = (share, l)
            got_pairs = {(p["i"], p["j"]): p for p in st["pairs"]}
            for key, (share, l) in want_pairs.items():
                if l > 1e-9 and key not in got_pairs:
                    fail(f"step {k}: pair {key} has L_ij = {l} > 0 but no conflict line")
                if l <= 0.0 and key in got_pairs and got_pairs[key]["l"] > 1e-6:
                    fail(f"step {k}: pair {key} drawn with L = {got_pairs[key]['l']}, L_ij here {l}")
                if key in got_pairs:
                    g = got_pairs[key]
                    if abs(g["w"] - share) > 1.0 / 65535 + 1e-12:
                        fail(f"step {k}: pair {key} split at w = {g['w']}, RiskState share {share}")
                    if abs(g["l"] - l) > 1e-5 * max(1.0, l):
                        fail(f"step {k}: pair {key} L = {g['l']}, recomputed {l}")
                    pairs_checked += 1
            extra = [key for key in got_pairs if key not in want_pairs]
            if extra:
                fail(f"step {k}: conflict lines for pairs no RiskState lists: {extra[:5]}")
            checked += 1
        report.update(steps_checked=checked, positions_checked=pos_checked,
                      colours_checked=col_checked, pairs_checked=pairs_checked)

        # Real input: keyboard, click, hover, play.
        pair_counts = {k: len(s["pairs"]) for k, s in zip(ks, states)}
        busiest = max(ks, key=lambda k: (pair_counts[k], -k))
        if args.screenshot_at is not None:
            busiest = min(range(steps), key=lambda k: abs(meta["stamps_ns"][k] / 1e9 - args.screenshot_at))
        cdp.js(f"riskshareView.setStep({busiest})")
        st = cdp.js("riskshareView.state()")
        rect = cdp.js("(() => { const r = document.getElementById('scene').getBoundingClientRect();"
                      " return [r.left, r.top]; })()")
        counts = {}
        for p in st["pairs"]:
            counts[p["i"]] = counts.get(p["i"], 0) + 1
            counts[p["j"]] = counts.get(p["j"], 0) + 1
        target = max(range(n), key=lambda a: (counts.get(a, 0), -a))
        ag = st["agents"][target]
        ax, ay = rect[0] + ag["px"], rect[1] + ag["py"]
        cdp.click(ax, ay)
        st2 = cdp.js("riskshareView.state()")
        if st2["selected"] != target or st2["plot_agent"] != target:
            fail(f"a click on {names[target]} selected {st2['selected']} (plots of {st2['plot_agent']})")
        tipt = cdp.js("riskshareView.tooltip()")
        if not tipt or names[target] not in tipt.splitlines()[0] or "risk R_i" not in tipt:
            fail(f"hovering {names[target]} shows {tipt!r}")
        report["tooltip"] = tipt.splitlines()[:3]
        cdp.call("Input.dispatchKeyEvent", type="keyDown", key="ArrowRight", code="ArrowRight",
                 windowsVirtualKeyCode=39)
        cdp.call("Input.dispatchKeyEvent", type="keyUp", key="ArrowRight", code="ArrowRight",
                 windowsVirtualKeyCode=39)
        if busiest < steps - 1 and cdp.js("riskshareView.state().step") != busiest + 1:
            fail("the right arrow key did not step")
        cdp.call("Input.dispatchKeyEvent", type="keyDown", key="ArrowLeft", code="ArrowLeft",
                 windowsVirtualKeyCode=37)
        cdp.call("Input.dispatchKeyEvent", type="keyUp", key="ArrowLeft", code="ArrowLeft",
                 windowsVirtualKeyCode=37)

        # The wheel zooms about the mouse (the agent under it stays put), double-click resets.
        before = cdp.js("riskshareView.state().agents")
        cdp.call("Input.dispatchMouseEvent", type="mouseWheel", x=ax, y=ay, deltaX=0, deltaY=-400)
        after = cdp.js("riskshareView.state().agents")
        far = max(range(n), key=lambda a: math.hypot(before[a]["px"] - ag["px"], before[a]["py"] - ag["py"]))
        grow = (math.hypot(after[far]["px"] - after[target]["px"], after[far]["py"] - after[target]["py"])
                / max(1e-9, math.hypot(before[far]["px"] - before[target]["px"], before[far]["py"] - before[target]["py"])))
        if not grow > 1.5 or math.hypot(after[target]["px"] - ag["px"], after[target]["py"] - ag["py"]) > 1.0:
            fail(f"the wheel did not zoom about {names[target]}: x{grow}")
        if [(a["x"], a["y"]) for a in after] != [(a["x"], a["y"]) for a in before]:
            fail("zooming moved the agents in the world")
        cdp.mouse("mousePressed", ax, ay, "left", 2)
        cdp.mouse("mouseReleased", ax, ay, "left", 2)
        back = cdp.js("riskshareView.state().agents")
        if abs(back[far]["px"] - before[far]["px"]) > 1e-6 or abs(back[far]["py"] - before[far]["py"]) > 1e-6:
            fail("a double-click did not reset the view")
        report["zoom_checked"] = round(grow, 2)

        if args.screenshot:
            cdp.mouse("mouseMoved", ax, ay)
            height = cdp.js("Math.ceil(document.getElementById('app').getBoundingClientRect().bottom) + 8")
            cdp.call("Emulation.setDeviceMetricsOverride", width=args.width, height=height,
                     deviceScaleFactor=1, mobile=False)
            cdp.mouse("mouseMoved", ax, ay)
            shot = cdp.call("Page.captureScreenshot", format="png")
            with open(args.screenshot, "wb") as f:
                f.write(base64.b64decode(shot["data"]))
            report["screenshot"] = {"path": args.screenshot, "step": busiest, "agent": names[target]}

        # Play: the slider moves on its own, then Pause stops it.
        cdp.js("riskshareView.setStep(0)")
        btn = cdp.js("(() => { const r = document.getElementById('play').getBoundingClientRect();"
                     " return [r.left + r.width / 2, r.top + r.height / 2]; })()")
        cdp.click(*btn)
        time.sleep(0.6)
        played = cdp.js("riskshareView.state()")
        cdp.click(*btn)
        if not played["playing"] or played["step"] == 0:
            fail(f"Play did not advance the slider: {played['step']}, playing {played['playing']}")
        if cdp.js("riskshareView.state().playing"):
            fail("Pause did not stop playing")
        report["played_to_step"] = played["step"]

        report["frame"] = cdp.js("riskshareView.benchmark()")

        # Nothing but the document itself may have been requested.
        requests = [e["params"]["request"]["url"] for e in cdp.events
                    if e.get("method") == "Network.requestWillBeSent"]
        report["requests"] = requests
        if requests != [page_url]:
            fail(f"the page made requests besides its own file: {requests}")
        errors = [e for e in cdp.events if e.get("method") == "Runtime.exceptionThrown"
                  or (e.get("method") == "Log.entryAdded" and e["params"]["entry"]["level"] == "error")
                  or (e.get("method") == "Runtime.consoleAPICalled" and e["params"]["type"] == "error")]
        if errors:
            fail(f"errors on the page: {errors[:3]}")
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
        shutil.rmtree(profile, ignore_errors=True)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()

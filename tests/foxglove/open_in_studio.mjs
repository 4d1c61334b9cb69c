#!/usr/bin/env node
// Opens a riskshare bag in Foxglove Studio itself, with a layout, in headless Chromium, and
// checks what Studio shows:
//
//   node tests/foxglove/open_in_studio.mjs BAG.mcap LAYOUT.json [--screenshot OUT.png]
//       [--chromium /usr/bin/chromium] [--min-drawn N] [--draw-within SECONDS]
//
// The app is @foxglove/studio-base 1.48.0 from npm, whose `assets/index.js` is Studio's
// whole web bundle (UMD, needing only React 17) with its web workers and wasm beside it.
// A local HTTP server (127.0.0.1, an ephemeral port; byte ranges, as Studio's remote-file
// reader asks) serves a small page that renders Studio's `App` with the Remote file and
// local MCAP data sources, an in-memory layout storage holding LAYOUT as layout
// "riskshare", and the URL `?ds=remote-file&ds.url=<bag>&layoutId=riskshare`: Studio opens
// the bag and the layout with no user action, as the docs' "open the file, import the
// layout" does. Chromium is driven over the DevTools protocol on a pipe
// (--remote-debugging-pipe); the caller runs this inside `unshare -n` (loopback only).
//
// Checks, from the page: no script error; Studio's data source shows the bag's start time
// and lists no problem (a reader error such as "Chunks without message indexes are not
// currently supported" is one); the RawMessages panel shows a message of its topic; and
// the 3D panel's canvas, in a screenshot, has at least --min-drawn coloured pixels
// (default 300, about one agent's disc) off its background within --draw-within seconds
// (default 30; screenshots every second): the markers' viridis discs, arrows and share lines
// (Studio's grey overlays and an empty scene's origin axes are not counted or are a few
// dozen). Prints a JSON summary; exits 1 with
// "open_in_studio: FAILED: ..." on the first failed check, 2 on bad usage.

import { spawn } from "node:child_process";
import { createServer } from "node:http";
import { mkdtemp, readFile, rm, stat, writeFile } from "node:fs/promises";
import { createReadStream } from "node:fs";
import { tmpdir } from "node:os";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";
import { inflateSync } from "node:zlib";

const here = dirname(fileURLToPath(import.meta.url));
const modules = join(here, "node_modules");

function fail(why) {
  console.error(`open_in_studio: FAILED: ${why}`);
  process.exit(1);
}

function args() {
  const a = process.argv.slice(2);
  const out = { chromium: process.env.RISKSHARE_CHROMIUM ?? "/usr/bin/chromium", minDrawn: 300, drawWithin: 30 };
  const pos = [];
  for (let i = 0; i < a.length; i++) {
    if (a[i] === "--screenshot") out.screenshot = a[++i];
    else if (a[i] === "--chromium") out.chromium = a[++i];
    else if (a[i] === "--min-drawn") out.minDrawn = Number(a[++i]);
    else if (a[i] === "--draw-within") out.drawWithin = Number(a[++i]);
    else pos.push(a[i]);
  }
  if (pos.length !== 2 || !(out.minDrawn >= 0) || !(out.drawWithin > 0)) {
    console.error("usage: open_in_studio.mjs BAG.mcap LAYOUT.json [--screenshot OUT.png] [--chromium PATH] [--min-drawn N] [--draw-within SECONDS]");
    process.exit(2);
  }
  [out.bag, out.layout] = pos;
  return out;
}

const PAGE = `<!doctype html>
<html><head><meta charset="utf-8"><title>riskshare in Foxglove Studio</title>
<style>html,body,#root{height:100%;margin:0}</style></head>
<body><div id="root"></div>
<script>window.__errors = [];
window.addEventListener("error", (e) => window.__errors.push(String(e.message)));
window.addEventListener("unhandledrejection", (e) => window.__errors.push("unhandled rejection: " + String(e.reason)));
</script>
<script src="/react/react.production.min.js"></script>
<script src="/react-dom/react-dom.production.min.js"></script>
<script>window["react"] = React; window["react-dom"] = ReactDOM;</script>
<script src="/assets/index.js"></script>
<script>
(async () => {
  try {
    const data = await (await fetch("/layout.json")).json();
    const layouts = new Map([["riskshare", { id: "riskshare", name: "riskshare", permission: "CREATOR_WRITE",
      baseline: { data, savedAt: new Date().toISOString() }, working: undefined, syncInfo: undefined }]]);
    const layoutStorage = {
      async list() { return [...layouts.values()]; },
      async get(_ns, id) { return layouts.get(id); },
      async put(_ns, layout) { layouts.set(layout.id, layout); return layout; },
      async delete(_ns, id) { layouts.delete(id); },
      async importLayouts() {},
    };
    const settings = new Map();
    const appConfiguration = {
      get: (k) => settings.get(k),
      set: async (k, v) => { settings.set(k, v); },
      addChangeListener() {}, removeChangeListener() {},
    };
    await initI18n();
    ReactDOM.render(React.createElement(App, {
      deepLinks: [window.location.href], appConfiguration, layoutStorage, extensionLoaders: [],
      dataSources: [new McapLocalDataSourceFactory(), new RemoteDataSourceFactory()],
      enableGlobalCss: true,
    }), document.getElementById("root"));
    window.__booted = true;
  } catch (e) { window.__errors.push("boot: " + e + " " + e.stack); }
})();
</script></body></html>`;

/** Serves the page, React, Studio's assets, the bag (with byte ranges) and the layout. */
async function serve(bag, layout) {
  const files = {
    "/react/react.production.min.js": join(modules, "react/umd/react.production.min.js"),
    "/react-dom/react-dom.production.min.js": join(modules, "react-dom/umd/react-dom.production.min.js"),
    "/bag.mcap": bag,
    "/layout.json": layout,
  };
  const types = { js: "text/javascript", wasm: "application/wasm", json: "application/json", png: "image/png", ttf: "font/ttf" };
  const requests = [];
  const server = createServer(async (req, res) => {
    const path = new URL(req.url, "http://x").pathname;
    requests.push(path);
    if (path === "/" || path === "/index.html") {
      res.writeHead(200, { "Content-Type": "text/html" });
      res.end(PAGE);
      return;
    }
    let file = files[path];
    if (!file && path.startsWith("/assets/") && !path.includes("..")) {
      file = join(modules, "@foxglove/studio-base", path);
    }
    let size;
    try {
      size = file ? (await stat(file)).size : undefined;
    } catch {
      size = undefined;
    }
    if (size === undefined) {
      res.writeHead(404);
      res.end();
      return;
    }
    const ext = file.split(".").pop();
    const headers = { "Content-Type": types[ext] ?? "application/octet-stream", "Accept-Ranges": "bytes" };
    const range = /^bytes=(\d+)-(\d*)$/.exec(req.headers.range ?? "");
    if (range) {
      const start = Number(range[1]);
      const end = Math.min(range[2] ? Number(range[2]) : size - 1, size - 1);
      res.writeHead(206, { ...headers, "Content-Range": `bytes ${start}-${end}/${size}`, "Content-Length": end - start + 1 });
      createReadStream(file, { start, end }).pipe(res);
    } else {
      res.writeHead(200, { ...headers, "Content-Length": size });
      createReadStream(file).pipe(res);
    }
  });
  await new Promise((ok) => server.listen(0, "127.0.0.1", ok));
  return { server, port: server.address().port, requests };
}

/** A DevTools protocol client on Chromium's pipe (fd 3 in, fd 4 out, NUL-separated JSON). */
function devtools(proc) {
  let next = 1;
  const waiting = new Map();
  const events = [];
  let buf = "";
  proc.stdio[4].on("data", (chunk) => {
    buf += chunk.toString("utf8");
    let k;
    while ((k = buf.indexOf("\0")) >= 0) {
      const msg = JSON.parse(buf.slice(0, k));
      buf = buf.slice(k + 1);
      if (msg.id && waiting.has(msg.id)) {
        const { ok, no } = waiting.get(msg.id);
        waiting.delete(msg.id);
        if (msg.error) no(new Error(`${msg.error.message} (${msg.error.code})`));
        else ok(msg.result);
      } else if (msg.method) {
        events.push(msg);
      }
    }
  });
  const call = (method, params = {}, sessionId) =>
    new Promise((ok, no) => {
      const id = next++;
      waiting.set(id, { ok, no });
      proc.stdio[3].write(JSON.stringify({ id, method, params, ...(sessionId ? { sessionId } : {}) }) + "\0");
    });
  return { call, events };
}

/** Decodes an 8-bit RGB or RGBA non-interlaced PNG (what Chromium's screenshots are). */
function decodePng(png) {
  let pos = 8;
  let width, height, channels;
  const idat = [];
  while (pos < png.length) {
    const len = png.readUInt32BE(pos);
    const type = png.toString("ascii", pos + 4, pos + 8);
    const data = png.subarray(pos + 8, pos + 8 + len);
    if (type === "IHDR") {
      width = data.readUInt32BE(0);
      height = data.readUInt32BE(4);
      const [depth, colour, , , interlace] = data.subarray(8, 13);
      if (depth !== 8 || (colour !== 2 && colour !== 6) || interlace !== 0) {
        throw new Error(`PNG depth ${depth} colour type ${colour} interlace ${interlace} not handled`);
      }
      channels = colour === 6 ? 4 : 3;
    } else if (type === "IDAT") {
      idat.push(data);
    }
    pos += 12 + len;
  }
  const raw = inflateSync(Buffer.concat(idat));
  const stride = width * channels;
  const out = Buffer.alloc(height * stride);
  for (let y = 0; y < height; y++) {
    const filter = raw[y * (stride + 1)];
    const line = raw.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1));
    for (let x = 0; x < stride; x++) {
      const a = x >= channels ? out[y * stride + x - channels] : 0;
      const b = y > 0 ? out[(y - 1) * stride + x] : 0;
      const c = x >= channels && y > 0 ? out[(y - 1) * stride + x - channels] : 0;
      let v = line[x];
      if (filter === 1) v += a;
      else if (filter === 2) v += b;
      else if (filter === 3) v += (a + b) >> 1;
      else if (filter === 4) {
        const p = a + b - c;
        const pa = Math.abs(p - a), pb = Math.abs(p - b), pc = Math.abs(p - c);
        v += pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
      }
      out[y * stride + x] = v & 0xff;
    }
  }
  return { width, height, channels, pixels: out };
}

/**
 * Counts the coloured pixels of the 3D canvas `rect` in the screenshot `img` that differ
 * from its background (its most common colour).
 */
function drawnPixels(img, rect) {
  const x0 = Math.ceil(rect.x), y0 = Math.ceil(rect.y);
  const x1 = Math.min(img.width, Math.floor(rect.x + rect.width)), y1 = Math.min(img.height, Math.floor(rect.y + rect.height));
  const at = (x, y) => { const i = (y * img.width + x) * img.channels; return [img.pixels[i], img.pixels[i + 1], img.pixels[i + 2]]; };
  const counts = new Map();
  for (let y = y0; y < y1; y += 4) for (let x = x0; x < x1; x += 4) {
    const k = at(x, y).join(",");
    counts.set(k, (counts.get(k) ?? 0) + 1);
  }
  const bg = [...counts.entries()].sort((a, b) => b[1] - a[1])[0][0].split(",").map(Number);
  let drawn = 0;
  for (let y = y0; y < y1; y++) for (let x = x0; x < x1; x++) {
    const p = at(x, y);
    // Coloured, not grey: Studio's own overlays on the canvas (the settings hint, the
    // toolbar) are neutral, the markers are not (viridis discs, green arrows, share lines).
    const chroma = Math.max(...p) - Math.min(...p);
    if (chroma > 50 && Math.max(Math.abs(p[0] - bg[0]), Math.abs(p[1] - bg[1]), Math.abs(p[2] - bg[2])) > 40) drawn += 1;
  }
  return { bg, drawn };
}

async function main() {
  const opt = args();
  for (const f of [opt.bag, opt.layout, join(modules, "@foxglove/studio-base/assets/index.js"), opt.chromium]) {
    try {
      await stat(f);
    } catch {
      fail(`${f} is missing (npm ci in tests/foxglove installs Studio; setup.sh --browser Chromium)`);
    }
  }
  const { server, port, requests } = await serve(opt.bag, opt.layout);
  const profile = await mkdtemp(join(tmpdir(), "riskshare-studio-"));
  // WebGL through ANGLE on SwiftShader (software), named the way this Chromium wants it.
  // The older `--use-gl=swiftshader` made the first GPU process fail its initialization
  // ("Requested GL implementation (gl=none,angle=none) not found", "Exiting GPU process
  // due to errors during initialization", "ContextResult::kTransientFailure") and
  // Chromium start another one; a WebGL context asked for meanwhile could fail, and the
  // 3D panel then stayed blank (0 pixels) for the whole run, in CI and once in the suite.
  const proc = spawn(opt.chromium, [
    "--headless", "--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    "--no-first-run", "--no-default-browser-check", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--disable-extensions", "--mute-audio",
    "--no-proxy-server", "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
    `--user-data-dir=${profile}`, "--remote-debugging-pipe", "--window-size=1600,1000",
  ], { stdio: ["ignore", "ignore", "pipe", "pipe", "pipe"] });
  let chromiumErr = "";
  proc.stdio[2].on("data", (d) => { chromiumErr = (chromiumErr + d.toString()).slice(-4000); });
  const exited = new Promise((ok) => proc.on("exit", ok));
  const cleanup = async () => {
    proc.kill("SIGKILL");
    await exited;
    server.close();
    await rm(profile, { recursive: true, force: true, maxRetries: 5 }).catch(() => {});
  };
  const finish = async (why) => {
    await cleanup();
    fail(why);
  };
  try {
    const cdp = devtools(proc);
    const { targetId } = await cdp.call("Target.createTarget", { url: "about:blank" });
    const { sessionId } = await cdp.call("Target.attachToTarget", { targetId, flatten: true });
    const call = (m, p) => cdp.call(m, p, sessionId);
    await call("Runtime.enable");
    await call("Page.enable");
    await call("Emulation.setDeviceMetricsOverride", { width: 1600, height: 1000, deviceScaleFactor: 1, mobile: false });
    const origin = `http://127.0.0.1:${port}`;
    const url = `${origin}/?ds=remote-file&ds.url=${encodeURIComponent(origin + "/bag.mcap")}&layoutId=riskshare`;
    await call("Page.navigate", { url });
    const evaluate = async (expression) => {
      const r = await call("Runtime.evaluate", { expression, returnByValue: true, awaitPromise: true });
      if (r.exceptionDetails) throw new Error(`evaluating ${expression}: ${r.exceptionDetails.text}`);
      return r.result.value;
    };
    // Studio's state, read from its DOM: the data source sidebar (start time, problems), the
    // RawMessages panel (its message header "<schema> @ <time> sec").
    const stateJs = `(() => {
      const text = document.body ? document.body.innerText : "";
      const problems = [...document.querySelectorAll("[role=tab]")].find((t) => t.innerText.trim().startsWith("Problems"));
      const start = /START TIME\\s*\\n\\s*([^\\n]+)/i.exec(text);
      return { booted: !!window.__booted, errors: window.__errors || [], problemsTab: problems ? problems.innerText.trim() : null,
        start: start ? start[1].trim() : null, raw: /@ [0-9.]+ sec/.test(text), text: text.slice(0, 3000) };
    })()`;
    let state;
    const t0 = Date.now();
    for (;;) {
      state = await evaluate(stateJs);
      const problems = state.problemsTab && state.problemsTab !== "Problems";
      if (state.errors.length > 0 || problems || (state.raw && state.start && state.start !== "—")) break;
      if (Date.now() - t0 > 90_000) break;
      await new Promise((ok) => setTimeout(ok, 500));
    }
    if (state.errors.length > 0) return await finish(`script errors: ${state.errors.join(" | ")}`);
    if (!state.booted) return await finish(`Studio did not start in 90 s:\n${state.text}\n${chromiumErr}`);
    if (state.problemsTab && state.problemsTab !== "Problems") {
      const list = /Problems\s*\n\s*\d+\s*\n([\s\S]*)/.exec(state.text);
      return await finish(`Studio lists problems with the bag (${state.problemsTab.replace(/\s+/g, " ")}): ${(list ? list[1] : state.text).slice(0, 500)}`);
    }
    if (!state.start || state.start === "—") return await finish(`Studio shows no start time for the bag in 90 s:\n${state.text}`);
    if (!state.raw) return await finish(`the RawMessages panel shows no message in 90 s:\n${state.text}`);
    // The 3D panel draws asynchronously (a software GL in headless Chromium, slower under
    // load), so a fixed pause is a race: the canvas is looked at every second until it
    // shows --min-drawn coloured pixels or --draw-within seconds have passed. A bag without
    // markers still fails, at the deadline; `drawn_after_ms` tells how long drawing took.
    const drawStart = Date.now();
    let rect, png, bg, drawn;
    for (;;) {
      await new Promise((ok) => setTimeout(ok, 1000));
      rect = await evaluate(`(() => {
        const cs = [...document.querySelectorAll("canvas")].map((c) => c.getBoundingClientRect())
          .filter((r) => r.width > 0 && r.height > 0).sort((a, b) => b.width * b.height - a.width * a.height);
        return cs.length ? { x: cs[0].x, y: cs[0].y, width: cs[0].width, height: cs[0].height } : null;
      })()`);
      if (rect) {
        const shot = await call("Page.captureScreenshot", { format: "png" });
        png = Buffer.from(shot.data, "base64");
        ({ bg, drawn } = drawnPixels(decodePng(png), rect));
        if (drawn >= opt.minDrawn) break;
      }
      if (Date.now() - drawStart > opt.drawWithin * 1000) break;
    }
    if (!rect) return await finish(`no canvas on the page in ${opt.drawWithin} s (the 3D panel did not start)`);
    if (opt.screenshot) await writeFile(opt.screenshot, png);
    const outside = requests.filter((p) => !(p === "/" || p.startsWith("/assets/") || p.startsWith("/react") || p === "/bag.mcap" || p === "/layout.json"));
    const summary = {
      bag: opt.bag, start: state.start, canvas: rect, background: bg, drawn_pixels: drawn,
      drawn_after_ms: drawn >= opt.minDrawn ? Date.now() - drawStart : null,
      requests: requests.length, bag_requests: requests.filter((p) => p === "/bag.mcap").length, other_requests: outside,
    };
    if (drawn < opt.minDrawn) {
      // What Studio says on the page then (a panel's error, a missing frame), and
      // Chromium's own complaints (a GL context it could not make), to tell why.
      const errors = await evaluate("window.__errors || []");
      const text = String(await evaluate("document.body ? document.body.innerText : ''")).replace(/\s+/g, " ");
      const panels = text.includes("/riskshare/markers") ? text.slice(text.lastIndexOf("/riskshare/markers")) : text;
      return await finish(`the 3D panel draws ${drawn} pixels off its background (fewer than ${opt.minDrawn}) in ${opt.drawWithin} s: no markers shown; ${JSON.stringify(summary)}\npage errors: ${JSON.stringify(errors)}\npage text (from the last /riskshare/markers on): ${panels.slice(0, 2500)}\nchromium: ${chromiumErr.slice(-1500)}`);
    }
    console.log(JSON.stringify(summary));
  } catch (e) {
    return await finish(`${e.stack}\n${chromiumErr}`);
  }
  await cleanup();
}

await main();

// riskshare view: the replay page's script (inline in the HTML file; no dependencies,
// nothing fetched). The data is the JSON object of #riskshare-data; its arrays are base64
// typed arrays (little-endian), see src/report/view.rs.
(function () {
  "use strict";

  function bytes(b64) {
    const s = atob(b64);
    const u = new Uint8Array(s.length);
    for (let i = 0; i < s.length; i++) u[i] = s.charCodeAt(i);
    return u;
  }
  const f32 = (b) => { const u = bytes(b); return new Float32Array(u.buffer, 0, u.length >> 2); };
  const i16 = (b) => { const u = bytes(b); return new Int16Array(u.buffer, 0, u.length >> 1); };
  const u16 = (b) => { const u = bytes(b); return new Uint16Array(u.buffer, 0, u.length >> 1); };
  const u32 = (b) => { const u = bytes(b); return new Uint32Array(u.buffer, 0, u.length >> 2); };

  const D = JSON.parse(document.getElementById("riskshare-data").textContent);
  const N = D.names.length;
  const K = D.stamps_ns.length;
  const POS = f32(D.pos), VEL = i16(D.vel), CMD = i16(D.cmd), NOM = i16(D.nom);
  const RISK = u16(D.risk), STATUS = bytes(D.status);
  const POFF = u32(D.pair_off), PI = u16(D.pair_i), PJ = u16(D.pair_j);
  const PW = u16(D.pair_w), PL = f32(D.pair_l);
  const LUT = bytes(D.lut); // the risk map's viridis anchors at 0, 1/8, ..., 1 (RGB)
  const LOG_RMAX = Math.log1p(D.risk_max);
  const NONE16 = -32768;
  const STATUS_NAMES = ["no decision", "optimal", "relaxed", "stale", "relaxed_all"];
  if (POS.length !== K * N * 2 || RISK.length !== K * N || POFF.length !== K + 1) {
    throw new Error("riskshare view: inconsistent data arrays");
  }
  // The smallest radius of any agent: with it, an agent's margin ring is r_i + r_min.
  const RMIN = Math.min.apply(null, D.radius);

  // ------------------------------------------------------------------ numbers
  function riskOf(k, a) {
    const q = RISK[k * N + a];
    return q === 65535 ? NaN : Math.expm1((q / 65534) * LOG_RMAX);
  }
  // Exactly src/report/riskmap.rs's viridis(v): linear between the anchors, rounded.
  function viridis(v) {
    v = Number.isFinite(v) ? Math.min(1, Math.max(0, v)) : 1;
    const x = v * 8;
    const k = Math.min(Math.floor(x), 7);
    const f = x - k;
    const c = [0, 1, 2].map((ch) => {
      const a = LUT[3 * k + ch], b = LUT[3 * (k + 1) + ch];
      return Math.round(a + (b - a) * f);
    });
    return "rgb(" + c[0] + "," + c[1] + "," + c[2] + ")";
  }
  function riskColour(k, a) {
    const q = RISK[k * N + a];
    if (q === 65535) return "rgb(200,200,200)";
    return viridis(LOG_RMAX > 0 ? q / 65534 : 0);
  }
  const vecAt = (arr, k, a) => {
    const i = 2 * (k * N + a);
    if (arr[i] === NONE16) return null;
    return [arr[i] * D.vel_q, arr[i + 1] * D.vel_q];
  };
  const posAt = (k, a) => [POS[2 * (k * N + a)], POS[2 * (k * N + a) + 1]];
  // A share's colour: blue (takes none of the pair's constraint) through purple (half) to red.
  const SHARE_BINS = 11;
  const SHARE_COLOURS = [];
  for (let b = 0; b < SHARE_BINS; b++) {
    const w = b / (SHARE_BINS - 1);
    const lo = [33, 102, 172], mid = [140, 60, 160], hi = [215, 25, 28];
    const [p, q, f] = w < 0.5 ? [lo, mid, w * 2] : [mid, hi, (w - 0.5) * 2];
    SHARE_COLOURS.push("rgb(" + [0, 1, 2].map((c) => Math.round(p[c] + (q[c] - p[c]) * f)).join(",") + ")");
  }
  const shareBin = (w) => Math.max(0, Math.min(SHARE_BINS - 1, Math.round(w * (SHARE_BINS - 1))));
  const fmt = (v, d) => (v === null || !Number.isFinite(v) ? "-" : v.toFixed(d));
  const sig = (v) => (!Number.isFinite(v) ? "-" : Math.abs(v) >= 100 ? v.toFixed(1) : v.toPrecision(3));
  const timeOf = (k) => D.stamps_ns[k] / 1e9;

  // ------------------------------------------------------------------ layout
  const scene = document.getElementById("scene");
  const plots = document.getElementById("plots");
  const slider = document.getElementById("slider");
  const playBtn = document.getElementById("play");
  const clock = document.getElementById("clock");
  const speedSel = document.getElementById("speed");
  const ringsBox = document.getElementById("rings");
  const tip = document.getElementById("tip");
  const ctx = scene.getContext("2d");
  const pctx = plots.getContext("2d");
  const dpr = window.devicePixelRatio || 1;
  const [X0, X1, Y0, Y1] = D.extent;
  let W = 0, H = 0, S = 1, S0 = 1, OX = 0, OY = 0;
  // The view: world centre and zoom (wheel zooms about the mouse, drag pans, double-click
  // resets).
  let VCX = (X0 + X1) / 2, VCY = (Y0 + Y1) / 2, ZOOM = 1;
  const PW_H = 250; // plot canvas height (CSS px)

  function layout() {
    W = Math.max(320, Math.min(970, document.getElementById("app").clientWidth - 4));
    const aspect = (Y1 - Y0) / (X1 - X0);
    H = Math.round(Math.max(240, Math.min(W * aspect, 760)));
    S0 = Math.min(W / (X1 - X0), H / (Y1 - Y0));
    applyView();
    for (const [c, w, h] of [[scene, W, H], [plots, W, PW_H]]) {
      c.style.width = w + "px"; c.style.height = h + "px";
      c.width = Math.round(w * dpr); c.height = Math.round(h * dpr);
    }
    plotCache = null;
  }
  function applyView() {
    S = S0 * ZOOM;
    OX = W / 2 - S * VCX;
    OY = H / 2 + S * VCY;
  }
  const px = (x) => OX + S * x;
  const py = (y) => OY - S * y;

  // ------------------------------------------------------------------ state
  let cur = 0, selected = 0, hover = null, playing = false, plotCache = null;
  let drawn = [], drawnPairs = [];

  // ------------------------------------------------------------------ the scene
  function arrowPath(path, x, y, ux, uy) {
    const tx = px(x + ux), ty = py(y + uy);
    const fx = px(x), fy = py(y);
    const len = Math.hypot(tx - fx, ty - fy);
    if (len < 1) return;
    path.moveTo(fx, fy); path.lineTo(tx, ty);
    const h = Math.min(6, 0.4 * len), dx = (tx - fx) / len, dy = (ty - fy) / len;
    path.moveTo(tx, ty); path.lineTo(tx - h * (dx - 0.5 * dy), ty - h * (dy + 0.5 * dx));
    path.moveTo(tx, ty); path.lineTo(tx - h * (dx + 0.5 * dy), ty - h * (dy - 0.5 * dx));
  }

  function drawScene(k) {
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = "#fff";
    ctx.fillRect(0, 0, W, H);
    ctx.lineCap = "round";
    // lanes
    if (D.lanes.length) {
      ctx.strokeStyle = "#bbb"; ctx.lineWidth = 1; ctx.setLineDash([6, 4]);
      ctx.beginPath();
      for (const lane of D.lanes) lane.forEach((p, i) => (i ? ctx.lineTo(px(p[0]), py(p[1])) : ctx.moveTo(px(p[0]), py(p[1]))));
      ctx.stroke(); ctx.setLineDash([]);
    }
    // goals
    ctx.strokeStyle = "#999"; ctx.lineWidth = 1.2;
    ctx.beginPath();
    for (let a = 0; a < N; a++) {
      const g = D.goals[a];
      if (!g) continue;
      const gx = px(g[0]), gy = py(g[1]), s = 3.5;
      ctx.moveTo(gx - s, gy - s); ctx.lineTo(gx + s, gy + s);
      ctx.moveTo(gx - s, gy + s); ctx.lineTo(gx + s, gy - s);
    }
    ctx.stroke();
    // selected agent's goal, and a line to it
    if (D.goals[selected]) {
      const g = D.goals[selected], p = posAt(k, selected);
      ctx.strokeStyle = "rgba(0,0,0,0.35)"; ctx.setLineDash([2, 3]);
      ctx.beginPath(); ctx.moveTo(px(p[0]), py(p[1])); ctx.lineTo(px(g[0]), py(g[1])); ctx.stroke();
      ctx.setLineDash([]);
    }
    // conflict lines: split where the pair's constraint is split, each side by its share
    const bins = Array.from({ length: SHARE_BINS }, () => new Path2D());
    drawnPairs = [];
    for (let p = POFF[k]; p < POFF[k + 1]; p++) {
      const i = PI[p], j = PJ[p], w = PW[p] / 65535;
      const [xi, yi] = posAt(k, i), [xj, yj] = posAt(k, j);
      const mx = xi + w * (xj - xi), my = yi + w * (yj - yi);
      const bi = bins[shareBin(w)], bj = bins[shareBin(1 - w)];
      bi.moveTo(px(xi), py(yi)); bi.lineTo(px(mx), py(my));
      bj.moveTo(px(mx), py(my)); bj.lineTo(px(xj), py(yj));
      drawnPairs.push({ i: i, j: j, w: w, l: PL[p] });
    }
    ctx.lineWidth = 3;
    bins.forEach((path, b) => { ctx.strokeStyle = SHARE_COLOURS[b]; ctx.stroke(path); });
    // margin rings: another agent's centre inside the ring is inside the pair's margin
    if (ringsBox.checked) {
      ctx.strokeStyle = "rgba(60,60,60,0.35)"; ctx.lineWidth = 0.8; ctx.setLineDash([3, 3]);
      ctx.beginPath();
      for (let a = 0; a < N; a++) {
        const [x, y] = posAt(k, a), r = S * (D.radius[a] + RMIN);
        ctx.moveTo(px(x) + r, py(y)); ctx.arc(px(x), py(y), r, 0, 2 * Math.PI);
      }
      ctx.stroke(); ctx.setLineDash([]);
    }
    // agents: discs of their radius, coloured by R_i
    drawn = new Array(N);
    ctx.lineWidth = 1; ctx.strokeStyle = "#333";
    for (let a = 0; a < N; a++) {
      const [x, y] = posAt(k, a);
      const cx = px(x), cy = py(y), r = Math.max(2, S * D.radius[a]);
      const fill = riskColour(k, a);
      ctx.fillStyle = fill;
      ctx.beginPath(); ctx.arc(cx, cy, r, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
      drawn[a] = { name: D.names[a], x: x, y: y, px: cx, py: cy, r_px: r, fill: fill };
    }
    // arrows: 1 s of travel (a double integrator's command and nominal: 1 s of acceleration)
    const kinds = [[NOM, "rgba(120,120,120,0.9)", 1.2], [CMD, "#c0392b", 1.6], [VEL, "#111", 1.6]];
    for (const [arr, colour, width] of kinds) {
      const path = new Path2D();
      for (let a = 0; a < N; a++) {
        const u = vecAt(arr, k, a);
        if (!u) continue;
        const [x, y] = posAt(k, a);
        arrowPath(path, x, y, u[0], u[1]);
      }
      ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.stroke(path);
    }
    // the selected agent
    {
      const d = drawn[selected];
      ctx.strokeStyle = "#000"; ctx.lineWidth = 2.5;
      ctx.beginPath(); ctx.arc(d.px, d.py, d.r_px + 3, 0, 2 * Math.PI); ctx.stroke();
    }
    // labels when there is room
    if (S * RMIN > 9) {
      ctx.fillStyle = "#000"; ctx.font = "11px sans-serif"; ctx.textAlign = "center";
      for (let a = 0; a < N; a++) ctx.fillText(String(a), drawn[a].px, drawn[a].py - drawn[a].r_px - 3);
    }
    // scale bar and time
    ctx.fillStyle = "#333"; ctx.font = "12px sans-serif"; ctx.textAlign = "left";
    const bar = Math.pow(10, Math.floor(Math.log10((W * 0.2) / S)));
    ctx.fillRect(10, H - 14, bar * S, 3);
    ctx.fillText(bar + " m", 14 + bar * S, H - 9);
    ctx.fillText("t = " + timeOf(k).toFixed(2) + " s", 10, 16);
  }

  // ------------------------------------------------------------------ plots
  function agentSeries(a) {
    const risk = new Float64Array(K);
    const shares = new Map(); // partner -> Float64Array of w_a,partner (NaN: not in conflict)
    for (let k = 0; k < K; k++) {
      risk[k] = riskOf(k, a);
      for (let p = POFF[k]; p < POFF[k + 1]; p++) {
        let other = -1, w = 0;
        if (PI[p] === a) { other = PJ[p]; w = PW[p] / 65535; }
        else if (PJ[p] === a) { other = PI[p]; w = 1 - PW[p] / 65535; }
        else continue;
        if (!shares.has(other)) shares.set(other, new Float64Array(K).fill(NaN));
        shares.get(other)[k] = w;
      }
    }
    return { risk: risk, shares: shares };
  }
  const PAD_L = 52, PAD_R = 12;
  const panels = () => [{ top: 22, h: 90 }, { top: 140, h: 90 }];
  const tx = (k) => PAD_L + ((W - PAD_L - PAD_R) * (K > 1 ? timeOf(k) - timeOf(0) : 0)) / Math.max(1e-9, timeOf(K - 1) - timeOf(0));
  function renderPlots() {
    const c = document.createElement("canvas");
    c.width = plots.width; c.height = plots.height;
    const g = c.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.fillStyle = "#fff"; g.fillRect(0, 0, W, PW_H);
    const s = agentSeries(selected);
    const [pr, ps] = panels();
    let rmax = 0;
    s.risk.forEach((v) => { if (Number.isFinite(v)) rmax = Math.max(rmax, v); });
    rmax = rmax > 0 ? rmax * 1.05 : 1;
    const axes = (p, lo, hi, label) => {
      g.strokeStyle = "#999"; g.lineWidth = 1;
      g.strokeRect(PAD_L, p.top, W - PAD_L - PAD_R, p.h);
      g.fillStyle = "#333"; g.font = "11px sans-serif"; g.textAlign = "right";
      g.fillText(sig(hi), PAD_L - 4, p.top + 9); g.fillText(sig(lo), PAD_L - 4, p.top + p.h);
      g.textAlign = "left"; g.font = "12px sans-serif";
      g.fillText(label, PAD_L, p.top - 6);
    };
    axes(pr, 0, rmax, D.names[selected] + ": risk R_i");
    axes(ps, 0, 1, D.names[selected] + ": share w_ij towards each neighbour in conflict (L_ij > 0; " + s.shares.size + " neighbours)");
    const yv = (p, v, lo, hi) => p.top + p.h - ((v - lo) / (hi - lo)) * p.h;
    const line = (vals, p, lo, hi, colour, width) => {
      g.strokeStyle = colour; g.lineWidth = width; g.beginPath();
      let on = false;
      for (let k = 0; k < K; k++) {
        const v = vals[k];
        if (!Number.isFinite(v)) { on = false; continue; }
        const X = tx(k), Y = yv(p, v, lo, hi);
        if (on) g.lineTo(X, Y); else { g.moveTo(X, Y); on = true; }
      }
      g.stroke();
    };
    line(s.risk, pr, 0, rmax, "#3b518b", 1.5);
    g.strokeStyle = "#ddd"; g.beginPath(); g.moveTo(PAD_L, yv(ps, 0.5, 0, 1)); g.lineTo(W - PAD_R, yv(ps, 0.5, 0, 1)); g.stroke();
    for (const [other, vals] of s.shares) {
      const hue = (other * 137.5) % 360;
      line(vals, ps, 0, 1, "hsl(" + hue + ",65%,42%)", 1.2);
    }
    g.fillStyle = "#333"; g.font = "11px sans-serif"; g.textAlign = "center";
    g.fillText("t (s): " + timeOf(0).toFixed(1) + " to " + timeOf(K - 1).toFixed(1), W / 2, PW_H - 4);
    plotCache = { canvas: c, agent: selected };
  }
  function drawPlots(k) {
    if (!plotCache || plotCache.agent !== selected) renderPlots();
    pctx.setTransform(1, 0, 0, 1, 0, 0);
    pctx.drawImage(plotCache.canvas, 0, 0);
    pctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    const X = tx(k);
    pctx.strokeStyle = "#e67e22"; pctx.lineWidth = 1.5;
    pctx.beginPath();
    for (const p of panels()) { pctx.moveTo(X, p.top); pctx.lineTo(X, p.top + p.h); }
    pctx.stroke();
    pctx.fillStyle = "#e67e22"; pctx.font = "11px sans-serif"; pctx.textAlign = "left";
    pctx.fillText("R_i = " + sig(riskOf(k, selected)), Math.min(X + 4, W - 90), panels()[0].top + 12);
  }

  // ------------------------------------------------------------------ tooltip
  function agentText(k, a) {
    const [x, y] = posAt(k, a);
    const v = vecAt(VEL, k, a), u = vecAt(CMD, k, a), ub = vecAt(NOM, k, a);
    const v2 = (p) => (p ? fmt(p[0], 3) + ", " + fmt(p[1], 3) : "-");
    let near = -1, margin = Infinity;
    for (let b = 0; b < N; b++) {
      if (b === a) continue;
      const [xb, yb] = posAt(k, b);
      const m = Math.hypot(x - xb, y - yb) - D.radius[a] - D.radius[b];
      if (m < margin) { margin = m; near = b; }
    }
    const cu = D.accel[a] ? " m/s^2" : " m/s"; // a double integrator commands accelerations
    const lines = [
      D.names[a] + " (#" + a + ")   t = " + timeOf(k).toFixed(2) + " s, step " + D.step_index[k],
      "position  " + fmt(x, 3) + ", " + fmt(y, 3) + " m",
      "velocity  " + v2(v) + " m/s",
      "command   " + v2(u) + cu,
      "nominal   " + v2(ub) + cu,
      "risk R_i  " + sig(riskOf(k, a)) + "   status " + STATUS_NAMES[STATUS[k * N + a]] ,
      "margin    " + (near >= 0 ? fmt(margin, 3) + " m to " + D.names[near] + " (|d| - r_ij)" : "-"),
    ];
    const conf = [];
    for (let p = POFF[k]; p < POFF[k + 1]; p++) {
      if (PI[p] === a) conf.push([PJ[p], PW[p] / 65535, PL[p]]);
      else if (PJ[p] === a) conf.push([PI[p], 1 - PW[p] / 65535, PL[p]]);
    }
    lines.push("in conflict with " + conf.length + (conf.length ? ":" : ""));
    conf.sort((p, q) => q[2] - p[2]);
    for (const [b, w, l] of conf.slice(0, 8)) lines.push("  " + D.names[b] + "  w = " + w.toFixed(3) + "  L = " + sig(l));
    if (conf.length > 8) lines.push("  ... " + (conf.length - 8) + " more");
    return lines.join("\n");
  }
  function pairText(k, p) {
    const [xi, yi] = posAt(k, p.i), [xj, yj] = posAt(k, p.j);
    const d = Math.hypot(xi - xj, yi - yj);
    return [
      D.names[p.i] + " - " + D.names[p.j] + "   t = " + timeOf(k).toFixed(2) + " s",
      "L_ij      " + sig(p.l),
      "w_ij      " + p.w.toFixed(3) + " (" + D.names[p.i] + ")",
      "w_ji      " + (1 - p.w).toFixed(3) + " (" + D.names[p.j] + ")",
      "|d|       " + d.toFixed(3) + " m, margin " + (d - D.radius[p.i] - D.radius[p.j]).toFixed(3) + " m",
    ].join("\n");
  }
  function hitAgent(mx, my) {
    let best = -1, bestD = Infinity;
    for (let a = 0; a < N; a++) {
      const d = Math.hypot(drawn[a].px - mx, drawn[a].py - my);
      if (d <= drawn[a].r_px + 3 && d < bestD) { best = a; bestD = d; }
    }
    return best;
  }
  function hitPair(mx, my) {
    for (const p of drawnPairs) {
      const a = drawn[p.i], b = drawn[p.j];
      const dx = b.px - a.px, dy = b.py - a.py, l2 = dx * dx + dy * dy;
      if (l2 === 0) continue;
      const t = Math.max(0, Math.min(1, ((mx - a.px) * dx + (my - a.py) * dy) / l2));
      if (Math.hypot(a.px + t * dx - mx, a.py + t * dy - my) < 4) return p;
    }
    return null;
  }
  function updateTip() {
    if (!hover) { tip.hidden = true; return; }
    let text = null;
    const a = hitAgent(hover.x, hover.y);
    if (a >= 0) text = agentText(cur, a);
    else { const p = hitPair(hover.x, hover.y); if (p) text = pairText(cur, p); }
    if (!text) { tip.hidden = true; return; }
    tip.textContent = text;
    tip.hidden = false;
    const left = hover.x + 14 + tip.offsetWidth > W ? hover.x - 14 - tip.offsetWidth : hover.x + 14;
    tip.style.left = Math.max(0, left) + "px";
    tip.style.top = Math.max(0, Math.min(H - tip.offsetHeight, hover.y + 12)) + "px";
  }

  // ------------------------------------------------------------------ driving
  function draw() {
    drawScene(cur);
    drawPlots(cur);
    updateTip();
    clock.textContent = "step " + (cur + 1) + " / " + K + "   t = " + timeOf(cur).toFixed(2) + " s";
  }
  function setStep(k) {
    cur = Math.max(0, Math.min(K - 1, Math.round(k)));
    if (Number(slider.value) !== cur) slider.value = String(cur);
    draw();
  }
  slider.max = String(K - 1);
  slider.addEventListener("input", () => setStep(Number(slider.value)));
  let last = 0, carry = 0;
  function tick(now) {
    if (!playing) return;
    const stepS = D.dt * D.stride;
    carry += ((now - last) / 1000) * Number(speedSel.value);
    last = now;
    const adv = Math.floor(carry / stepS);
    if (adv > 0) {
      carry -= adv * stepS;
      if (cur + adv >= K - 1) { setStep(K - 1); setPlaying(false); return; }
      setStep(cur + adv);
    }
    requestAnimationFrame(tick);
  }
  function setPlaying(on) {
    playing = on;
    playBtn.textContent = on ? "Pause" : "Play";
    if (on) {
      if (cur >= K - 1) setStep(0);
      last = performance.now(); carry = 0;
      requestAnimationFrame(tick);
    }
  }
  playBtn.addEventListener("click", () => setPlaying(!playing));
  ringsBox.addEventListener("change", draw);
  let drag = null;
  const mouseAt = (e) => { const r = scene.getBoundingClientRect(); return [e.clientX - r.left, e.clientY - r.top]; };
  scene.addEventListener("mousedown", (e) => {
    const [mx, my] = mouseAt(e);
    drag = { x: mx, y: my, moved: false };
  });
  scene.addEventListener("mousemove", (e) => {
    const [mx, my] = mouseAt(e);
    if (drag && e.buttons & 1) {
      const dx = mx - drag.x, dy = my - drag.y;
      if (drag.moved || Math.hypot(dx, dy) > 3) {
        drag.moved = true;
        VCX -= dx / S; VCY += dy / S;
        drag.x = mx; drag.y = my;
        applyView(); drawScene(cur);
      }
    }
    hover = { x: mx, y: my };
    updateTip();
  });
  scene.addEventListener("mouseleave", () => { hover = null; drag = null; updateTip(); });
  scene.addEventListener("mouseup", (e) => {
    const [mx, my] = mouseAt(e);
    const wasDrag = drag && drag.moved;
    drag = null;
    if (wasDrag) return;
    const a = hitAgent(mx, my);
    if (a >= 0) { selected = a; draw(); }
  });
  scene.addEventListener("wheel", (e) => {
    e.preventDefault();
    const [mx, my] = mouseAt(e);
    const wx = (mx - OX) / S, wy = (OY - my) / S;
    ZOOM = Math.max(0.5, Math.min(200, ZOOM * Math.exp(-e.deltaY * 0.0015)));
    S = S0 * ZOOM;
    VCX = wx - (mx - W / 2) / S; VCY = wy + (my - H / 2) / S;
    applyView(); drawScene(cur); updateTip();
  }, { passive: false });
  scene.addEventListener("dblclick", () => {
    VCX = (X0 + X1) / 2; VCY = (Y0 + Y1) / 2; ZOOM = 1;
    applyView(); draw();
  });
  document.addEventListener("keydown", (e) => {
    if (e.target === speedSel) return;
    if (e.key === "ArrowRight") setStep(cur + 1);
    else if (e.key === "ArrowLeft") setStep(cur - 1);
    else if (e.key === " ") { setPlaying(!playing); e.preventDefault(); }
  });
  window.addEventListener("resize", () => { layout(); draw(); });

  // ------------------------------------------------------------------ header
  document.getElementById("title").textContent = "riskshare view: " + D.title;
  document.getElementById("info").textContent =
    N + " agents, " + D.recorded_steps + " recorded steps" +
    (D.stride > 1 ? " (every " + D.stride + "th shown)" : "") +
    ", dt " + D.dt + " s, share rule " + D.allocation + ", max R_i " + sig(D.risk_max) +
    (D.truncated ? ", truncated bag" : "") + (D.bag ? ", " + D.bag : "") +
    ". Click an agent for its plots; hover for the numbers; wheel zooms, drag pans, " +
    "double-click resets; arrow keys step, space plays.";
  const sw = (css) => '<span class="sw" style="background:' + css + '"></span>';
  const grad = (cols) => "linear-gradient(to right," + cols.join(",") + ")";
  document.getElementById("legend").innerHTML =
    "disc: R_i" + sw(grad([0, 0.25, 0.5, 0.75, 1].map(viridis))) + "log(1+R) / log(1+R_max) &nbsp; " +
    "pair in conflict, each side by its share" + sw(grad([SHARE_COLOURS[0], SHARE_COLOURS[5], SHARE_COLOURS[10]])) +
    "0 to 1 &nbsp; arrows (1 s): " + sw("#111") + "velocity" + sw("#c0392b") + "command" + sw("#888") + "nominal";

  // ------------------------------------------------------------------ read-only API
  window.riskshareView = Object.freeze({
    meta: () => ({
      format: D.format, names: D.names.slice(), steps: K, stamps_ns: D.stamps_ns.slice(),
      step_index: D.step_index.slice(), dt: D.dt, stride: D.stride,
      recorded_steps: D.recorded_steps, risk_max: D.risk_max, extent: D.extent.slice(),
    }),
    state: () => ({
      step: cur, stamp_ns: D.stamps_ns[cur], time_s: timeOf(cur), selected: selected,
      playing: playing, plot_agent: plotCache ? plotCache.agent : null,
      agents: drawn.map((d) => Object.assign({}, d)),
      pairs: drawnPairs.map((p) => Object.assign({}, p)),
    }),
    setStep: (k) => setStep(k),
    select: (a) => { if (a >= 0 && a < N) { selected = a; draw(); } },
    tooltip: () => (tip.hidden ? null : tip.textContent),
    // Times drawScene + drawPlots at every step (performance.now around each frame, up to
    // a one-pixel readback of both canvases, so that the frame is rasterized).
    benchmark: () => {
      const t = [];
      const keep = cur;
      for (let k = 0; k < K; k++) {
        const t0 = performance.now();
        cur = k; drawScene(k); drawPlots(k);
        // Read a pixel back from each canvas: the frame is rasterized, not just recorded.
        ctx.getImageData(0, 0, 1, 1); pctx.getImageData(0, 0, 1, 1);
        t.push(performance.now() - t0);
      }
      setStep(keep);
      t.sort((a, b) => a - b);
      const q = (f) => t[Math.min(t.length - 1, Math.floor(f * t.length))];
      return { frames: t.length, mean_ms: t.reduce((a, b) => a + b, 0) / t.length,
               p50_ms: q(0.5), p95_ms: q(0.95), max_ms: t[t.length - 1] };
    },
  });
  layout();
  setStep(0);
})();

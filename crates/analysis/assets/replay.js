"use strict";
(function () {
  const D = JSON.parse(document.getElementById("replay-data").textContent);
  const N = D.frames;
  const LEG = ["#e377c2", "#2ca02c", "#ff7f0e", "#9467bd"]; // FR FL RR RL
  const CMD = "#d62728", ACT = "#1f77b4";
  const $ = (id) => document.getElementById(id);
  const top = $("top").getContext("2d"), side = $("side").getContext("2d"), plot = $("plot").getContext("2d");
  const scrub = $("scrub"), play = $("play");
  scrub.max = Math.max(0, N - 1);
  let k = 0, playing = false, last = null, tAcc = 0;

  function rot(q, v) { // rotate v by quaternion q = [x, y, z, w]
    const [x, y, z, w] = q, [a, b, c] = v;
    const ix = w * a + y * c - z * b, iy = w * b + z * a - x * c, iz = w * c + x * b - y * a, iw = -x * a - y * b - z * c;
    return [ix * w + iw * -x + iy * -z - iz * -y, iy * w + iw * -y + iz * -x - ix * -z, iz * w + iw * -z + ix * -y - iy * -x];
  }
  function conj(q) { return [-q[0], -q[1], -q[2], q[3]]; }
  function yawOf(q) { const f = rot(q, [1, 0, 0]); return Math.atan2(f[1], f[0]); }
  // the command in world axes (a Base Frame command is rotated by the heading)
  function cmdWorld(i) {
    const c = D.cmd[i];
    if (D.frame === "world") return [c[0], c[1]];
    const y = yawOf(D.quat[i]), s = Math.sin(y), co = Math.cos(y);
    return [co * c[0] - s * c[1], s * c[0] + co * c[1]];
  }
  // the actual velocity in the command frame
  function vCmdFrame(i) {
    if (D.frame === "world") return [D.v[i][0], D.v[i][1]];
    const b = rot(conj(D.quat[i]), D.v[i]);
    return [b[0], b[1]];
  }
  const leg = (arr, i, l) => [arr[i][3 * l], arr[i][3 * l + 1], arr[i][3 * l + 2]];

  function arrow(g, x0, y0, x1, y1, color) {
    const dx = x1 - x0, dy = y1 - y0, L = Math.hypot(dx, dy);
    g.strokeStyle = color; g.fillStyle = color; g.lineWidth = 2.5;
    g.beginPath(); g.moveTo(x0, y0); g.lineTo(x1, y1); g.stroke();
    if (L < 3) return;
    const ux = dx / L, uy = dy / L, h = Math.min(10, L * 0.5);
    g.beginPath(); g.moveTo(x1, y1);
    g.lineTo(x1 - h * ux + h * 0.5 * uy, y1 - h * uy - h * 0.5 * ux);
    g.lineTo(x1 - h * ux - h * 0.5 * uy, y1 - h * uy + h * 0.5 * ux);
    g.closePath(); g.fill();
  }

  function drawTop(i) {
    const W = top.canvas.width, H = top.canvas.height, S = 260; // px per m
    const p = D.pos[i];
    const c = $("follow").checked ? [p[0], p[1]] : [0, 0];
    const X = (x) => W / 2 + (x - c[0]) * S, Y = (y) => H / 2 - (y - c[1]) * S;
    top.clearRect(0, 0, W, H);
    top.strokeStyle = "#eee"; top.lineWidth = 1;
    const g0x = Math.floor((c[0] - W / 2 / S) / 0.5) * 0.5, g0y = Math.floor((c[1] - H / 2 / S) / 0.5) * 0.5;
    for (let x = g0x; x < c[0] + W / 2 / S; x += 0.5) { top.beginPath(); top.moveTo(X(x), 0); top.lineTo(X(x), H); top.stroke(); }
    for (let y = g0y; y < c[1] + H / 2 / S; y += 0.5) { top.beginPath(); top.moveTo(0, Y(y)); top.lineTo(W, Y(y)); top.stroke(); }
    // trail
    top.strokeStyle = "#bbb"; top.lineWidth = 1.5; top.beginPath();
    for (let j = 0; j <= i; j++) { const q = D.pos[j]; if (j === 0) top.moveTo(X(q[0]), Y(q[1])); else top.lineTo(X(q[0]), Y(q[1])); }
    top.stroke();
    // trunk: top face
    const [hx, hy, hz] = D.trunk, q = D.quat[i];
    const corners = [[hx, hy, hz], [hx, -hy, hz], [-hx, -hy, hz], [-hx, hy, hz]].map((v) => { const r = rot(q, v); return [p[0] + r[0], p[1] + r[1]]; });
    top.fillStyle = "rgba(120,120,120,0.35)"; top.strokeStyle = "#333"; top.lineWidth = 1.5;
    top.beginPath(); corners.forEach((v, j) => j ? top.lineTo(X(v[0]), Y(v[1])) : top.moveTo(X(v[0]), Y(v[1]))); top.closePath(); top.fill(); top.stroke();
    const nose = rot(q, [hx, 0, hz]);
    top.fillStyle = "#333"; top.beginPath(); top.arc(X(p[0] + nose[0]), Y(p[1] + nose[1]), 4, 0, 2 * Math.PI); top.fill();
    // legs and wheels
    for (let l = 0; l < 4; l++) {
      const a = leg(D.hips, i, l), b = leg(D.knees, i, l), f = leg(D.feet, i, l);
      top.strokeStyle = LEG[l]; top.lineWidth = 3;
      top.beginPath(); top.moveTo(X(a[0]), Y(a[1])); top.lineTo(X(b[0]), Y(b[1])); top.lineTo(X(f[0]), Y(f[1])); top.stroke();
      if (D.has_wheels && D.wheels[i]) {
        const w = leg(D.wheels, i, l), r = D.wheel_radius;
        top.strokeStyle = "#111"; top.lineWidth = 5;
        top.beginPath(); top.moveTo(X(f[0] - w[0] * r), Y(f[1] - w[1] * r)); top.lineTo(X(f[0] + w[0] * r), Y(f[1] + w[1] * r)); top.stroke();
      } else {
        top.fillStyle = "#111"; top.beginPath(); top.arc(X(f[0]), Y(f[1]), D.foot_radius * S, 0, 2 * Math.PI); top.fill();
      }
    }
    // velocities: 0.5 m per m/s
    const cw = cmdWorld(i), v = D.v[i], A = 0.5;
    arrow(top, X(p[0]), Y(p[1]), X(p[0] + A * cw[0]), Y(p[1] + A * cw[1]), CMD);
    arrow(top, X(p[0]), Y(p[1]), X(p[0] + A * v[0]), Y(p[1] + A * v[1]), ACT);
    top.fillStyle = "#555"; top.font = "12px sans-serif";
    top.fillText("arrows: 0.5 m per m/s", 8, H - 8);
  }

  function drawSide(i) {
    const W = side.canvas.width, H = side.canvas.height, S = 560;
    const p = D.pos[i], q = D.quat[i], y = yawOf(q), fx = Math.cos(y), fy = Math.sin(y);
    // horizontal coordinate: along the heading, relative to the trunk
    const U = (v) => W / 2 + ((v[0] - p[0]) * fx + (v[1] - p[1]) * fy) * S, Z = (z) => H - 30 - z * S;
    side.clearRect(0, 0, W, H);
    side.strokeStyle = "#888"; side.lineWidth = 1; side.beginPath(); side.moveTo(0, Z(0)); side.lineTo(W, Z(0)); side.stroke();
    side.strokeStyle = "#ddd";
    for (let z = 0.1; z < 0.5; z += 0.1) { side.beginPath(); side.moveTo(0, Z(z)); side.lineTo(W, Z(z)); side.stroke(); }
    side.fillStyle = "#777"; side.font = "11px sans-serif";
    for (let z = 0.1; z < 0.45; z += 0.1) side.fillText(z.toFixed(1) + " m", 4, Z(z) - 2);
    const [hx, , hz] = D.trunk;
    const corners = [[hx, 0, hz], [hx, 0, -hz], [-hx, 0, -hz], [-hx, 0, hz]].map((v) => { const r = rot(q, v); return [p[0] + r[0], p[1] + r[1], p[2] + r[2]]; });
    side.fillStyle = "rgba(120,120,120,0.35)"; side.strokeStyle = "#333"; side.lineWidth = 1.5;
    side.beginPath(); corners.forEach((v, j) => j ? side.lineTo(U(v), Z(v[2])) : side.moveTo(U(v), Z(v[2]))); side.closePath(); side.fill(); side.stroke();
    // far-side legs (left: FL, RL) first, lighter
    for (const l of [1, 3, 0, 2]) {
      const a = leg(D.hips, i, l), b = leg(D.knees, i, l), f = leg(D.feet, i, l);
      side.globalAlpha = (l === 1 || l === 3) ? 0.45 : 1;
      side.strokeStyle = LEG[l]; side.lineWidth = 3;
      side.beginPath(); side.moveTo(U(a), Z(a[2])); side.lineTo(U(b), Z(b[2])); side.lineTo(U(f), Z(f[2])); side.stroke();
      const r = D.has_wheels ? D.wheel_radius : D.foot_radius;
      side.strokeStyle = "#111"; side.lineWidth = 1.5;
      side.beginPath(); side.arc(U(f), Z(f[2]), r * S, 0, 2 * Math.PI); side.stroke();
      side.globalAlpha = 1;
    }
    // velocity along the heading and vertical
    const cw = cmdWorld(i), v = D.v[i], A = 0.25;
    const base = [U(p), Z(p[2]) - hz * S - 14];
    arrow(side, base[0], base[1], base[0] + A * (cw[0] * fx + cw[1] * fy) * S, base[1], CMD);
    arrow(side, base[0], base[1] + 6, base[0] + A * (v[0] * fx + v[1] * fy) * S, base[1] + 6 - A * v[2] * S, ACT);
    side.fillStyle = "#555"; side.fillText("height " + p[2].toFixed(3) + " m", W - 110, 16);
  }

  // time plot: commanded and actual v_x, v_y in the command frame
  const vcf = Array.from({ length: N }, (_, i) => vCmdFrame(i));
  let vmin = -0.5, vmax = 0.5;
  for (let i = 0; i < N; i++) for (const x of [D.cmd[i][0], D.cmd[i][1], vcf[i][0], vcf[i][1]]) { vmin = Math.min(vmin, x); vmax = Math.max(vmax, x); }
  $("plotcap").textContent = "v_x (solid) and v_y (dashed) in the " + (D.frame === "world" ? "world" : "body") + " frame, m/s: commanded (red), actual (blue)";
  function drawPlot(i) {
    const W = plot.canvas.width, H = plot.canvas.height, L = 36, R = 8, T = 8, B = 20;
    const T1 = N ? D.t[N - 1] : 1;
    const X = (t) => L + (t / T1) * (W - L - R), Y = (v) => T + (vmax - v) / (vmax - vmin) * (H - T - B);
    plot.clearRect(0, 0, W, H);
    plot.strokeStyle = "#ccc"; plot.lineWidth = 1; plot.strokeRect(L, T, W - L - R, H - T - B);
    plot.beginPath(); plot.moveTo(L, Y(0)); plot.lineTo(W - R, Y(0)); plot.stroke();
    plot.fillStyle = "#555"; plot.font = "11px sans-serif";
    plot.fillText(vmax.toFixed(1), 2, Y(vmax) + 8); plot.fillText(vmin.toFixed(1), 2, Y(vmin)); plot.fillText("0", 20, Y(0) + 4);
    for (let s = 0; s <= T1; s += 2) plot.fillText(s + " s", X(s) - 6, H - 5);
    const line = (f, color, dash) => {
      plot.strokeStyle = color; plot.lineWidth = 1.6; plot.setLineDash(dash); plot.beginPath();
      for (let j = 0; j < N; j++) { const x = X(D.t[j]), y = Y(f(j)); if (j) plot.lineTo(x, y); else plot.moveTo(x, y); }
      plot.stroke(); plot.setLineDash([]);
    };
    line((j) => D.cmd[j][0], CMD, []); line((j) => D.cmd[j][1], CMD, [5, 3]);
    line((j) => vcf[j][0], ACT, []); line((j) => vcf[j][1], ACT, [5, 3]);
    if (N) { plot.strokeStyle = "#000"; plot.beginPath(); plot.moveTo(X(D.t[i]), T); plot.lineTo(X(D.t[i]), H - B); plot.stroke(); }
  }

  function draw(i) {
    if (!N) { $("info").textContent = "no frames" + (D.fell_at !== null ? " (fell at " + D.fell_at + " s)" : ""); return; }
    drawTop(i); drawSide(i); drawPlot(i);
    scrub.value = i;
    $("time").textContent = D.t[i].toFixed(2) + " s";
    const c = D.cmd[i], v = D.v[i], b = vCmdFrame(i);
    let s = "frame " + (i + 1) + "/" + N + "  segment " + D.seg[i] + "  command [" + c.map((x) => x.toFixed(2)).join(", ") + "] (" + D.frame + " frame)\n";
    s += "actual v (" + D.frame + " frame) [" + b.map((x) => x.toFixed(2)).join(", ") + "]  |v_xy| " + Math.hypot(v[0], v[1]).toFixed(2) + " m/s  heading " + (yawOf(D.quat[i]) * 180 / Math.PI).toFixed(1) + " deg  CoT " + D.cot[i].toFixed(3);
    if (D.fell_at !== null) s += "\nthe robot FELL at t = " + D.fell_at.toFixed(2) + " s (end of the replay)";
    $("info").textContent = s;
  }

  function tick(ts) {
    if (!playing) return;
    if (last !== null) tAcc += (ts - last) / 1000 * parseFloat($("rate").value);
    last = ts;
    while (tAcc >= D.dt) { tAcc -= D.dt; k++; }
    if (k >= N - 1) { k = N - 1; playing = false; play.textContent = "Play"; }
    draw(k);
    if (playing) requestAnimationFrame(tick);
  }
  play.onclick = () => {
    playing = !playing; play.textContent = playing ? "Pause" : "Play";
    if (playing) { if (k >= N - 1) k = 0; last = null; tAcc = 0; requestAnimationFrame(tick); }
  };
  scrub.oninput = () => { k = parseInt(scrub.value, 10); draw(k); };
  $("follow").onchange = () => draw(k);
  document.addEventListener("keydown", (e) => {
    if (e.key === " ") { e.preventDefault(); play.onclick(); }
    else if (e.key === "ArrowRight") { k = Math.min(N - 1, k + 1); draw(k); }
    else if (e.key === "ArrowLeft") { k = Math.max(0, k - 1); draw(k); }
  });
  // "#t=3.5" in the address opens the replay at that time
  const m = /t=([0-9.]+)/.exec(location.hash);
  if (m && N) { const t = parseFloat(m[1]); while (k < N - 1 && D.t[k] < t) k++; }
  draw(k);
})();

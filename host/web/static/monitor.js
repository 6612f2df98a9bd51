// fieldplc live monitor: a WebSocket stream from the soft-PLC's web process (host/web/app.py),
// drawn on two canvases; the parameter block is written through POST /api/params, which
// validates it exactly as a Modbus write is validated.
"use strict";

const WINDOW_MS = 10000;          // the traces show the last 10 s
const MAX_KEEP = 4000;            // samples kept per channel
const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b"];

const monitor = {info: null, t: [], ch: {}, received: 0, state: null, editing: null};
window.monitor = monitor;

function $(id) { return document.getElementById(id); }

function el(tag, attrs, text) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

// what each program's two charts draw: [channel, axis label] and the value ranges
const CHARTS = {
  soybean: {
    a: {title: "laser distances (mm): lower and upper beam, above 280 nothing in range",
        chans: ["lower_mm", "upper_mm"],
        lo: 100, hi: 300},
    b: {title: "comb command (Q0.0)", chans: ["comb"], lo: -0.1, hi: 1.1, step: true},
  },
  boom: {
    a: {title: "guidance: heading (deg), offset (cm)", chans: ["heading_deg", "offset_cm"],
        lo: -20, hi: 20},
    b: {title: "boom position and target (mm of the stroke)", chans: ["position_mm", "target_mm"],
        lo: 0, hi: 500, step: true},
  },
};

function setup(info) {
  monitor.info = info;
  $("program").textContent = info.program + " program";
  $("ro").hidden = !info.read_only;
  for (const c of info.channels) monitor.ch[c.name] = [];
  const charts = CHARTS[info.program];
  $("trace-title").textContent = "Live traces, last " + WINDOW_MS / 1000 + " s";
  const legend = $("legend");
  legend.textContent = "";
  let k = 0;
  for (const key of ["a", "b"]) {
    for (const name of charts[key].chans) {
      const s = el("span");
      const sw = el("i");
      sw.style.background = COLORS[k++ % COLORS.length];
      s.appendChild(sw);
      s.appendChild(document.createTextNode(name));
      legend.appendChild(s);
    }
  }
  buildParams(info);
  buildStatus(info);
}

function buildParams(info) {
  const t = $("params");
  t.textContent = "";
  const head = el("tr");
  for (const h of ["parameter", "address", "value", "range", "unit", "new value", ""])
    head.appendChild(el("th", {}, h));
  t.appendChild(head);
  for (const p of info.params) {
    const tr = el("tr", {"data-param": p.name});
    tr.appendChild(el("td", {title: p.source}, p.name));
    tr.appendChild(el("td", {}, p.address));
    tr.appendChild(el("td", {class: "num", id: "pv-" + p.name}, "-"));
    tr.appendChild(el("td", {class: "num"}, p.lo + ".." + p.hi));
    tr.appendChild(el("td", {}, p.unit));
    const td = el("td");
    const input = el("input", {type: "text", name: p.name, id: "pi-" + p.name});
    input.addEventListener("focus", () => { monitor.editing = p.name; });
    input.addEventListener("keydown", (e) => { if (e.key === "Enter") writeParam(p.name); });
    td.appendChild(input);
    tr.appendChild(td);
    const bt = el("td");
    const b = el("button", {id: "pw-" + p.name}, "write");
    b.disabled = info.read_only;
    b.addEventListener("click", () => writeParam(p.name));
    bt.appendChild(b);
    tr.appendChild(bt);
    t.appendChild(tr);
  }
}

function buildStatus(info) {
  const t = $("status");
  t.textContent = "";
  for (const w of info.status_words) {
    const tr = el("tr");
    tr.appendChild(el("td", {title: w.what}, w.name));
    tr.appendChild(el("td", {}, w.address));
    tr.appendChild(el("td", {class: "num", id: "sw-" + w.name}, "-"));
    tr.appendChild(el("td", {}, w.unit));
    t.appendChild(tr);
  }
}

async function writeParam(name) {
  const input = $("pi-" + name);
  const msg = $("param-msg");
  const text = input.value.trim();
  const value = /^-?\d+$/.test(text) ? parseInt(text, 10) : text;
  const body = {};
  body[name] = value;
  try {
    const r = await fetch("/api/params", {method: "POST", body: JSON.stringify(body),
                                          headers: {"Content-Type": "application/json"}});
    const reply = await r.json();
    if (r.ok) {
      msg.className = "msg ok";
      msg.textContent = "written: " + name + " = " + reply.written[name];
      input.value = "";
    } else {
      msg.className = "msg err";
      msg.textContent = "refused: " + reply.error;
    }
  } catch (e) {
    msg.className = "msg err";
    msg.textContent = "refused: the soft-PLC did not answer (" + e + ")";
  }
  monitor.editing = null;
}

function bitsRow(label, bytes, n) {
  const d = el("div", {class: "bits"});
  d.appendChild(document.createTextNode(label + " "));
  for (let b = 0; b < n; b++) {
    for (let k = 0; k < 8; k++) {
      const on = (bytes[b] >> k) & 1;
      d.appendChild(el("span", {class: "bit" + (on ? " set" : ""), title: label + b + "." + k},
                       String(k)));
    }
    d.appendChild(document.createTextNode(" "));
  }
  return d;
}

function machineRows(info, st) {
  const s = st.status;
  if (info.program === "soybean") {
    const last = (name) => { const a = monitor.ch[name]; return a.length ? a[a.length - 1] : 0; };
    return [["plants decided", s.plants], ["objects seen", s.objects],
            ["rejected (weeds)", s.rejected], ["comb", last("comb") ? "open" : "shut"],
            ["lower / upper distance mm", (s.lower_d_x10_mm / 10).toFixed(1) + " / " +
             (s.upper_d_x10_mm / 10).toFixed(1)],
            ["record value c lower / upper", s.lower_c + " / " + s.upper_c],
            ["belt speed mm/s", s.speed_mm_s], ["plants in flight", s.queue],
            ["faults (bits) / events", s.faults + " / " + s.fault_events],
            ["last decision word", s.last_decision]];
  }
  const last = (name) => { const a = monitor.ch[name]; return a.length ? a[a.length - 1] : 0; };
  const travel = last("travel_counts") / (st.params.wheel_counts_per_m || 1);
  return [["travel m", travel.toFixed(2)],
          ["heading deg", last("heading_deg").toFixed(2)],
          ["offset cm", last("offset_cm").toFixed(2)],
          ["boom position mm", (s.position_x10_mm / 10).toFixed(1)],
          ["target mm", (s.target_x10_mm / 10).toFixed(1)],
          ["state", s.state], ["faults (bits)", s.faults], ["vehicle mm/s", s.speed_mm_s],
          ["frames accepted / replaced", s.accepted + " / " + s.replaced],
          ["frames skipped / repeated", s.skipped + " / " + s.repeated]];
}

function showState(st) {
  monitor.state = st;
  const info = monitor.info;
  $("now").textContent = (st.now_ms / 1000).toFixed(1);
  $("scans").textContent = st.scans;
  $("lat").textContent = st.lateness_ms.p50.toFixed(3) + " / " + st.lateness_ms.p99.toFixed(3) +
    " / " + st.lateness_ms.max.toFixed(3) + " ms";
  $("cost").textContent = st.scan_us.p50.toFixed(0) + " / " + st.scan_us.p99.toFixed(0) + " us";
  $("overruns").textContent = st.overruns;
  $("writes").textContent = st.writes_applied + " / " + st.writes_refused;
  const m = $("machine");
  m.textContent = "";
  for (const [k, v] of machineRows(info, st)) {
    const tr = el("tr");
    tr.appendChild(el("th", {}, k));
    tr.appendChild(el("td", {}, String(v)));
    m.appendChild(tr);
  }
  const bits = $("bits");
  bits.textContent = "";
  bits.appendChild(bitsRow("I", st.I, 2));
  bits.appendChild(bitsRow("Q", st.Q, 2));
  const aiw = $("aiw");
  aiw.textContent = "";
  st.AIW.forEach((v, k) => {
    if (v === 0 && k !== 8 && k !== 9) return;
    const tr = el("tr");
    tr.appendChild(el("th", {}, "AIW" + 2 * k));
    tr.appendChild(el("td", {}, String(v)));
    aiw.appendChild(tr);
  });
  for (const [name, v] of Object.entries(st.status)) {
    const c = $("sw-" + name);
    if (c) c.textContent = v;
  }
  for (const [name, v] of Object.entries(st.params)) {
    const c = $("pv-" + name);
    if (c) c.textContent = v;
  }
}

function addSamples(s) {
  const n = s.t.length;
  if (!n) return;
  monitor.received += n;
  $("samples").textContent = monitor.received;
  monitor.t.push(...s.t);
  for (const name of Object.keys(monitor.ch)) monitor.ch[name].push(...(s[name] || []));
  const drop = monitor.t.length - MAX_KEEP;
  if (drop > 0) {
    monitor.t.splice(0, drop);
    for (const name of Object.keys(monitor.ch)) monitor.ch[name].splice(0, drop);
  }
}

function draw(canvas, spec, colorBase) {
  const ctx = canvas.getContext("2d");
  const w = canvas.width, h = canvas.height, pad = 34;
  ctx.clearRect(0, 0, w, h);
  ctx.font = "11px sans-serif";
  ctx.fillStyle = "#555";
  ctx.fillText(spec.title, pad, 12);
  const t = monitor.t;
  if (!t.length) return;
  const t1 = t[t.length - 1], t0 = t1 - WINDOW_MS;
  let lo = spec.lo, hi = spec.hi;
  for (const name of spec.chans) {
    for (const v of monitor.ch[name]) { if (v < lo) lo = v; if (v > hi) hi = v; }
  }
  const x = (tt) => pad + (w - pad - 4) * (tt - t0) / WINDOW_MS;
  const y = (v) => h - 16 - (h - 32) * (v - lo) / (hi - lo || 1);
  ctx.strokeStyle = "#e5e5e5";
  ctx.beginPath();
  for (let k = 0; k <= 4; k++) {
    const v = lo + (hi - lo) * k / 4;
    ctx.moveTo(pad, y(v));
    ctx.lineTo(w - 4, y(v));
    ctx.fillText(v.toFixed(Math.abs(hi - lo) < 10 ? 1 : 0), 2, y(v) + 4);
  }
  for (let s = Math.ceil(t0 / 1000) * 1000; s <= t1; s += 1000) {
    ctx.moveTo(x(s), 16);
    ctx.lineTo(x(s), h - 16);
    ctx.fillText((s / 1000).toFixed(0) + " s", x(s) - 8, h - 3);
  }
  ctx.stroke();
  spec.chans.forEach((name, j) => {
    const vals = monitor.ch[name];
    ctx.strokeStyle = COLORS[(colorBase + j) % COLORS.length];
    ctx.lineWidth = 1.3;
    ctx.beginPath();
    let started = false;
    for (let i = 0; i < t.length; i++) {
      if (t[i] < t0) continue;
      const px = x(t[i]), py = y(vals[i]);
      if (!started) { ctx.moveTo(px, py); started = true; }
      else if (spec.step) { ctx.lineTo(px, y(vals[i - 1])); ctx.lineTo(px, py); }
      else ctx.lineTo(px, py);
    }
    ctx.stroke();
  });
}

function redraw() {
  if (monitor.info) {
    const charts = CHARTS[monitor.info.program];
    draw($("trace-a"), charts.a, 0);
    draw($("trace-b"), charts.b, charts.a.chans.length);
  }
  requestAnimationFrame(redraw);
}

async function loadPlots() {
  try {
    const r = await fetch("/api/plots");
    const plots = await r.json();
    const div = $("plots");
    const names = Object.keys(plots);
    if (!names.length) return;
    div.textContent = "";
    for (const name of names) {
      const p = el("p");
      p.appendChild(el("b", {}, name + " "));
      p.appendChild(document.createTextNode("(" + (plots[name].when || "") + "): "));
      plots[name].files.forEach((f, k) => {
        const a = el("a", {href: "/plots/" + encodeURIComponent(name) + "/" + k,
                           target: "_blank"}, f);
        p.appendChild(a);
        p.appendChild(document.createTextNode(" "));
      });
      div.appendChild(p);
    }
  } catch (e) { /* the figures are optional */ }
}

function connect() {
  const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") +
                           location.host + "/ws");
  ws.onopen = () => { $("conn").textContent = "live"; $("conn").className = "badge on"; };
  ws.onclose = () => {
    $("conn").textContent = "disconnected";
    $("conn").className = "badge off";
    setTimeout(connect, 1000);
  };
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === "hello") { if (!monitor.info) setup(m); }
    else if (m.type === "update") { addSamples(m.samples); showState(m.state); }
  };
}

connect();
loadPlots();
requestAnimationFrame(redraw);

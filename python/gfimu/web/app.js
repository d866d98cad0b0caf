// gfimu-web's page: strip charts of w, dw and a, the latest state and gfimud's STATUS,
// fed by the Server-Sent Events of /events (python/gfimu/web/server.py). No library:
// each chart is a <canvas> drawn here. The data are SI units; w and dw are shown in
// degrees for people.
'use strict';

const WINDOW_S = 10; // s of sample time on the charts
const DEG = 180 / Math.PI;
const COLOURS = ['#d62728', '#2ca02c', '#1f77b4']; // x, y, z
const BACKGROUND = '#ffffff';
const STATUS_ROWS = [
  ['health', 'health'], ['health reason', 'health_reason'], ['ready', 'ready'],
  ['backend', 'backend'], ['backend state', 'backend_state'], ['source', 'backend_source'],
  ['samples', 'samples'], ['dropped', 'dropped'], ['uptime (s)', 'uptime'],
  ['clients', 'clients'], ['release', 'release'],
  ['calibration', 'calibration.source'], ['calibration hash', 'calibration.hash'],
  ['generation', 'calibration.generation'], ['resets', 'filter.resets'],
  ['divergences', 'filter.divergences'], ['sensor faults', 'filter.sensor_faults'],
  ['faulty sensors', 'filter.faulty_sensors'], ['invalid samples', 'filter.invalid_samples'],
  ['time faults', 'filter.time_faults'], ['gaps', 'filter.gaps'],
  ['recording', 'recording.state'], ['events', 'events_total'],
];

const states = []; // the states of the last WINDOW_S s, oldest first
let nEvents = 0;
let dirty = true;
let statusAt = 0;

const $ = (id) => document.getElementById(id);

function fmt(v, digits) {
  if (typeof v !== 'number' || !isFinite(v)) return String(v);
  return v.toFixed(digits);
}

function triple(v, scale, digits) {
  return v.map((x, i) => '<span class="v' + i + '">' + fmt(x * scale, digits) + '</span>').join(' ');
}

function setDaemon(ok, text) {
  const el = $('daemon');
  el.className = ok ? 'ok' : 'bad';
  el.textContent = text;
}

function onState(s) {
  nEvents += 1;
  // A restarted daemon (or another log) starts its clock again: a new trace.
  if (states.length && s.t < states[states.length - 1].t) states.length = 0;
  states.push(s);
  while (states.length && states[0].t < s.t - WINDOW_S) states.shift();
  $('n-events').textContent = nEvents;
  $('seq').textContent = s.seq;
  $('t').textContent = fmt(s.t, 3);
  const w = $('w-latest');
  w.innerHTML = triple(s.w, DEG, 1) + ' &deg;/s';
  w.dataset.w = JSON.stringify(s.w);
  $('dw-latest').innerHTML = triple(s.dw, DEG, 0) + ' &deg;/s&sup2;';
  $('a-latest').innerHTML = triple(s.a, 1, 2) + ' m/s&sup2;';
  $('sign-conf').innerHTML = triple(s.sign_conf, 1, 3);
  const flags = $('flags');
  flags.textContent = s.flags.length ? s.flags.join(', ') : 'none';
  flags.className = s.flags.some((f) => f !== 'low_rate' && f !== 'initialising') ? 'bad' : '';
  $('rpy').innerHTML = triple(s.rpy, DEG, 1) + ' &deg;';
  $('nis').textContent = fmt(s.nis, 2);
  dirty = true;
}

function lookup(obj, path) {
  return path.split('.').reduce((o, k) => (o && typeof o === 'object' ? o[k] : undefined), obj);
}

function onStatus(st) {
  statusAt = Date.now();
  const body = document.createElement('tbody');
  for (const [label, path] of STATUS_ROWS) {
    const v = lookup(st, path);
    if (v === undefined) continue;
    const tr = body.insertRow();
    const th = document.createElement('th');
    th.textContent = label;
    tr.appendChild(th);
    const td = tr.insertCell();
    td.textContent = Array.isArray(v) ? (v.length ? v.join(', ') : 'none')
      : typeof v === 'number' && !Number.isInteger(v) ? fmt(v, 1) : String(v);
    if ((path === 'health' && v !== 'ok') || (path === 'ready' && v !== true)) td.className = 'bad';
  }
  $('status').replaceChild(body, $('status').tBodies[0]);
  const list = $('events');
  list.textContent = '';
  for (const e of (st.events || []).slice(-8).reverse()) {
    const li = document.createElement('li');
    li.textContent = fmt(e.uptime, 1) + ' s: ' + e.event;
    list.appendChild(li);
  }
}

// Axis ticks: about n round steps over [lo, hi].
function ticks(lo, hi, n) {
  const raw = (hi - lo) / n;
  const mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) || raw;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(v);
  return { values: out, digits: Math.max(0, -Math.floor(Math.log10(step))) };
}

function drawChart(canvas) {
  const dpr = window.devicePixelRatio || 1;
  const wCss = canvas.clientWidth;
  const hCss = canvas.clientHeight;
  if (canvas.width !== Math.round(wCss * dpr) || canvas.height !== Math.round(hCss * dpr)) {
    canvas.width = Math.round(wCss * dpr);
    canvas.height = Math.round(hCss * dpr);
  }
  const g = canvas.getContext('2d');
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.fillStyle = BACKGROUND;
  g.fillRect(0, 0, wCss, hCss);
  const key = canvas.dataset.key;
  const scale = canvas.dataset.scale === 'deg' ? DEG : 1;
  const left = 58;
  const right = 8;
  const top = 8;
  const bottom = 22;
  const pw = wCss - left - right;
  const ph = hCss - top - bottom;
  g.font = '11px sans-serif';
  g.fillStyle = '#555';
  if (!states.length || pw <= 0 || ph <= 0) {
    g.fillText('no data', left + 8, top + 16);
    return;
  }
  const t1 = states[states.length - 1].t;
  const t0 = t1 - WINDOW_S;
  let lo = Infinity;
  let hi = -Infinity;
  for (const s of states) {
    for (let i = 0; i < 3; i++) {
      const v = s[key][i] * scale;
      const band = 2 * s[key + '_std'][i] * scale;
      lo = Math.min(lo, v - band);
      hi = Math.max(hi, v + band);
    }
  }
  if (!(hi > lo)) { lo -= 1; hi += 1; }
  const pad = 0.05 * (hi - lo);
  lo -= pad;
  hi += pad;
  const x = (t) => left + ((t - t0) / WINDOW_S) * pw;
  const y = (v) => top + (1 - (v - lo) / (hi - lo)) * ph;

  // Grid and labels.
  g.strokeStyle = '#e3e3e3';
  g.lineWidth = 1;
  g.textAlign = 'right';
  g.textBaseline = 'middle';
  const yt = ticks(lo, hi, 5);
  for (const v of yt.values) {
    g.beginPath();
    g.moveTo(left, y(v));
    g.lineTo(left + pw, y(v));
    g.stroke();
    g.fillText(v.toFixed(yt.digits), left - 4, y(v));
  }
  g.textAlign = 'center';
  g.textBaseline = 'top';
  for (const v of ticks(t0, t1, 8).values) {
    g.beginPath();
    g.moveTo(x(v), top);
    g.lineTo(x(v), top + ph);
    g.stroke();
    g.fillText(v.toFixed(1), x(v), top + ph + 4);
  }
  g.save();
  g.translate(12, top + ph / 2);
  g.rotate(-Math.PI / 2);
  g.textBaseline = 'middle';
  g.fillText(canvas.dataset.unit, 0, 0);
  g.restore();

  g.save();
  g.beginPath();
  g.rect(left, top, pw, ph);
  g.clip();
  // Bands: +/-2 sigma, the state's standard deviations.
  for (let i = 0; i < 3; i++) {
    g.beginPath();
    states.forEach((s, k) => {
      const px = x(s.t);
      const py = y((s[key][i] + 2 * s[key + '_std'][i]) * scale);
      if (k === 0) g.moveTo(px, py); else g.lineTo(px, py);
    });
    for (let k = states.length - 1; k >= 0; k--) {
      const s = states[k];
      g.lineTo(x(s.t), y((s[key][i] - 2 * s[key + '_std'][i]) * scale));
    }
    g.closePath();
    g.globalAlpha = 0.15;
    g.fillStyle = COLOURS[i];
    g.fill();
    g.globalAlpha = 1;
  }
  for (let i = 0; i < 3; i++) {
    g.beginPath();
    states.forEach((s, k) => {
      const px = x(s.t);
      const py = y(s[key][i] * scale);
      if (k === 0) g.moveTo(px, py); else g.lineTo(px, py);
    });
    g.strokeStyle = COLOURS[i];
    g.lineWidth = 2;
    g.stroke();
  }
  g.restore();
  g.strokeStyle = '#999';
  g.strokeRect(left + 0.5, top + 0.5, pw, ph);
}

function frame() {
  if (dirty) {
    dirty = false;
    for (const c of document.querySelectorAll('canvas')) drawChart(c);
  }
  if (statusAt) $('status-age').textContent = Math.round((Date.now() - statusAt) / 1000) + ' s ago';
  window.requestAnimationFrame(frame);
}

function start() {
  $('window').textContent = WINDOW_S;
  const es = new EventSource('events');
  es.addEventListener('state', (e) => onState(JSON.parse(e.data)));
  es.addEventListener('status', (e) => onStatus(JSON.parse(e.data)));
  es.addEventListener('daemon', (e) => {
    const d = JSON.parse(e.data);
    setDaemon(d.reachable, d.reachable ? 'gfimud at ' + d.socket
      : 'daemon not reachable: ' + (d.error || d.socket));
  });
  es.addEventListener('hello', (e) => {
    const h = JSON.parse(e.data);
    document.title = 'gfimu dashboard (' + h.socket + ')';
  });
  // The browser reconnects by itself (the stream's retry: 1 s).
  es.onerror = () => setDaemon(false, 'dashboard server not reachable (gfimu-web); retrying');
  window.addEventListener('resize', () => { dirty = true; });
  window.requestAnimationFrame(frame);
}

start();

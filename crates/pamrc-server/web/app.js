// pamrc dashboard: one small app for every page (overview, rig, session, recordings,
// recording). Data comes from /api/... (JSON) and live streams /api/.../events
// (server-sent events, ~20 frames/s, decimated on the server). What the pages show is
// also kept in window.__pamrc, so tests (and curious users) can read it from the console.
'use strict';

const S = (window.__pamrc = {
  page: null,
  connected: false,
  frames: 0,
  points: 0,
  skipped: 0,
  skippedTotal: 0,
  // Skips told on earlier connections of this page (each connection counts from 0).
  skippedBefore: 0,
  skippedThisConnection: 0,
  // The last step this page has, how far behind the server it is (ms), and how often it
  // dropped a backlog and rejoined the present.
  lastN: null,
  lagMs: 0,
  resyncs: 0,
  lastFrame: null,
  info: null,
  diagram: { windows: [], open: null, last: null, revision: 0 },
  overview: null,
  errors: [],
});

// ----------------------------------------------------------------------------------------
// Small helpers
// ----------------------------------------------------------------------------------------

function h(tag, attrs, ...kids) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === null || v === undefined || v === false) continue;
    if (k === 'class') el.className = v;
    else if (k.startsWith('on')) el.addEventListener(k.slice(2), v);
    else el.setAttribute(k, v === true ? '' : v);
  }
  for (const kid of kids.flat()) {
    if (kid === null || kid === undefined || kid === false) continue;
    el.append(kid instanceof Node ? kid : document.createTextNode(String(kid)));
  }
  return el;
}

const app = () => document.getElementById('app');
const fmtInt = (n) => (n === null || n === undefined ? '–' : Number(n).toLocaleString('en-US'));
const fmt = (x, digits = 2) => (x === null || x === undefined || !isFinite(x) ? '–' : Number(x).toFixed(digits));
const fmtSci = (x) => (x === null || x === undefined || !isFinite(x) ? '–' : Number(x).toExponential(2));
// The attractor switch of a closed-loop diagram (the first load whose attractor differs from
// the first window's, by pamrc_core::reservoir::regime, as Analysis.Bifurcation reports it).
const switchText = (load, change) =>
  load === null || load === undefined
    ? 'The attractor is the same at every load so far (no switch).'
    : `Switch: at ${fmt(load, 1)} N the attractor differs from the first window's (${change}).`;
// The switch rules of pamrc_core::reservoir::switch (Analysis.Bifurcation's switch_rule),
// with what each reads.
const SWITCH_RULES = {
  first_change: 'first change (any attribute)',
  abrupt_change: 'Fig. 7A: first abrupt change',
  frequency_interpolation: 'Fig. 7B: frequency interpolated',
  first_period_two: 'Fig. 7C: first period 2',
  chaos_after_period_four: 'Fig. 7D: chaos after period 4',
};
// One row per rule: its name, its switching load and what it found (the paper's sentence
// on hover).
const switchTable = (switches) =>
  h('table', { class: 'switches' },
    h('thead', {}, h('tr', {}, h('th', {}, 'Rule'), h('th', { class: 'num' }, 'Switch (N)'), h('th', {}, 'What it found'))),
    h('tbody', {}, switches.map((w) => h('tr', { 'data-rule': w.rule, title: `The paper: ${w.paper}` },
      h('td', {}, SWITCH_RULES[w.rule] || w.rule), h('td', { class: 'num' }, fmt(w.load_n, 1)), h('td', {}, w.reason)))));
const pill = (text, cls) => h('span', { class: `pill ${cls || text}` }, text);
const link = (href, text) => h('a', { href }, text);

function ago(unixS) {
  if (!unixS) return '–';
  const d = new Date(unixS * 1000);
  return d.toLocaleString('en-GB', { dateStyle: 'medium', timeStyle: 'medium' });
}

function setConn(on, text) {
  S.connected = on;
  const dot = document.getElementById('conn');
  dot.className = 'dot ' + (on ? 'on' : 'off');
  document.getElementById('conn-text').textContent = text;
}

// A 401 means the login ended (revoked or expired key, server restart): back to the login.
function loginEnded(r, body) {
  if (r.status === 401 && WHO.login_required) {
    WHO = { ...WHO, logged_in: false, controls: false, csrf_token: null };
    renderLogin(body.error);
  }
}

async function getJSON(url) {
  const r = await fetch(url, { headers: { accept: 'application/json' } });
  const body = await r.json().catch(() => ({ error: `${r.status} ${r.statusText}` }));
  if (!r.ok) {
    loginEnded(r, body);
    throw new Error(body.error || `${r.status} ${r.statusText}`);
  }
  return body;
}

// Who the page acts as (GET /api/whoami): the server's mode, the principal, its role,
// whether it gets controls and the CSRF token every control carries.
let WHO = { mode: null, login_required: false, logged_in: false, controls: false, csrf_token: null, principal: null, name: null, role: null };

// Whether the viewer may use the controls of a session or rig of `owner`: operators on
// their own, admins on all, observers on none (the server decides again on every request).
function canControl(owner) {
  if (!WHO.controls) return false;
  if (WHO.mode !== 'keys' || WHO.role === 'admin') return true;
  return !!owner && owner === WHO.name;
}

async function post(url, body) {
  const r = await fetch(url, {
    method: 'POST',
    headers: { 'content-type': 'application/json', 'x-pamrc-csrf': WHO.csrf_token || '' },
    body: JSON.stringify(body || {}),
  });
  const out = await r.json().catch(() => ({}));
  if (!r.ok) {
    loginEnded(r, out);
    throw new Error(out.error || `${r.status} ${r.statusText}`);
  }
  return out;
}

// A page further behind the server than this drops what its browser buffered and rejoins
// the present. The server skips frames for a client whose queue is full, but a paused or
// asleep tab may have a minute of frames held by the browser and the kernel before that
// queue fills; played back, they would show the past as live.
const RESYNC_LAG_MS = 3000;

// One live stream per page; reconnects by itself (EventSource, which sends the last frame's
// id so the server counts what it missed), shown in the header.
let SOURCE = null;
function stream(url, handlers, resumed = false) {
  if (SOURCE) SOURCE.close();
  if (!resumed) Object.assign(S, { lastN: null, lagMs: 0, skipped: 0, skippedTotal: 0, skippedBefore: 0, skippedThisConnection: 0 });
  const es = new EventSource(url);
  SOURCE = es;
  // How far the browser's clock is ahead of the server's, plus the quickest delivery: the
  // least (receipt - queued) seen on this connection. A frame's lag is its excess over it.
  let offsetMs = Infinity;
  es.onopen = () => {
    // A new connection counts its skips from 0 (after it said how many it missed).
    S.skippedBefore += S.skippedThisConnection;
    S.skippedThisConnection = 0;
    setConn(true, 'live');
  };
  es.onerror = () => setConn(false, es.readyState === EventSource.CLOSED ? 'disconnected' : 'reconnecting…');
  for (const [name, fn] of Object.entries(handlers)) {
    es.addEventListener(name, (ev) => {
      // Frames already buffered for a stream this page replaced.
      if (es !== SOURCE) return;
      try {
        const m = JSON.parse(ev.data);
        if (m.sent_unix_ms !== undefined) {
          const d = Date.now() - m.sent_unix_ms;
          offsetMs = Math.min(offsetMs, d);
          S.lagMs = d - offsetMs;
          if (S.lagMs > RESYNC_LAG_MS && S.lastN !== null) {
            S.resyncs += 1;
            const u = new URL(url, location.href);
            u.searchParams.set('since', String(S.lastN));
            stream(u.pathname + u.search, handlers, true);
            return;
          }
        }
        fn(m);
        if (m.last_n !== undefined) S.lastN = m.last_n;
      } catch (e) {
        S.errors.push(String(e));
        console.error(e);
      }
    });
  }
  return es;
}

// ----------------------------------------------------------------------------------------
// Plots (uPlot)
// ----------------------------------------------------------------------------------------

const COLORS = { u: '#1d4ed8', y: '#ea580c', target: '#16a34a', load: '#7c3aed', p: '#0891b2' };

function plotWidth(el) {
  return Math.max(320, Math.floor(el.getBoundingClientRect().width || el.parentElement.clientWidth || 600));
}

function makePlot(el, opts, data) {
  const hooks = { ...opts.hooks, drawSeries: [...((opts.hooks && opts.hooks.drawSeries) || []), drawBars] };
  const p = new uPlot({ width: plotWidth(el), height: opts.height || 260, ...opts, hooks }, data, el);
  const ro = new ResizeObserver(() => p.setSize({ width: plotWidth(el), height: opts.height || 260 }));
  ro.observe(el);
  return p;
}

// A y range around the data (not from 0), padded by a tenth of its span and at least 2.5.
function loadRange(u, lo, hi) {
  if (lo === null || hi === null || !isFinite(lo) || !isFinite(hi)) return [0, 1];
  const pad = Math.max((hi - lo) * 0.1, 2.5);
  return [lo - pad, hi + pad];
}

function lineSeries(label, stroke, extra) {
  return { label, stroke, width: 1.5, points: { show: false }, spanGaps: false, paths: envelopePaths, ...extra };
}

// A line through more points than its plot has pixel columns (a closed loop that swings
// between its extremes every step: 4,000 steps across 1,200 pixels) is drawn as what it
// covers: per pixel column, one bar from the least to the greatest value there and the last
// value of the column before, as thick as the line; points more than a column apart (steps
// the page skipped) are joined by a line. Stroked as one path, its thousands of full-height
// crossings cost a browser without a GPU 130-400 ms a redraw and kept its main thread busy
// all the time; the bars, filled rectangle by rectangle (drawBars, a plot's drawSeries
// hook), cost 5-15 ms (benches/dashboard_page.mjs). Thinner data is stroked as the line
// itself. uPlot calls this as the series' `paths` when the data or scales change.
const linePaths = uPlot.paths.linear();
function envelopePaths(u, seriesIdx, idx0, idx1) {
  const series = u.series[seriesIdx];
  series._bars = null;
  if (idx1 - idx0 + 1 <= u.bbox.width) return linePaths(u, seriesIdx, idx0, idx1);
  const xs = u.data[0];
  const ys = u.data[seriesIdx];
  const bars = [];
  const joins = new Path2D();
  let col = null;
  let lo = 0;
  let hi = 0;
  let last = 0;
  const bar = () => { if (col !== null) bars.push(col, lo, hi); };
  for (let i = idx0; i <= idx1; i++) {
    if (ys[i] === null || ys[i] === undefined) { bar(); col = null; continue; }
    const x = Math.round(u.valToPos(xs[i], 'x', true));
    const y = u.valToPos(ys[i], series.scale, true);
    if (x === col) { lo = Math.min(lo, y); hi = Math.max(hi, y); last = y; continue; }
    bar();
    // From the last value of the column before: up to it in this column's bar (the next
    // column), or along a line (further on).
    const from = col === null || x - col > 1 ? y : last;
    if (col !== null && x - col > 1) { joins.moveTo(col, last); joins.lineTo(x, y); }
    col = x;
    lo = Math.min(from, y);
    hi = Math.max(from, y);
    last = y;
  }
  bar();
  series._bars = bars;
  return { stroke: joins, fill: null, clip: null, band: null, gaps: null, flags: 0 };
}

// Draws the bars envelopePaths left on a series, clipped to the plotting area.
function drawBars(u, seriesIdx) {
  const series = u.series[seriesIdx];
  const bars = series._bars;
  if (!bars || !series.show) return;
  const { ctx, bbox } = u;
  const thickPx = Math.max(1, series.width * devicePixelRatio);
  ctx.save();
  ctx.beginPath();
  ctx.rect(bbox.left, bbox.top, bbox.width, bbox.height);
  ctx.clip();
  ctx.fillStyle = typeof series.stroke === 'function' ? series.stroke(u, seriesIdx) : series.stroke;
  for (let k = 0; k < bars.length; k += 3) ctx.fillRect(bars[k], bars[k + 1] - thickPx / 2, 1, bars[k + 2] - bars[k + 1] + thickPx);
  ctx.restore();
}

function dotSeries(label, fill, size = 4) {
  return { label, stroke: fill, fill, paths: () => null, points: { show: true, size, fill, stroke: fill } };
}

// Points (x, y) sorted by x, as uPlot's aligned data wants them.
function scatter(xs, ys) {
  const idx = xs.map((_, i) => i).sort((a, b) => xs[a] - xs[b]);
  return [idx.map((i) => xs[i]), idx.map((i) => ys[i])];
}

// A rolling buffer of columns.
// The last `max` rows of a table, column by column (as uPlot takes them): it holds up to a
// quarter more between trims, so a push costs O(1) amortised (a trim on every push moved
// the whole table each time: an eighth of a session page's main thread).
class Ring {
  constructor(cols, max) {
    this.cols = Array.from({ length: cols }, () => []);
    this.max = max;
  }
  push(row) {
    for (let i = 0; i < row.length; i++) this.cols[i].push(row[i]);
    if (this.cols[0].length > this.max + (this.max >> 2)) this.trimTo(this.max);
  }
  trimTo(n) {
    const extra = this.cols[0].length - n;
    if (extra > 0) this.cols.forEach((c) => c.splice(0, extra));
  }
  trimX(minX) {
    let k = 0;
    const x = this.cols[0];
    while (k < x.length && x[k] < minX) k++;
    if (k > 0) this.cols.forEach((c) => c.splice(0, k));
  }
}

// ----------------------------------------------------------------------------------------
// Overview
// ----------------------------------------------------------------------------------------

function renderOverview() {
  const root = app();
  root.replaceChildren(
    h('h1', {}, 'Overview'),
    h('p', { class: 'sub' }, 'The rigs this server sees, the sessions running on them, and who holds what. Updates live.'),
    h('div', { class: 'grid stats', id: 'ov-stats' }),
    h('div', { class: 'card' }, h('h2', {}, 'Rigs'), h('div', { id: 'ov-rigs' }), h('div', { id: 'ov-pools' })),
    h('div', { class: 'card' }, h('h2', {}, 'Sessions'), h('div', { id: 'ov-sessions' })),
    h('div', { class: 'card' }, h('h2', {}, 'Queue'), h('div', { id: 'ov-queue' })),
  );
  stream('/api/overview/events', { overview: drawOverview });
}

function drawOverview(o) {
  S.overview = o;
  const online = o.rigs.filter((r) => r.online).length;
  const running = o.sessions.filter((s) => s.state === 'running').length;
  const stat = (k, v) => h('div', { class: 'stat' }, h('div', { class: 'k' }, k), h('div', { class: 'v' }, v));
  document.getElementById('ov-stats').replaceChildren(
    stat('Rigs online', h('span', {}, `${online}`, h('small', {}, ` / ${o.rigs.length}`))),
    stat('Sessions', h('span', {}, `${o.sessions.length}`, h('small', {}, ` (${running} running)`))),
    stat('Steps/s (all sessions)', fmtInt(Math.round(o.sessions.reduce((a, s) => a + (s.steps_per_s || 0), 0)))),
    stat('Up', `${Math.floor(o.uptime_s / 60)} min`),
  );
  document.getElementById('ov-pools').replaceChildren(
    ...(o.pools || []).map((p) => h('p', { class: 'pool', 'data-pool': p.name },
      h('strong', {}, `pool:${p.name}`), ` — ${p.free} of ${p.members.length} free: `,
      p.members.map((m, i) => h('span', { title: m.excluded || 'in the pool' }, i ? ', ' : '', m.compatible ? m.rig_id : h('s', {}, m.rig_id))))),
  );
  const rigRows = o.rigs.map((r) =>
    h(
      'tr',
      { 'data-rig': r.id },
      h('td', {}, link(`/rigs/${encodeURIComponent(r.id)}`, r.id)),
      h('td', {}, `${r.kind}, ${r.timing}`),
      h('td', {}, pill(r.online ? 'online' : 'offline')),
      h('td', {}, r.holder || h('span', { class: 'muted' }, 'free')),
      h('td', {}, r.session_id ? link(`/sessions/${encodeURIComponent(r.session_id)}`, r.session_id) : h('span', { class: 'muted' }, '–')),
      h('td', { class: 'num' }, fmt(r.load_n, 1)),
      h('td', { class: 'num' }, fmtInt(r.steps_seen)),
      h('td', { class: 'num' }, fmtInt(r.late_steps)),
      h('td', {}, r.watchdog_tripped ? pill('tripped', 'failed') : `${fmtInt(r.watchdog_trips)} trips`),
    ),
  );
  document.getElementById('ov-rigs').replaceChildren(
    o.rigs.length
      ? h(
          'table',
          {},
          h('thead', {}, h('tr', {}, ['Rig', 'Kind', 'Status', 'Holder', 'Session'].map((t) => h('th', {}, t)), ['Load (N)', 'Steps seen', 'Late steps'].map((t) => h('th', { class: 'num' }, t)), h('th', {}, 'Watchdog'))),
          h('tbody', {}, rigRows),
        )
      : h('div', { class: 'empty' }, 'No rig yet. Start the server with --sim N, or a rig agent (pamrc rig sim).'),
  );
  const sessRows = o.sessions.map((s) =>
    h(
      'tr',
      { 'data-session': s.id },
      h('td', {}, link(`/sessions/${encodeURIComponent(s.id)}`, s.id)),
      h('td', {}, s.owner),
      h('td', {}, s.rig_ids.join(', ')),
      h('td', {}, pill(s.state)),
      h('td', {}, pill(s.mode)),
      h('td', {}, s.phase || h('span', { class: 'muted' }, '–')),
      h('td', { class: 'num' }, fmtInt(s.steps)),
      h('td', { class: 'num' }, s.steps_per_s === null ? '–' : fmtInt(Math.round(s.steps_per_s))),
      h('td', {}, s.recording_id ? link(`/recordings/${encodeURIComponent(s.recording_id)}`, s.recording_id) : h('span', { class: 'muted' }, 'not recorded')),
    ),
  );
  document.getElementById('ov-sessions').replaceChildren(
    o.sessions.length
      ? h(
          'table',
          {},
          h('thead', {}, h('tr', {}, ['Session', 'Owner', 'Rigs', 'State', 'Mode', 'Phase'].map((t) => h('th', {}, t)), ['Steps', 'Steps/s'].map((t) => h('th', { class: 'num' }, t)), h('th', {}, 'Recording'))),
          h('tbody', {}, sessRows),
        )
      : h('div', { class: 'empty' }, 'No session. Clients create them through the gRPC API (Python: client.create_session, or pamrc demo).'),
  );
  drawQueue(o.queue);
}

// The experiment queue: queued and running items in order, and each rig's queue.
function drawQueue(q) {
  const el = document.getElementById('ov-queue');
  if (!q) {
    el.replaceChildren(h('div', { class: 'empty' }, 'The queue is starting.'));
    return;
  }
  const itemRows = q.items.map((i) =>
    h(
      'tr',
      { 'data-queue-item': i.id },
      h('td', {}, i.id),
      h('td', {}, i.label || h('span', { class: 'muted' }, '–')),
      h('td', {}, i.owner),
      h('td', {}, i.rig_ids.join(', ')),
      h('td', {}, pill(i.state)),
      h('td', { class: 'num' }, i.state === 'queued' ? `${i.position}` : '–'),
      h('td', { class: 'num' }, `${fmtInt(i.done_steps)} / ${fmtInt(i.total_steps)}`),
      h('td', {}, i.session_id ? link(`/sessions/${encodeURIComponent(i.session_id)}`, i.session_id) : h('span', { class: 'muted' }, '–')),
    ),
  );
  const rigNotes = q.rigs
    .filter((r) => r.paused || r.blocked_by)
    .map((r) => h('div', { class: 'muted' }, `${r.rig_id}: ${r.paused ? 'paused by an admin' : `waits for ${r.blocked_by}`} (${r.queued} queued)`));
  el.replaceChildren(
    q.items.length
      ? h(
          'table',
          {},
          h('thead', {}, h('tr', {}, ['Item', 'Label', 'Owner', 'Rigs', 'State'].map((t) => h('th', {}, t)), ['Position', 'Steps'].map((t) => h('th', { class: 'num' }, t)), h('th', {}, 'Session'))),
          h('tbody', {}, itemRows),
        )
      : h('div', { class: 'empty' }, 'Nothing queued. Submit a protocol: pamrc queue submit FILE.json --rig RIG, or client.queue.submit in Python.'),
    ...rigNotes,
  );
}

// ----------------------------------------------------------------------------------------
// Rig
// ----------------------------------------------------------------------------------------

const RIG_WINDOW_S = 30;

function renderRig(id) {
  const root = app();
  root.replaceChildren(
    h('p', { class: 'sub' }, link('/', '← Overview')),
    h('h1', {}, `Rig ${id}`, h('span', { id: 'rig-pill' })),
    h('div', { class: 'kv', id: 'rig-kv' }),
    h('div', { class: 'notice hidden', id: 'skip-note' }),
    h('div', { class: 'card', id: 'rig-controls-card', style: 'display:none' }, h('h2', {}, 'Controls'), h('div', { class: 'controls', id: 'rig-controls' })),
    h('div', { class: 'grid two', id: 'rig-plots' }),
  );
  let plots = null;
  // The load of a granted rig (through its session when one runs on it), for its holder
  // and admins; the field keeps what was typed while the info refreshes.
  const loadInput = h('input', { type: 'number', step: '1', id: 'rig-load-n', style: 'width:7em' });
  const drawControls = (r) => {
    const card = document.getElementById('rig-controls-card');
    if (!r.holder || !canControl(r.holder)) { card.style.display = 'none'; card.querySelector('#rig-controls').replaceChildren(); return; }
    if (card.style.display !== 'none') return;
    card.style.display = '';
    loadInput.min = r.load_limits_n[0];
    loadInput.max = r.load_limits_n[1];
    if (!loadInput.value && isFinite(r.load_n)) loadInput.value = Math.round(r.load_n);
    const set = async () => {
      try {
        const out = await post(`/api/rigs/${encodeURIComponent(id)}/load`, { load_n: Number(loadInput.value) });
        document.getElementById('rig-load-note').textContent = `from step ${fmtInt(out.from_step)}`;
      } catch (e) { alert(e.message); }
    };
    document.getElementById('rig-controls').replaceChildren(
      h('label', {}, 'Load ', loadInput, ' N ', h('small', { class: 'muted' }, `(${r.load_limits_n.join('–')} N)`)),
      h('button', { id: 'rig-load-set', onclick: set }, 'Set the load'),
      h('span', { class: 'legend-note', id: 'rig-load-note' }, `held by ${r.holder}; as ${WHO.principal}`),
    );
  };
  let rings = null;
  let info = null;
  const build = (r) => {
    info = r;
    const names = [...r.sensors.map((s) => `${s.name} (${s.unit})`), 'applied pressure (MPa)'];
    rings = names.map(() => new Ring(2, 200000));
    const container = document.getElementById('rig-plots');
    container.replaceChildren();
    plots = names.map((name, i) => {
      const el = h('div', { class: 'plot' });
      container.append(h('div', { class: 'card' }, h('h2', {}, name), el));
      return makePlot(
        el,
        {
          height: 200,
          scales: { x: { time: false } },
          axes: [{ label: 't (s)' }, {}],
          series: [{ label: 't (s)' }, i < r.sensors.length ? lineSeries(name, COLORS.u) : lineSeries(name, COLORS.p, { paths: uPlot.paths.stepped({ align: 1 }) })],
          legend: { show: false },
        },
        [[], []],
      );
    });
  };
  const drawInfo = (r) => {
    S.info = r;
    document.getElementById('rig-pill').replaceChildren(pill(r.online ? 'online' : 'offline'));
    const kv = (k, v) => h('span', {}, `${k} `, h('b', {}, v));
    document.getElementById('rig-kv').replaceChildren(
      kv('kind', `${r.kind}, ${r.timing}`),
      kv('τ', `${r.tau_s} s`),
      kv('L', `${r.subsamples} sub-samples`),
      kv('pressure', `${r.pressure_limits_mpa.join('–')} MPa`),
      kv('load', `${fmt(r.load_n, 1)} N`),
      kv('holder', r.holder || 'free'),
      kv('session', r.session_id || '–'),
      kv('steps seen', fmtInt(r.steps_seen)),
      kv('late', fmtInt(r.late_steps)),
    );
    drawControls(r);
    if (!plots) build(r);
  };
  stream(`/api/rigs/${encodeURIComponent(id)}/events`, {
    info: drawInfo,
    samples: (m) => {
      if (!plots) return;
      noteSkipped(m);
      const f = m.frame;
      const L = info.subsamples;
      const M = info.sensors.length;
      for (const s of f.samples) {
        for (let k = 0; k < L; k++) {
          const t = s.t_s + (k * info.tau_s) / L;
          for (let j = 0; j < M; j++) rings[j].push([t, s.values[k * M + j]]);
        }
        rings[M].push([s.t_s, s.applied_pressure_mpa]);
        S.points += 1;
      }
      S.frames += 1;
      S.lastFrame = f;
      scheduleDraw(() => {
        const tEnd = Math.max(...rings.map((r) => (r.cols[0].length ? r.cols[0][r.cols[0].length - 1] : 0)));
        rings.forEach((r, i) => {
          r.trimX(tEnd - RIG_WINDOW_S);
          plots[i].setData(r.cols);
        });
      });
    },
  });
}

// ----------------------------------------------------------------------------------------
// Session
// ----------------------------------------------------------------------------------------

const SESSION_POINTS = 4000;

function noteSkipped(m) {
  S.skipped = m.skipped;
  S.skippedThisConnection = m.skipped_total;
  S.skippedTotal = S.skippedBefore + S.skippedThisConnection;
  const note = document.getElementById('skip-note');
  if (!note) return;
  if (S.skippedTotal > 0) {
    note.classList.remove('hidden');
    note.textContent = `This page fell behind and skipped ${fmtInt(S.skippedTotal)} steps in all (${fmtInt(m.skipped)} just now); the session itself never waits for it.`;
  }
}

// The live plots are redrawn at most every DRAW_INTERVAL_MS, with the newest data (what
// arrived in between is drawn together). Redrawn on every animation frame, a session page
// watching a loop that runs as fast as the twin goes kept a whole core busy painting its
// canvases (benches/dashboard_page.mjs measures it), and a browser without a GPU then had no
// time left for anything else: a screenshot of it took over 30 s.
const DRAW_INTERVAL_MS = 200;
let drawQueued = false;
let lastDrawMs = -Infinity;
function scheduleDraw(fn) {
  S.pendingDraw = fn;
  if (drawQueued) return;
  drawQueued = true;
  const run = () => {
    drawQueued = false;
    lastDrawMs = performance.now();
    const f = S.pendingDraw;
    S.pendingDraw = null;
    if (f) f();
  };
  const waitMs = Math.max(0, lastDrawMs + DRAW_INTERVAL_MS - performance.now());
  // A hidden tab gets no animation frames: it draws on the timer alone.
  setTimeout(() => (document.hidden ? run() : requestAnimationFrame(run)), waitMs);
}

function renderSession(id) {
  const root = app();
  let kind = 'extrema';
  root.replaceChildren(
    h('p', { class: 'sub' }, link('/', '← Overview')),
    h('h1', {}, `Session ${id}`, h('span', { id: 'ses-pills' })),
    h('div', { class: 'kv', id: 'ses-kv' }),
    h('div', { class: 'grid stats', id: 'ses-stats' }),
    h('div', { class: 'notice hidden', id: 'skip-note' }),
    h('div', { class: 'card', id: 'ses-controls-card', style: 'display:none' }, h('h2', {}, 'Controls'), h('div', { class: 'controls', id: 'ses-controls' })),
    h('div', { class: 'card' }, h('h2', {}, 'Command u\u2099, readout \u0177\u2099 and target'), h('p', { class: 'hint', id: 'series-hint' }, 'Waiting for steps: the plot fills as the session runs.'), h('div', { class: 'plot', id: 'p-series' })),
    h('div', { class: 'card' }, h('h2', {}, 'Load'), h('p', { class: 'hint' }, 'The load of every closed-loop window of the diagram below (from its first step to its last), then of the steps in the plot above.'), h('div', { class: 'plot', id: 'p-load' })),
    h(
      'div',
      { class: 'card' },
      h('div', { class: 'controls', style: 'justify-content:space-between' },
        h('h2', {}, 'Closed-loop bifurcation diagram'),
        h('div', { class: 'seg', id: 'kind-seg' },
          h('button', { class: 'on', 'data-kind': 'extrema', onclick: () => setKind('extrema') }, 'local extrema'),
          h('button', { 'data-kind': 'values', onclick: () => setKind('values') }, 'last values'))),
      h('p', { class: 'hint', id: 'diag-hint' }, 'One column per load window of the closed loop, after its first 1,000 steps; a column appears when the load moves on (paper Fig. 7).'),
      h('div', { class: 'plot', id: 'p-diagram' }),
      h('h2', { style: 'margin-top:14px' }, 'Dominant period per load'),
      h('div', { class: 'plot', id: 'p-period' }),
      h('h2', { style: 'margin-top:14px' }, 'The switch, read by each of the paper\u2019s rules'),
      h('div', { id: 'diag-switches' }, h('p', { class: 'hint' }, 'Once two load windows are complete.')),
    ),
    h(
      'div',
      { class: 'grid two' },
      h('div', { class: 'card' }, h('h2', { id: 'spec-title' }, 'Power spectrum of the last window'), h('div', { class: 'plot', id: 'p-spectrum' })),
      h('div', { class: 'card' }, h('h2', { id: 'rmap-title' }, 'Return map (u\u2099, u\u2099\u208a\u2081) of the last window'), h('div', { class: 'plot', id: 'p-return' })),
    ),
  );
  S.diagram = { windows: [], open: null, last: null, revision: 0 };
  const ring = new Ring(5, SESSION_POINTS);
  // The Load panel: each closed-loop window of the diagram as its first and last step (the
  // diagram's columns over the whole session, so its loads show whatever the steps plot
  // still holds), then the recent steps' own loads; one point per step number.
  const loadSeries = () => {
    const at = new Map();
    const ws = S.diagram.windows.concat(S.diagram.open ? [S.diagram.open] : []);
    // After a window, a gap (the line breaks) until the next window or step the page has:
    // the window being filled is not published until it completes.
    for (const w of ws) at.set(w.first_step + Math.max(w.steps, 1), null);
    for (const w of ws) {
      at.set(w.first_step, w.load_n);
      if (w.steps > 1) at.set(w.first_step + w.steps - 1, w.load_n);
    }
    const [xs, ls] = [ring.cols[0], ring.cols[4]];
    for (let i = 0; i < xs.length; i++) if (ls[i] !== null && isFinite(ls[i])) at.set(xs[i], ls[i]);
    const ns = [...at.keys()].sort((a, b) => a - b);
    return [ns, ns.map((n) => at.get(n))];
  };
  // For tests: the range of the loads the Load panel holds.
  S.loadsDrawn = () => {
    const ys = loadSeries()[1].filter((v) => v !== null);
    return { min: Math.min(...ys), max: Math.max(...ys), points: ys.length };
  };
  const pSeries = makePlot(document.getElementById('p-series'), {
    height: 280,
    scales: { x: { time: false } },
    axes: [{ label: 'step n' }, { label: 'MPa' }],
    series: [{ label: 'n' }, lineSeries('u\u2099 (MPa)', COLORS.u), lineSeries('\u0177\u2099', COLORS.y), lineSeries('target', COLORS.target, { dash: [4, 3] })],
  }, [[], [], [], []]);
  // The load's own range (uPlot's default starts a positive axis at 0: a 100 -> 125 N sweep
  // drew as a flat line), at least 5 N tall; the range drawn is on the element for tests.
  const loadEl = document.getElementById('p-load');
  const pLoad = makePlot(loadEl, {
    height: 140,
    scales: { x: { time: false }, y: { range: loadRange } },
    axes: [{ label: 'step n' }, { label: 'N' }],
    series: [{ label: 'n' }, lineSeries('load (N)', COLORS.load, { paths: uPlot.paths.stepped({ align: 1 }) })],
    legend: { show: false },
    hooks: { setScale: [(u, key) => { if (key === 'y') loadEl.dataset.range = `${u.scales.y.min},${u.scales.y.max}`; }] },
  }, [[], []]);
  const pDiagram = makePlot(document.getElementById('p-diagram'), {
    height: 320,
    scales: { x: { time: false } },
    axes: [{ label: 'load (N)' }, { label: 'u (MPa)' }],
    series: [{ label: 'load (N)' }, dotSeries('u (MPa)', COLORS.u, 3)],
    legend: { show: false },
  }, [[], []]);
  const pPeriod = makePlot(document.getElementById('p-period'), {
    height: 170,
    scales: { x: { time: false } },
    axes: [{ label: 'load (N)' }, { label: 'period (s)' }],
    series: [{ label: 'load (N)' }, dotSeries('dominant period (s)', COLORS.y, 6)],
    legend: { show: false },
  }, [[], []]);
  const pSpec = makePlot(document.getElementById('p-spectrum'), {
    height: 240,
    scales: { x: { time: false }, y: { distr: 3 } },
    axes: [{ label: 'frequency (Hz)' }, { label: 'PSD (MPa\u00b2/Hz)', size: 70, values: (u, vals) => vals.map((v) => (v === null ? '' : Number(v).toExponential(0))) }],
    series: [{ label: 'Hz' }, lineSeries('PSD', COLORS.p)],
    legend: { show: false },
  }, [[], []]);
  const pReturn = makePlot(document.getElementById('p-return'), {
    height: 240,
    scales: { x: { time: false } },
    axes: [{ label: 'u\u2099 (MPa)' }, { label: 'u\u2099\u208a\u2081 (MPa)' }],
    series: [{ label: 'u\u2099' }, dotSeries('u\u2099\u208a\u2081', COLORS.u, 3)],
    legend: { show: false },
  }, [[], []]);

  function setKind(k) {
    kind = k;
    document.querySelectorAll('#kind-seg button').forEach((b) => b.classList.toggle('on', b.dataset.kind === k));
    drawDiagram();
  }

  function drawDiagram() {
    const d = S.diagram;
    const cols = d.open ? [...d.windows, d.open] : d.windows;
    const xs = [];
    const ys = [];
    for (const w of cols) for (const v of w[kind].values) { xs.push(w.load_n); ys.push(v); }
    pDiagram.setData(scatter(xs, ys));
    const per = cols.filter((w) => w.extrema.dominant_period_s !== null);
    pPeriod.setData(scatter(per.map((w) => w.load_n), per.map((w) => w.extrema.dominant_period_s)));
    document.getElementById('diag-hint').textContent =
      `${d.windows.length} load window${d.windows.length === 1 ? '' : 's'} complete` +
      (d.open ? `, the ${fmt(d.open.load_n, 1)} N window as far as it went` : '') +
      '. One column per load window of the closed loop, after its first 1,000 steps; a column appears when the load moves on (paper Fig. 7). ' +
      (d.windows.length > 1 ? switchText(d.switch_load_n, d.switch_change) : '');
    if (d.windows.length > 1 && d.switches && d.switches.length) document.getElementById('diag-switches').replaceChildren(switchTable(d.switches));
    if (d.last) {
      const f = d.last.frequency_hz.slice(1);
      const p = d.last.power.slice(1).map((x) => (x > 0 ? x : null));
      pSpec.setData([f, p]);
      const u = d.last.u_mpa;
      pReturn.setData(scatter(u.slice(0, -1), u.slice(1)));
      document.getElementById('spec-title').textContent = `Power spectrum of the last window (${fmt(d.last.load_n, 1)} N)`;
      document.getElementById('rmap-title').textContent = `Return map (u\u2099, u\u2099\u208a\u2081) at ${fmt(d.last.load_n, 1)} N`;
    }
  }

  const drawInfo = (s) => {
    S.info = s;
    document.getElementById('ses-pills').replaceChildren(pill(s.state), ' ', pill(`${s.mode} loop`, s.mode));
    const kv = (k, v) => h('span', {}, `${k} `, h('b', {}, v));
    document.getElementById('ses-kv').replaceChildren(
      kv('owner', s.owner),
      kv('rigs', s.rig_ids.join(', ')),
      kv('sensors', s.sensors.join(', ')),
      kv('state dimension', s.state_dim),
      kv('phase', s.phase || 'idle'),
      kv('recording', s.recording_id || 'none'),
      ...(s.error ? [kv('error', s.error)] : []),
    );
    const stat = (k, v) => h('div', { class: 'stat' }, h('div', { class: 'k' }, k), h('div', { class: 'v' }, v));
    const last = S.lastFrame;
    const lastLoad = S.diagram.open || S.diagram.windows[S.diagram.windows.length - 1];
    const load = last && last.load.length && last.load[0].length ? last.load[0][last.load[0].length - 1] : lastLoad ? lastLoad.load_n : null;
    const nmse = s.last_train ? s.last_train.train_nmse : null;
    S.loadShown = load;
    document.getElementById('ses-stats').replaceChildren(
      stat('Steps', fmtInt(s.steps)),
      stat('Steps/s', s.steps_per_s === null ? '–' : fmtInt(Math.round(s.steps_per_s))),
      stat('Load', h('span', {}, fmt(load, 1), h('small', {}, ' N'))),
      stat('Training NMSE', nmse && nmse.length ? fmtSci(nmse[0]) : '–'),
      stat('Phases queued', fmtInt(s.queued_phases)),
    );
    drawControls(s);
  };

  // Rebuilt only when what they offer changes (a button replaced under the pointer would
  // swallow the click: the info arrives several times a second).
  let controlsKey = null;
  const drawControls = (s) => {
    const card = document.getElementById('ses-controls-card');
    const allowed = canControl(s.owner) && s.state !== 'deleted';
    const key = `${allowed}|${s.state}|${s.mode}`;
    if (key === controlsKey) return;
    controlsKey = key;
    if (!allowed) { card.style.display = 'none'; card.querySelector('#ses-controls').replaceChildren(); return; }
    card.style.display = '';
    const run = async (fn) => {
      try { await fn(); } catch (e) { alert(e.message); }
    };
    const running = s.state === 'running';
    document.getElementById('ses-controls').replaceChildren(
      h('button', { class: 'danger', disabled: !running, onclick: () => run(() => post(`/api/sessions/${encodeURIComponent(id)}/stop`)) }, 'Stop the session'),
      h('button', { disabled: !running || s.mode === 'closed', onclick: () => run(() => post(`/api/sessions/${encodeURIComponent(id)}/mode`, { closed: true })) }, 'Close the loop'),
      h('button', { disabled: !running || s.mode === 'open', onclick: () => run(() => post(`/api/sessions/${encodeURIComponent(id)}/mode`, { closed: false })) }, 'Open the loop'),
      h('span', { class: 'legend-note' }, `as ${WHO.principal}`),
    );
  };

  stream(`/api/sessions/${encodeURIComponent(id)}/events`, {
    info: drawInfo,
    steps: (m) => {
      noteSkipped(m);
      const f = m.frame;
      S.frames += 1;
      if (!f.n.length) return;
      S.lastFrame = f;
      // The Load figure follows the steps (an idle session's info, sent once, comes before
      // its last steps).
      const lastLoad = f.load.length && f.load[0].length ? f.load[0][f.load[0].length - 1] : null;
      if (S.info && lastLoad !== null && lastLoad !== S.loadShown) drawInfo(S.info);
      for (let i = 0; i < f.n.length; i++) {
        ring.push([f.n[i], f.u[0] ? f.u[0][i] : null, f.y[0] ? f.y[0][i] : null, f.target[0] ? f.target[0][i] : null, f.load[0] ? f.load[0][i] : null]);
      }
      S.points += f.n.length;
      if (S.points === f.n.length) {
        document.getElementById('series-hint').textContent = 'The last few thousand steps since this page opened (decimated on the server). In closed loop the readout\u2019s output, clamped, is the next command.';
      }
      scheduleDraw(() => {
        ring.trimTo(SESSION_POINTS);
        pSeries.setData(ring.cols.slice(0, 4));
        pLoad.setData(loadSeries());
      });
    },
    diagram: (d) => {
      const D = S.diagram;
      D.switch_load_n = d.switch_load_n;
      D.switch_change = d.switch_change;
      D.switches = d.switches;
      // Windows arrive once each; a reconnect resends them all.
      for (const w of d.windows) D.windows[w.index] = w;
      D.windows = D.windows.filter(Boolean);
      D.open = d.open;
      if (d.last) D.last = d.last;
      D.revision = d.revision;
      drawDiagram();
      // Once per window: drawn now (a scheduled draw would replace the steps' pending one).
      pLoad.setData(loadSeries());
    },
    end: (e) => {
      setConn(false, 'session ended');
      if (SOURCE) SOURCE.close();
      const note = document.getElementById('skip-note');
      note.classList.remove('hidden');
      note.textContent = `This session has ended (${e.reason}). Its recording, if any, is on the Recordings page.`;
    },
  });
}

// ----------------------------------------------------------------------------------------
// Bookings
// ----------------------------------------------------------------------------------------

function utcDay(ms) { return new Date(ms).toISOString().slice(0, 10); }
function utcTime(ms) { return new Date(ms).toISOString().slice(11, 16); }

async function renderBookings() {
  const root = app();
  root.replaceChildren(
    h('h1', {}, 'Bookings'),
    h('p', { class: 'sub' }, 'Who has booked which rig or pool, and when (UTC). During an approved booking only its principal and admins may use its rigs. ',
      h('a', { href: '/api/bookings.ics', id: 'ics-link' }, 'iCalendar feed'), ' for your own calendar; book with ', h('code', {}, 'pamrc book add'), '.'),
    h('div', { class: 'card', id: 'book-rules' }),
    h('div', { class: 'card', id: 'book-week' }, h('p', { class: 'muted' }, 'Loading…')),
    h('div', { class: 'card', id: 'book-list' }),
  );
  setConn(true, 'up to date');
  const load = async () => {
    const d = await getJSON('/api/bookings');
    S.bookings = d.bookings;
    const r = d.rules;
    document.getElementById('book-rules').replaceChildren(
      h('p', {}, `Rules: at most ${r.max_hours_per_week} h per principal per week, up to ${r.horizon_days} days ahead, approval ${r.approval}; sessions in a booking's way are warned ${Math.round(r.warn_before_s)} s before it begins and ended at its start.`),
    );
    // Two weeks from this week's Monday, one column per day.
    const now = Date.now();
    const day0 = Math.floor(now / 86400000);
    const monday = (day0 - ((day0 + 3) % 7)) * 86400000;
    const weeks = [0, 1].map((w) => {
      const cells = [...Array(7).keys()].map((k) => {
        const start = monday + (w * 7 + k) * 86400000;
        const end = start + 86400000;
        const inDay = d.bookings.filter((b) => b.start_unix_ms < end && b.end_unix_ms > start);
        return h('td', { class: utcDay(now) === utcDay(start) ? 'today' : '' },
          h('div', { class: 'day' }, utcDay(start)),
          inDay.map((b) => h('div', { class: `slot ${b.state}`, 'data-booking': b.booking_id, title: b.note || '' },
            `${utcTime(Math.max(b.start_unix_ms, start))}–${b.end_unix_ms >= end ? '24:00' : utcTime(b.end_unix_ms)} ${b.target} · ${b.principal}`)));
      });
      return h('tr', {}, cells);
    });
    document.getElementById('book-week').replaceChildren(
      h('table', { class: 'calendar' }, h('thead', {}, h('tr', {}, ['Mon', 'Tue', 'Wed', 'Thu', 'Fri', 'Sat', 'Sun'].map((t) => h('th', {}, t)))), h('tbody', {}, weeks)),
    );
    const rows = d.bookings.map((b) => h('tr', { 'data-booking': b.booking_id },
      h('td', {}, b.booking_id), h('td', {}, b.principal), h('td', {}, b.target), h('td', {}, b.rig_ids.join(', ')),
      h('td', {}, `${utcDay(b.start_unix_ms)} ${utcTime(b.start_unix_ms)}`), h('td', {}, `${utcDay(b.end_unix_ms)} ${utcTime(b.end_unix_ms)}`),
      h('td', {}, pill(b.state)), h('td', {}, b.note)));
    document.getElementById('book-list').replaceChildren(
      d.bookings.length
        ? h('table', {}, h('thead', {}, h('tr', {}, ['Booking', 'Principal', 'Booked', 'Rigs', 'From (UTC)', 'To (UTC)', 'State', 'Note'].map((t) => h('th', {}, t)))), h('tbody', {}, rows))
        : h('div', { class: 'empty' }, 'No booking from a week ago to the horizon. Book a rig with pamrc book add RIG --from ... --to ...'),
    );
  };
  await load();
  const timer = setInterval(() => { if (S.page !== 'bookings') clearInterval(timer); else load().catch(() => {}); }, 5000);
}

// ----------------------------------------------------------------------------------------
// Recordings
// ----------------------------------------------------------------------------------------

async function renderRecordings() {
  const root = app();
  root.replaceChildren(
    h('h1', {}, 'Recordings'),
    h('p', { class: 'sub' }, 'Every recorded session: one row per step in Parquet (readable with pandas, polars, duckdb). Newest first.'),
    h('div', { class: 'card', id: 'rec-list' }, h('p', { class: 'muted' }, 'Loading…')),
  );
  setConn(true, 'up to date');
  const load = async () => {
    const list = await getJSON('/api/recordings');
    S.recordings = list;
    const rows = list.map((r) =>
      h(
        'tr',
        { 'data-recording': r.id },
        h('td', {}, link(`/recordings/${encodeURIComponent(r.id)}`, r.id)),
        h('td', {}, r.session_id),
        h('td', {}, r.rigs.join(', ')),
        h('td', {}, pill(r.status)),
        h('td', { class: 'num' }, fmtInt(r.rows)),
        h('td', {}, ago(r.created_unix_s)),
        h('td', {}, h('a', { href: `/recordings/${encodeURIComponent(r.id)}/download`, download: `${r.id}.parquet` }, 'Parquet')),
      ),
    );
    document.getElementById('rec-list').replaceChildren(
      list.length
        ? h('table', {}, h('thead', {}, h('tr', {}, ['Recording', 'Session', 'Rigs', 'Status'].map((t) => h('th', {}, t)), h('th', { class: 'num' }, 'Rows'), h('th', {}, 'Created'), h('th', {}, 'Download'))), h('tbody', {}, rows))
        : h('div', { class: 'empty' }, 'No recording yet. A session created with record = true writes one.'),
    );
  };
  await load();
  const timer = setInterval(() => { if (S.page !== 'recordings') clearInterval(timer); else load().catch(() => {}); }, 5000);
}

async function renderRecording(id) {
  const root = app();
  let kind = 'extrema';
  let rule = 'first_change';
  root.replaceChildren(
    h('p', { class: 'sub' }, link('/recordings', '← Recordings')),
    h('h1', {}, `Recording ${id}`),
    h('div', { class: 'kv', id: 'rc-kv' }),
    h(
      'div',
      { class: 'card' },
      h('div', { class: 'controls', style: 'justify-content:space-between' },
        h('h2', {}, 'Bifurcation diagram'),
        h('div', { class: 'seg', id: 'kind-seg' },
          ...['extrema', 'values', 'minima'].map((k) => h('button', { 'data-kind': k, class: k === kind ? 'on' : '', onclick: () => show(k) }, { extrema: 'local extrema of u', values: 'last values of u', minima: 'minima of resistance' }[k])))),
      h('p', { class: 'hint', id: 'rc-hint' }, 'Analysis.Bifurcation of the recording: closed-loop rows grouped by load, the first 1,000 steps of each load dropped.'),
      h('label', { class: 'hint' }, 'Read the switch by ',
        h('select', { id: 'rc-rule', onchange: (ev) => { rule = ev.target.value; show(kind); } },
          ...Object.entries(SWITCH_RULES).map(([k, v]) => h('option', { value: k }, v)))),
      h('div', { class: 'plot', id: 'p-rdiag' }),
      h('h2', { style: 'margin-top:14px' }, 'Dominant period per load'),
      h('div', { class: 'plot', id: 'p-rperiod' }),
    ),
    h('div', { class: 'card' }, h('h2', {}, 'Regime per load'), h('div', { id: 'rc-table' })),
  );
  setConn(true, 'up to date');
  const pD = makePlot(document.getElementById('p-rdiag'), {
    height: 340, scales: { x: { time: false } }, axes: [{ label: 'load (N)' }, { label: 'value' }],
    series: [{ label: 'load (N)' }, dotSeries('value', COLORS.u, 3)], legend: { show: false },
  }, [[], []]);
  const pP = makePlot(document.getElementById('p-rperiod'), {
    height: 170, scales: { x: { time: false } }, axes: [{ label: 'load (N)' }, { label: 'period (s)' }],
    series: [{ label: 'load (N)' }, dotSeries('period (s)', COLORS.y, 6)], legend: { show: false },
  }, [[], []]);
  const rec = (await getJSON('/api/recordings')).find((r) => r.id === id);
  if (rec) {
    const kv = (k, v) => h('span', {}, `${k} `, h('b', {}, v));
    document.getElementById('rc-kv').replaceChildren(
      kv('session', rec.session_id), kv('rigs', rec.rigs.join(', ')), kv('status', rec.status), kv('rows', fmtInt(rec.rows)),
      kv('created', ago(rec.created_unix_s)),
      h('a', { href: `/recordings/${encodeURIComponent(id)}/download`, download: `${id}.parquet` }, 'Download Parquet'),
    );
  }
  async function show(k) {
    kind = k;
    document.querySelectorAll('#kind-seg button').forEach((b) => b.classList.toggle('on', b.dataset.kind === k));
    try {
      const d = await getJSON(`/api/recordings/${encodeURIComponent(id)}/bifurcation?kind=${k}&rule=${rule}`);
      S.recordingDiagram = d;
      const xs = [];
      const ys = [];
      for (const l of d.loads) for (const v of l.values) { xs.push(l.load_n); ys.push(v); }
      pD.setData(scatter(xs, ys));
      const per = d.loads.filter((l) => l.dominant_period_s !== null);
      pP.setData(scatter(per.map((l) => l.load_n), per.map((l) => l.dominant_period_s)));
      document.getElementById('rc-table').replaceChildren(
        d.loads.length
          ? h('div', {},
              h('p', { class: 'hint', id: 'rc-switch', title: d.switch_rule === 'first_change' ? '' : `${SWITCH_RULES[d.switch_rule]}: ${d.switch_reason}` },
                d.switch_rule === 'first_change' || !d.switch_rule
                  ? switchText(d.switch_load_n, d.switch_change)
                  : `${SWITCH_RULES[d.switch_rule]}: ${d.switch_load_n === null ? 'no switch' : `at ${fmt(d.switch_load_n, 1)} N`}. ${d.switch_reason}.`),
              h('table', {}, h('thead', {}, h('tr', {}, h('th', { class: 'num' }, 'Load (N)'), h('th', {}, 'Regime'), h('th', { class: 'num' }, 'Period (steps)'), h('th', { class: 'num' }, 'Period (s)'), h('th', { class: 'num' }, 'Amplitude (MPa)'), h('th', {}, 'Clamp'), h('th', { class: 'num' }, 'Dominant period (s)'), h('th', { class: 'num' }, 'Values'))),
                h('tbody', {}, d.loads.map((l) => h('tr', { class: l.load_n === d.switch_load_n ? 'switch' : '' }, h('td', { class: 'num' }, fmt(l.load_n, 1)), h('td', {}, l.regime || '–'), h('td', { class: 'num' }, fmt(l.period_steps, 2)), h('td', { class: 'num' }, fmt(l.period_s, 3)), h('td', { class: 'num' }, fmt(l.amplitude_mpa, 3)), h('td', {}, l.regime ? (l.rides_clamp ? 'rides it' : 'free') : '–'), h('td', { class: 'num' }, fmt(l.dominant_period_s, 3)), h('td', { class: 'num' }, l.values.length))))))
          : h('div', { class: 'empty' }, 'No load window with enough steps (each needs more than 1,000 closed-loop steps at one load).'),
      );
    } catch (e) {
      document.getElementById('rc-table').replaceChildren(h('div', { class: 'notice' }, e.message));
    }
  }
  await show(kind);
}

// ----------------------------------------------------------------------------------------
// Router
// ----------------------------------------------------------------------------------------

// The login of a server with API keys: the key goes once to POST /api/login, which sets
// an HttpOnly session cookie (the page's JavaScript never keeps the key).
function renderLogin(reason) {
  if (SOURCE) { SOURCE.close(); SOURCE = null; }
  S.page = 'login';
  setConn(false, 'not logged in');
  drawWho();
  const key = h('input', { type: 'password', id: 'login-key', autocomplete: 'off', placeholder: 'pamrc_…', style: 'width:32em;max-width:100%' });
  const note = h('p', { class: 'hint', id: 'login-note' }, reason || '');
  const submit = async (ev) => {
    ev.preventDefault();
    const r = await fetch('/api/login', { method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify({ api_key: key.value }) });
    const out = await r.json().catch(() => ({ error: `${r.status} ${r.statusText}` }));
    if (!r.ok) { note.textContent = out.error; return; }
    location.reload();
  };
  app().replaceChildren(
    h('h1', {}, 'Log in'),
    h('div', { class: 'card' },
      h('p', {}, 'This server uses API keys. Log in with yours: observers see the rigs and sessions; operators also control their own sessions and the rigs they hold; admins all of them.'),
      h('form', { id: 'login-form', class: 'controls', onsubmit: submit },
        h('label', {}, 'API key ', key),
        h('button', { type: 'submit', id: 'login-submit' }, 'Log in')),
      note,
      h('p', { class: 'hint' }, 'No key? An admin of this server makes one: pamrc keys add NAME --role observer|operator|admin --data-dir DIR.')),
  );
  key.focus();
}

function drawWho() {
  const el = document.getElementById('who');
  const label = WHO.principal ? WHO.principal : (WHO.login_required ? 'not logged in' : 'read-only');
  const kids = [label];
  if (WHO.logged_in) {
    kids.push(' ', h('button', { id: 'logout', class: 'small', onclick: async () => {
      try { await post('/api/logout'); } catch (e) { /* the login may have ended already */ }
      location.reload();
    } }, 'Log out'));
  }
  el.replaceChildren(...kids);
  const warn = document.getElementById('warning');
  if (warn) {
    warn.textContent = WHO.warning || '';
    warn.classList.toggle('hidden', !WHO.warning);
  }
}

async function main() {
  try {
    WHO = await getJSON('/api/whoami');
  } catch (e) {
    S.errors.push(String(e));
  }
  drawWho();
  if (WHO.login_required && !WHO.logged_in) {
    renderLogin(WHO.reason && !WHO.reason.startsWith('this dashboard needs a login') ? WHO.reason : '');
    document.title = 'pamrc · log in';
    return;
  }
  const path = decodeURIComponent(location.pathname);
  let m;
  let nav = null;
  try {
    if (path === '/') { S.page = 'overview'; nav = 'overview'; renderOverview(); }
    else if ((m = path.match(/^\/rigs\/(.+)$/))) { S.page = 'rig'; renderRig(m[1]); }
    else if ((m = path.match(/^\/sessions\/(.+)$/))) { S.page = 'session'; renderSession(m[1]); }
    else if (path === '/recordings') { S.page = 'recordings'; nav = 'recordings'; await renderRecordings(); }
    else if ((m = path.match(/^\/recordings\/(.+)$/))) { S.page = 'recording'; nav = 'recordings'; await renderRecording(m[1]); }
    else if (path === '/bookings') { S.page = 'bookings'; nav = 'bookings'; await renderBookings(); }
    else app().replaceChildren(h('h1', {}, 'Not found'), h('p', {}, link('/', 'Back to the overview')));
  } catch (e) {
    S.errors.push(String(e));
    app().replaceChildren(h('div', { class: 'notice' }, e.message));
  }
  document.querySelectorAll('[data-nav]').forEach((a) => a.classList.toggle('active', a.dataset.nav === nav));
  document.title = `pamrc · ${S.page || 'dashboard'}`;
}

main();

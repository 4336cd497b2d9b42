// End-to-end tests of the dashboard in a real headless browser (Debian's Chromium through
// playwright-core) against a real `pamrc serve --sim 2 --http 127.0.0.1:0`, with the
// sessions driven through the Python client (drive.py). Run by tests/run-all.sh:
//
//   cd tests/web && npm ci && node --test
//
// Screenshots go to $PAMRC_WEB_OUT (default tests/web/out/).
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { mkdirSync } from 'node:fs';
import { join } from 'node:path';

import { HERE, startServer, drive, driveLive, getJSON, browser, sseClient, sleep, until } from './lib.mjs';

const OUT = process.env.PAMRC_WEB_OUT || join(HERE, 'out');
/** The stall of the slow-client test, ms (the 60 s). */
const STALL_MS = Number(process.env.PAMRC_STALL_MS || 60_000);
/** Steps/s measured before and after the stall, ms each. */
const BASELINE_MS = Number(process.env.PAMRC_BASELINE_MS || 20_000);
/**
 * Each window is measured in slices this long, ms: the ratio of the measured session's
 * steps/s to the control's is taken per slice and the windows compared by their medians,
 * so a burst of another process's build on the shared machine moves one slice, not the
 * verdict.
 */
const SLICE_MS = 5_000;

let server;
let ctx;
let sweep;

before(async () => {
  mkdirSync(OUT, { recursive: true });
  server = await startServer(['--sim', '2']);
  ctx = await browser();
});

after(async () => {
  if (sweep && sweep.child.exitCode === null) sweep.child.kill();
  if (ctx) await ctx.close();
  if (server) await server.stop();
});

const pageState = (page) => page.evaluate(() => JSON.parse(JSON.stringify(window.__pamrc)));

test('the overview lists both rigs', async () => {
  const page = await ctx.newPage();
  await page.goto(`${server.http}/`);
  await page.waitForSelector('tr[data-rig="sim-1"]', { timeout: 10_000 });
  const rigs = await page.$$eval('tr[data-rig]', (rows) => rows.map((r) => r.dataset.rig));
  assert.deepEqual(rigs.sort(), ['sim-0', 'sim-1']);
  const online = await page.$$eval('tr[data-rig] .pill.online', (p) => p.length);
  assert.equal(online, 2, 'both rigs show as online');
  await page.screenshot({ path: join(OUT, 'overview.png'), fullPage: true });
  await page.close();
});

test('a protocol from the Python client shows on its session page, and the diagram equals Analysis.Bifurcation', async () => {
  sweep = driveLive('sweep', server.grpc, 'sim-0');
  const started = await sweep.next((l) => l.session);
  const { session, recording } = started;
  const page = await ctx.newPage();
  await page.goto(`${server.http}/sessions/${session}`);
  await page.waitForFunction(() => window.__pamrc.info && window.__pamrc.info.state === 'running', null, { timeout: 20_000 });

  // At least 100 new points within 5 s, read from the page's own state.
  await page.waitForFunction(() => window.__pamrc.points > 0, null, { timeout: 20_000 });
  const p0 = (await pageState(page)).points;
  await sleep(5_000);
  const p1 = (await pageState(page)).points;
  assert.ok(p1 - p0 >= 100, `the plot received ${p1 - p0} points in 5 s`);

  // Five load windows complete: 100, 105, 110, 115, 120 N.
  await page.waitForFunction(() => window.__pamrc.diagram.windows.length >= 5, null, { timeout: 120_000 });
  const live = (await pageState(page)).diagram.windows.slice(0, 5);
  // The recording holds those windows within a second (the recorder's flush interval).
  const lastStep = live[4].first_step + live[4].steps;
  await until('the recording to hold the five windows', async () => {
    const recs = await getJSON(`${server.http}/api/recordings`);
    const r = recs.find((x) => x.id === recording);
    return r && r.rows >= lastStep;
  }, 20_000, 200);
  const [{ loads }] = drive('bifurcation', server.grpc, recording);
  assert.ok(loads.length >= 5, `Analysis.Bifurcation has ${loads.length} loads`);
  assert.deepEqual(live.map((w) => w.load_n), [100, 105, 110, 115, 120]);
  for (let i = 0; i < 5; i++) {
    const w = live[i];
    const b = loads[i];
    assert.equal(w.load_n, b.load_n, `load of column ${i}`);
    assert.deepEqual(w.extrema.values, b.values, `values at ${b.load_n} N`);
    assert.equal(w.extrema.regime, b.regime, `regime at ${b.load_n} N`);
    assert.equal(w.extrema.dominant_period_s, b.dominant_period_s, `dominant period at ${b.load_n} N`);
    // The attractor, by the one classifier (pamrc_core::reservoir::regime, issue 17).
    assert.equal(w.extrema.period_s, b.period_s, `attractor period at ${b.load_n} N`);
    assert.equal(w.extrema.amplitude_mpa, b.amplitude_mpa, `amplitude at ${b.load_n} N`);
    assert.equal(w.extrema.rides_clamp, b.rides_clamp, `clamp at ${b.load_n} N`);
  }
  // What the page drew: the five columns' points, plus the open window's if any.
  const drawn = await page.evaluate(() => window.__pamrc.diagram.windows.slice(0, 5).reduce((a, w) => a + w.extrema.values.length, 0));
  assert.equal(drawn, loads.slice(0, 5).reduce((a, l) => a + l.values.length, 0));
  await page.waitForTimeout(500);
  await page.screenshot({ path: join(OUT, 'session.png'), fullPage: true });
  await page.close();
});

test('/metrics parses as Prometheus text and its step counter matches the session', async () => {
  const done = await sweep.next((l) => l.finished, 180_000);
  const { session } = sweep.lines.find((l) => l.session);
  const [m] = drive('metrics', `${server.http}/metrics`, server.grpc, session);
  assert.equal(m.counter, m.steps, 'pamrc_session_steps_total equals SessionInfo.steps');
  assert.equal(m.steps, done.steps);
  for (const f of ['pamrc_rpc_requests', 'pamrc_rpc_duration_seconds', 'pamrc_sessions', 'pamrc_rig_steps_seen', 'pamrc_rig_late_steps', 'pamrc_rig_watchdog_trips', 'pamrc_open_streams', 'pamrc_stream_skipped', 'pamrc_queue_length']) {
    assert.ok(m.families.includes(f), `${f} among ${m.families}`);
  }
  // The experiment queue's length (issue 13): nothing queued yet.
  assert.equal(m.queue_length, 0);
  const health = await getJSON(`${server.http}/healthz`);
  assert.equal(health.status, 'ok');
  assert.equal(health.rigs_online, 2);
});

test('a paused tab and a client that stops reading for 60 s skip steps, are told, and do not slow the session', async () => {
  // The sweep's session ends first, and goes (freeing sim-0 for the control session):
  // nothing else may compete for the CPU while we measure.
  await sweep.next((l) => l.finished, 180_000);
  drive('delete', server.grpc, sweep.lines.find((l) => l.session).session, 'dashboard-test');
  // The measured session (sim-1) and an identical control session (sim-0) run side by side:
  // the control shares the machine's load (other processes on a shared 2-core machine move
  // a session's steps/s by far more than 5 %), so the measured session's rate relative to
  // it isolates what the stalled clients do.
  const [{ session }] = drive('long', server.grpc, 'sim-1', '10000000');
  const [{ session: control }] = drive('long', server.grpc, 'sim-0', '10000000');
  const url = (id) => `${server.http}/api/sessions/${id}`;
  for (const id of [session, control]) {
    await until(`session ${id} to close its loop`, async () => (await getJSON(url(id))).phase === 'closed-long', 60_000, 200);
  }
  const rate = async (ms) => {
    const [a, c] = [await getJSON(url(session)), await getJSON(url(control))];
    const t0 = performance.now();
    await sleep(ms);
    const [b, d] = [await getJSON(url(session)), await getJSON(url(control))];
    const dt = (performance.now() - t0) / 1000;
    return { measured: (b.steps - a.steps) / dt, control: (d.steps - c.steps) / dt };
  };
  // A window of `ms` in slices: the slices' rates.
  const rates = async (ms) => {
    const out = [];
    for (let left = ms; left > 0; left -= SLICE_MS) out.push(await rate(Math.min(SLICE_MS, left)));
    return out;
  };
  // A healthy live client on each throughout: the baseline is a watched session.
  const healthy = sseClient(server.http, `/api/sessions/${session}/events`);
  const healthyControl = sseClient(server.http, `/api/sessions/${control}/events`);
  await until('frames on the healthy clients', () => healthy.state.frames.length > 5 && healthyControl.state.frames.length > 5, 10_000);
  const before = await rates(BASELINE_MS);

  // The stalled ones: a tab whose JavaScript is paused in the debugger, and a raw client
  // that stops reading its socket.
  const page = await ctx.newPage();
  await page.goto(`${server.http}/sessions/${session}`);
  await page.waitForFunction(() => window.__pamrc.frames > 5, null, { timeout: 20_000 });
  const cdp = await page.context().newCDPSession(page);
  await cdp.send('Debugger.enable');
  const stalled = sseClient(server.http, `/api/sessions/${session}/events`);
  await until('frames on the raw client', () => stalled.state.frames.length > 5, 10_000);
  const seenBefore = stalled.state.frames.length;
  stalled.pause();
  // The pause takes effect at the page's next statement (its next event, within a frame).
  let pausedAt = null;
  cdp.once('Debugger.paused', () => { pausedAt = performance.now(); });
  await cdp.send('Debugger.pause');
  await until('the tab to stop in the debugger', () => pausedAt !== null, 10_000, 20);
  const during = await rates(STALL_MS);
  stalled.resume();
  await cdp.send('Debugger.resume');
  const afterStall = await rates(BASELINE_MS);

  // Both were told how many steps they missed.
  await until('the raw client to hear of its skipped steps', () => stalled.state.frames.slice(seenBefore).some((f) => f.skipped > 0), 20_000);
  const told = stalled.state.frames.slice(seenBefore).find((f) => f.skipped > 0);
  await page.waitForFunction(() => window.__pamrc.skippedTotal > 0, null, { timeout: 20_000 });
  // ... and it shows the present again, not the minute its browser had buffered.
  await page.waitForFunction(() => window.__pamrc.lagMs < 1000, null, { timeout: 20_000 });
  const st = await pageState(page);
  const note = await page.textContent('#skip-note');
  await page.screenshot({ path: join(OUT, 'session-after-stall.png'), fullPage: true });

  const median = (xs) => {
    const v = [...xs].sort((x, y) => x - y);
    return v.length % 2 ? v[(v.length - 1) / 2] : (v[v.length / 2 - 1] + v[v.length / 2]) / 2;
  };
  const ratios = (w) => w.map((r) => r.measured / r.control);
  const mean = (w, k) => w.reduce((acc, r) => acc + r[k], 0) / w.length;
  const reference = median([...ratios(before), ...ratios(afterStall)]);
  const change = (median(ratios(during)) - reference) / reference;
  const outside = (mean(before, 'measured') + mean(afterStall, 'measured')) / 2;
  const raw = (mean(during, 'measured') - outside) / outside;
  const fmt = (w) => `${mean(w, 'measured').toFixed(0)} (control ${mean(w, 'control').toFixed(0)}; ratio per ${SLICE_MS / 1000} s slice ${ratios(w).map((x) => x.toFixed(3)).join(' ')})`;
  console.log(`steps/s: ${fmt(before)} before, ${fmt(during)} during the ${STALL_MS / 1000} s stall, ${fmt(afterStall)} after`);
  console.log(`median steps/s ratio during the stall against before and after: ${(100 * change).toFixed(2)} % (unnormalized means ${(100 * raw).toFixed(2)} %)`);
  console.log(`raw client: told it skipped ${told.skipped} steps; paused tab: told it skipped ${st.skippedTotal} (rejoined the present ${st.resyncs} times, now ${st.lagMs} ms behind); healthy client skipped ${healthy.state.frames.at(-1).skippedTotal}`);
  assert.ok(told.skipped > 1000, `the stalled client missed ${told.skipped} steps`);
  assert.match(note, /skipped [\d,]+ steps/);
  assert.ok(st.resyncs >= 1, 'the tab, a minute behind, dropped its backlog and rejoined the present');
  assert.ok(Math.abs(change) <= 0.05, `steps/s changed by ${(100 * change).toFixed(2)} % during the stall`);
  await page.close();
  for (const c of [healthy, healthyControl, stalled]) c.close();

  // A client that comes back says the last step it has (Last-Event-ID, as a browser's
  // EventSource does by itself; ?since= as the page does when it drops a backlog): it gets
  // only the steps after it, every one of them either delivered or counted as skipped.
  const events = `/api/sessions/${session}/events`;
  const lastSeen = healthy.state.frames.at(-1);
  assert.equal(lastSeen.id, String(lastSeen.last), "a frame's id is its last step");
  assert.equal(lastSeen.lastN, lastSeen.last, "and so is its last_n, from which the page resumes");
  await sleep(1_000);
  const back = sseClient(server.http, events, { headers: { 'Last-Event-ID': lastSeen.id } });
  const fromStart = sseClient(server.http, `${events}?since=0`);
  await until('frames on the clients that came back', () => back.state.frames.length > 10 && fromStart.state.frames.length > 0, 10_000);
  back.close();
  fromStart.close();
  const f = back.state.frames;
  assert.ok(f[0].first > lastSeen.last, `resumed at step ${f[0].first}, after ${lastSeen.last}`);
  const accounted = f.reduce((a, x) => a + (x.last - x.first + 1) + x.skipped, 0);
  assert.equal(accounted, f.at(-1).last - lastSeen.last, 'every step after the last one seen is delivered or counted as skipped, once');
  assert.equal(fromStart.state.frames[0].skipped, fromStart.state.frames[0].first - 1, 'told exactly the steps before the recent frames');
  for (const q of ['since=yesterday', 'from=3']) {
    const bad = await fetch(`${server.http}${events}?${q}`);
    assert.equal(bad.status, 400, q);
    assert.match((await bad.json()).error, /step number|takes only since=/, q);
  }
  drive('stop', server.grpc, control);

  // The controls: a request without the page's token, or from another origin, is refused;
  // the page's own (single-user loopback mode: the local admin) stops the session.
  const stop = `${server.http}/api/sessions/${session}/stop`;
  const forged = await fetch(stop, { method: 'POST', headers: { 'content-type': 'application/json' }, body: '{}' });
  assert.equal(forged.status, 403, 'no token: refused');
  const who = await getJSON(`${server.http}/api/whoami`);
  assert.ok(who.controls && who.csrf_token);
  const foreign = await fetch(stop, { method: 'POST', headers: { 'content-type': 'application/json', 'x-pamrc-csrf': who.csrf_token, origin: 'http://evil.example' }, body: '{}' });
  assert.equal(foreign.status, 403, 'another origin: refused');
  assert.equal((await getJSON(url(session))).state, 'running');
  const ok = await fetch(stop, { method: 'POST', headers: { 'content-type': 'application/json', 'x-pamrc-csrf': who.csrf_token }, body: '{}' });
  assert.equal(ok.status, 200, await ok.text());
  assert.equal((await getJSON(url(session))).state, 'idle');
});

test('the overview lists the experiment queue: a held item, its position, its rig paused', async () => {
  const [{ item, position }] = drive('queue-hold', server.grpc, 'sim-1');
  assert.equal(position, 1);
  try {
    const page = await ctx.newPage();
    await page.goto(`${server.http}/`);
    const row = await page.waitForSelector(`tr[data-queue-item="${item}"]`, { timeout: 10_000 });
    const text = await row.innerText();
    assert.match(text, /queued/);
    assert.match(text, /held by the dashboard test/);
    assert.match(text, /sim-1/);
    const card = await page.$eval('#ov-queue', (el) => el.innerText);
    assert.match(card, /sim-1: paused by an admin \(1 queued\)/);
    const o = await getJSON(`${server.http}/api/overview`);
    assert.equal(o.queue.items.find((i) => i.id === item).state, 'queued');
    await page.screenshot({ path: join(OUT, 'overview-queue.png'), fullPage: true });
    await page.close();
  } finally {
    drive('queue-release', server.grpc, 'sim-1', item);
  }
  await until('the cancelled item to leave the overview', async () => {
    const o = await getJSON(`${server.http}/api/overview`);
    return !o.queue.items.some((i) => i.id === item);
  }, 10_000, 200);
});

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

import { HERE, startServer, drive, driveLive, getJSON, browser, sseClient, streamCounter, until } from './lib.mjs';

const OUT = process.env.PAMRC_WEB_OUT || join(HERE, 'out');
/**
 * How far behind the present the paused tab must be when it resumes, ms: past the page's
 * RESYNC_LAG_MS (3 s, crates/pamrc-server/web/app.js), after which it drops its backlog.
 * How much a stall slows a session (the 60 s and ±5 %) is a benchmark figure:
 * benches/dashboard_stall.mjs.
 */
const BEHIND_MS = 5_000;
/**
 * Frames the healthy client must receive after the pause before the tab resumes: more than
 * the feed keeps for clients that rejoin (HISTORY_FRAMES = 200,
 * crates/pamrc-server/src/edge/web/limits.rs), so the frames the tab missed are no longer
 * there to replay and its rejoin is told how many steps it skipped.
 */
const PAST_HISTORY_FRAMES = 220;
/** Hang guard of every wait of these tests, ms. */
const GUARD_MS = 120_000;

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
  await page.waitForSelector('tr[data-rig="sim-1"]', { timeout: GUARD_MS });
  const rigs = await page.$$eval('tr[data-rig]', (rows) => rows.map((r) => r.dataset.rig));
  assert.deepEqual(rigs.sort(), ['sim-0', 'sim-1']);
  const online = await page.$$eval('tr[data-rig] .pill.online', (p) => p.length);
  assert.equal(online, 2, 'both rigs show as online');
  await page.screenshot({ path: join(OUT, 'overview.png'), fullPage: true, timeout: GUARD_MS });
  await page.close();
});

test('a protocol from the Python client shows on its session page, and the diagram equals Analysis.Bifurcation', async () => {
  sweep = driveLive('sweep', server.grpc, 'sim-0');
  const started = await sweep.next((l) => l.session);
  const { session, recording } = started;
  const page = await ctx.newPage();
  await page.goto(`${server.http}/sessions/${session}`);
  await page.waitForFunction(() => window.__pamrc.info && window.__pamrc.info.state === 'running', null, { timeout: GUARD_MS });

  // The plot keeps receiving points (100 more after the first), read from the page's own
  // state; how many per second is the machine's business.
  await page.waitForFunction(() => window.__pamrc.points > 0, null, { timeout: GUARD_MS });
  const p0 = (await pageState(page)).points;
  await page.waitForFunction((p) => window.__pamrc.points >= p + 100, p0, { timeout: GUARD_MS });

  // Five load windows complete: 100, 105, 110, 115, 120 N.
  await page.waitForFunction(() => window.__pamrc.diagram.windows.length >= 5, null, { timeout: 120_000 });
  const live = (await pageState(page)).diagram.windows.slice(0, 5);
  // The Load panel follows the load per step over the diagram's windows: its axis spans the
  // loads of the five columns (100 ... 120 N), not 0 to 200 N (where 5 N steps drew as one
  // flat line), and not only the last few seconds of steps (all at 125 N by then). Waits
  // until uPlot has drawn the columns' loads (an axis of 100 ... 120 N is 25 N tall).
  await page.waitForFunction(() => {
    const r = document.getElementById('p-load').dataset.range;
    if (!r) return false;
    const [lo, hi] = r.split(',').map(Number);
    return hi - lo >= 25;
  }, null, { timeout: GUARD_MS });
  const [lo, hi] = (await page.getAttribute('#p-load', 'data-range')).split(',').map(Number);
  const held = await page.evaluate(() => window.__pamrc.loadsDrawn());
  assert.ok(held.min <= 100 && held.max >= 120, `the panel holds the columns' loads: ${JSON.stringify(held)}`);
  assert.ok(lo > 90 && lo <= 100 && hi >= 120 && hi < 140, `the load axis ${lo}..${hi} N spans the sweep's loads (the panel holds ${JSON.stringify(held)})`);
  await page.locator('#p-load').screenshot({ path: join(OUT, 'session-load.png'), timeout: GUARD_MS });
  // The recording holds those windows within a second (the recorder's flush interval).
  const lastStep = live[4].first_step + live[4].steps;
  await until('the recording to hold the five windows', async () => {
    const recs = await getJSON(`${server.http}/api/recordings`);
    const r = recs.find((x) => x.id === recording);
    return r && r.rows >= lastStep;
  }, GUARD_MS, 200);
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
  // Under the diagram, the switch read by each of the paper's rules (Fig. 7A-D and the
  // generic first change): one row per rule, in the server's order, each saying what it found.
  const rules = await page.$$eval('#diag-switches tr[data-rule]', (rows) => rows.map((r) => [r.dataset.rule, r.cells[2].textContent]));
  assert.deepEqual(rules.map(([r]) => r), ['first_change', 'abrupt_change', 'frequency_interpolation', 'first_period_two', 'chaos_after_period_four']);
  assert.ok(rules.every(([, why]) => why.length > 0), `every rule says what it found: ${JSON.stringify(rules)}`);
  // What the page drew: the five columns' points, plus the open window's if any.
  const drawn = await page.evaluate(() => window.__pamrc.diagram.windows.slice(0, 5).reduce((a, w) => a + w.extrema.values.length, 0));
  assert.equal(drawn, loads.slice(0, 5).reduce((a, l) => a + l.values.length, 0));
  await page.waitForTimeout(500);
  await page.screenshot({ path: join(OUT, 'session.png'), fullPage: true, timeout: GUARD_MS });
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

test("an idle session's page opens on its last steps and their loads", async () => {
  // The sweep's session has ended its protocol (idle, not deleted): a page opened now shows
  // where it stopped, not an empty plot waiting for steps that will not come.
  const done = await sweep.next((l) => l.finished, 180_000);
  const { session } = sweep.lines.find((l) => l.session);
  const page = await ctx.newPage();
  await page.goto(`${server.http}/sessions/${session}`);
  await page.waitForFunction(() => window.__pamrc.info && window.__pamrc.info.state === 'idle' && window.__pamrc.points > 0, null, { timeout: GUARD_MS });
  // Its last steps arrive as they are, up to the very last one.
  await page.waitForFunction((last) => window.__pamrc.lastN === last, done.steps - 1, { timeout: GUARD_MS });
  const st = await pageState(page);
  assert.equal(st.info.steps, done.steps);
  assert.ok(st.points >= 100, `the page holds the session's recent steps, not one point: ${st.points}`);
  // The Load figure is the last step's, not a dash.
  await page.waitForFunction(() => /^\d+\.\d N$/.test(document.querySelector('#ses-stats .stat:nth-child(3) .v').textContent), null, { timeout: GUARD_MS });
  const held = await page.evaluate(() => window.__pamrc.loadsDrawn());
  assert.ok(held.points > 0 && held.min >= 100 && held.max <= 250, `the Load panel draws the sweep's loads: ${JSON.stringify(held)}`);
  assert.ok(!/Waiting for steps/.test(await page.textContent('#series-hint')), 'the steps plot is not waiting for steps');
  await page.screenshot({ path: join(OUT, 'session-idle.png'), fullPage: true, timeout: GUARD_MS });
  await page.close();
});

test('a paused tab and a client that stops reading skip steps, are told exactly how many, and the session and its recorder miss none', async () => {
  // The sweep's session ends first, and goes (freeing sim-0).
  await sweep.next((l) => l.finished, 180_000);
  drive('delete', server.grpc, sweep.lines.find((l) => l.session).session, 'dashboard-test');
  // A long closed loop on sim-1, recorded.
  const [{ session, recording }] = drive('long', server.grpc, 'sim-1', '10000000', 'record');
  assert.ok(recording, 'the long session is recorded');
  const url = (id) => `${server.http}/api/sessions/${id}`;
  await until(`session ${session} to close its loop`, async () => (await getJSON(url(session))).phase === 'closed-long', 60_000, 200);
  // A healthy live client throughout: its frames carry the server's clock (sent_unix_ms).
  const healthy = sseClient(server.http, `/api/sessions/${session}/events`);
  await until('frames on the healthy client', () => healthy.state.frames.length > 5, GUARD_MS);

  // The stalled ones: a tab whose JavaScript is paused in the debugger, and a raw client
  // that stops reading its socket.
  const page = await ctx.newPage();
  await page.goto(`${server.http}/sessions/${session}`);
  await page.waitForFunction(() => window.__pamrc.frames > 5, null, { timeout: GUARD_MS });
  const cdp = await page.context().newCDPSession(page);
  await cdp.send('Debugger.enable');
  const stalled = sseClient(server.http, `/api/sessions/${session}/events`);
  await until('frames on the raw client', () => stalled.state.frames.length > 5, GUARD_MS);
  const skippedBefore = await streamCounter(server.http, 'pamrc_stream_skipped_total', 'dashboard_session');
  const seenBefore = stalled.state.frames.length;
  const lastBefore = stalled.state.frames.at(-1).last;
  stalled.pause();
  // The pause takes effect at the page's next statement (its next event, within a frame).
  let paused = false;
  cdp.once('Debugger.paused', () => { paused = true; });
  await cdp.send('Debugger.pause');
  await until('the tab to stop in the debugger', () => paused, GUARD_MS, 20);
  const pausedMs = healthy.state.frames.at(-1).sentMs;
  const framesAtPause = healthy.state.frames.length;
  const stepsAtPause = (await getJSON(url(session))).steps;
  // The stall lasts until the server has dropped frames for a client that stopped reading
  // (its queue and the kernel's buffers are full), the server's clock is BEHIND_MS past the
  // pause, and the feed's history has moved past the tab's last frame: events, not a
  // duration.
  await until('the server to drop frames for a stalled client', async () => (await streamCounter(server.http, 'pamrc_stream_skipped_total', 'dashboard_session')) > skippedBefore, GUARD_MS, 200);
  await until(`the server's clock to pass the pause by ${BEHIND_MS} ms`, () => healthy.state.frames.at(-1).sentMs >= pausedMs + BEHIND_MS, GUARD_MS, 100);
  await until(`${PAST_HISTORY_FRAMES} frames past the pause`, () => healthy.state.frames.length >= framesAtPause + PAST_HISTORY_FRAMES, GUARD_MS, 100);
  const stepsAtResume = (await getJSON(url(session))).steps;
  stalled.resume();
  await cdp.send('Debugger.resume');

  // The session kept stepping while both were stalled.
  assert.ok(stepsAtResume > stepsAtPause, `the session stepped on (${stepsAtPause} -> ${stepsAtResume})`);
  // The raw client was told how many steps it missed, exactly: every step after the last
  // one it had before the stall is delivered or counted as skipped, once.
  await until('the raw client to hear of its skipped steps', () => stalled.state.frames.slice(seenBefore).some((f) => f.skipped > 0), GUARD_MS);
  await until('the raw client to catch up with the steps of the stall', () => stalled.state.frames.at(-1).last >= stepsAtResume, GUARD_MS);
  const after = stalled.state.frames.slice(seenBefore);
  const told = after.find((f) => f.skipped > 0);
  const delivered = after.reduce((a, x) => a + (x.last - x.first + 1) + x.skipped, 0);
  assert.equal(delivered, after.at(-1).last - lastBefore, 'every step after the stall is delivered or counted as skipped');
  assert.equal(after.at(-1).skippedTotal, stalled.state.frames[seenBefore - 1].skippedTotal + after.reduce((a, x) => a + x.skipped, 0), 'skipped_total adds up the skipped counts');
  // The tab was told too, and shows the present again, not the seconds its browser buffered.
  await page.waitForFunction(() => window.__pamrc.skippedTotal > 0, null, { timeout: GUARD_MS });
  await page.waitForFunction(() => window.__pamrc.lagMs < 1000, null, { timeout: GUARD_MS });
  const st = await pageState(page);
  const note = await page.textContent('#skip-note');
  await page.screenshot({ path: join(OUT, 'session-after-stall.png'), fullPage: true, timeout: GUARD_MS });
  console.log(`stall: session steps ${stepsAtPause} -> ${stepsAtResume}; raw client told it skipped ${told.skipped} steps; paused tab told it skipped ${st.skippedTotal} (rejoined the present ${st.resyncs} times, now ${st.lagMs} ms behind); healthy client skipped ${healthy.state.frames.at(-1).skippedTotal}`);
  assert.ok(told.skipped > 0, `the stalled client missed ${told.skipped} steps`);
  assert.match(note, /skipped [\d,]+ steps/);
  assert.ok(st.resyncs >= 1, 'the tab, seconds behind, dropped its backlog and rejoined the present');
  await page.close();
  stalled.close();

  // A client that comes back says the last step it has (Last-Event-ID, as a browser's
  // EventSource does by itself; ?since= as the page does when it drops a backlog): it gets
  // only the steps after it, every one of them either delivered or counted as skipped.
  const events = `/api/sessions/${session}/events`;
  const lastSeen = healthy.state.frames.at(-1);
  healthy.close();
  assert.equal(lastSeen.id, String(lastSeen.last), "a frame's id is its last step");
  assert.equal(lastSeen.lastN, lastSeen.last, "and so is its last_n, from which the page resumes");
  // It comes back once the session has moved on.
  await until('the session to step past the last frame seen', async () => (await getJSON(url(session))).steps > lastSeen.last + 100, GUARD_MS, 50);
  const back = sseClient(server.http, events, { headers: { 'Last-Event-ID': lastSeen.id } });
  const fromStart = sseClient(server.http, `${events}?since=0`);
  await until('frames on the clients that came back', () => back.state.frames.length > 10 && fromStart.state.frames.length > 0, GUARD_MS);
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
  const stopped = await getJSON(url(session));
  assert.equal(stopped.state, 'idle');

  // The recorder has every step the session took, stalls or not (it flushes within a second
  // of the stop).
  await until('the recording to hold every step', async () => {
    const r = (await getJSON(`${server.http}/api/recordings`)).find((x) => x.id === recording);
    assert.ok(!r || r.rows <= stopped.steps, `${r && r.rows} rows for ${stopped.steps} steps`);
    return r && r.rows === stopped.steps;
  }, GUARD_MS, 200);
});

test('the overview lists the experiment queue: a held item, its position, its rig paused', async () => {
  const [{ item, position }] = drive('queue-hold', server.grpc, 'sim-1');
  assert.equal(position, 1);
  try {
    const page = await ctx.newPage();
    await page.goto(`${server.http}/`);
    const row = await page.waitForSelector(`tr[data-queue-item="${item}"]`, { timeout: GUARD_MS });
    const text = await row.innerText();
    assert.match(text, /queued/);
    assert.match(text, /held by the dashboard test/);
    assert.match(text, /sim-1/);
    const card = await page.$eval('#ov-queue', (el) => el.innerText);
    assert.match(card, /sim-1: paused by an admin \(1 queued\)/);
    const o = await getJSON(`${server.http}/api/overview`);
    assert.equal(o.queue.items.find((i) => i.id === item).state, 'queued');
    await page.screenshot({ path: join(OUT, 'overview-queue.png'), fullPage: true, timeout: GUARD_MS });
    await page.close();
  } finally {
    drive('queue-release', server.grpc, 'sim-1', item);
  }
  await until('the cancelled item to leave the overview', async () => {
    const o = await getJSON(`${server.http}/api/overview`);
    return !o.queue.items.some((i) => i.id === item);
  }, GUARD_MS, 200);
});

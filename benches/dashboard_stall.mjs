// How much a paused tab and a client that stops reading slow a session (issue 14's "±5 %",
// moved here from tests/web by issue 23: a rate on a shared machine is a figure, not a
// test). One `pamrc serve --sim 2 --http` process; two identical trained closed loops on
// sim-0 (the control) and sim-1 (the measured session), each watched by a healthy live
// client; then, on the measured session only, a Chromium tab paused in the debugger and a raw
// server-sent-events client that stops reading, for STALL seconds; then the healthy
// clients alone again. Each window is measured in slices of SLICE seconds: the ratio of the
// measured session's steps/s to the control's is taken per slice (the control shares the
// machine's load, which moves a session's rate by far more than 5 %) and the windows are
// compared by their medians. It prints the steps/s per slice, the change of the median
// ratio during the stall against before and after, and the machine's load average.
//
//   cargo build --release && (cd tests/web && npm ci) && node benches/dashboard_stall.mjs [--stall 60] [--baseline 20] [--slice 5]
import { readFileSync } from 'node:fs';

import { startServer, drive, getJSON, browser, sseClient, sleep, until } from '../tests/web/lib.mjs';

const arg = (name, dflt) => {
  const i = process.argv.indexOf(name);
  return i > 0 ? Number(process.argv[i + 1]) : dflt;
};
const STALL_MS = 1000 * arg('--stall', 60);
const BASELINE_MS = 1000 * arg('--baseline', 20);
const SLICE_MS = 1000 * arg('--slice', 5);
const loadavg = () => readFileSync('/proc/loadavg', 'utf8').split(' ').slice(0, 3).join(' ');

const server = await startServer(['--sim', '2']);
const ctx = await browser();
try {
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
  const rates = async (ms) => {
    const out = [];
    for (let left = ms; left > 0; left -= SLICE_MS) out.push(await rate(Math.min(SLICE_MS, left)));
    return out;
  };
  // A healthy live client on each throughout: the baseline is a watched session.
  const healthy = sseClient(server.http, `/api/sessions/${session}/events`);
  const healthyControl = sseClient(server.http, `/api/sessions/${control}/events`);
  await until('frames on the healthy clients', () => healthy.state.frames.length > 5 && healthyControl.state.frames.length > 5, 10_000);
  const load = [loadavg()];
  const before = await rates(BASELINE_MS);
  load.push(loadavg());

  const page = await ctx.newPage();
  await page.goto(`${server.http}/sessions/${session}`);
  await page.waitForFunction(() => window.__pamrc.frames > 5, null, { timeout: 20_000 });
  const cdp = await page.context().newCDPSession(page);
  await cdp.send('Debugger.enable');
  const stalled = sseClient(server.http, `/api/sessions/${session}/events`);
  await until('frames on the raw client', () => stalled.state.frames.length > 5, 10_000);
  const seenBefore = stalled.state.frames.length;
  stalled.pause();
  let paused = false;
  cdp.once('Debugger.paused', () => { paused = true; });
  await cdp.send('Debugger.pause');
  await until('the tab to stop in the debugger', () => paused, 10_000, 20);
  const during = await rates(STALL_MS);
  load.push(loadavg());
  stalled.resume();
  await cdp.send('Debugger.resume');
  const afterStall = await rates(BASELINE_MS);
  load.push(loadavg());
  await until('the raw client to hear of its skipped steps', () => stalled.state.frames.slice(seenBefore).some((f) => f.skipped > 0), 20_000);
  const told = stalled.state.frames.slice(seenBefore).find((f) => f.skipped > 0);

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
  console.log(`raw client told it skipped ${told.skipped} steps; load average (1/5/15 min) at the start and after each window: ${load.join(' | ')} (${(await import('node:os')).cpus().length} cores)`);
  for (const c of [healthy, healthyControl, stalled]) c.close();
  drive('stop', server.grpc, session);
  drive('stop', server.grpc, control);
} finally {
  await ctx.close();
  await server.stop();
}

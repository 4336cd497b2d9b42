// What a dashboard page costs its browser: the main-thread busy fraction (Chromium's
// TaskDuration over wall time, from the DevTools protocol's Performance.getMetrics) and the
// frames it drew, for each of the pages a lab leaves open, watching two closed loops that run
// as fast as the twin goes (the heaviest streams there are):
//
//   overview | rig page of a running rig | session page of a running session
//
// and how long a full-page screenshot of the session page takes while they all run (the
// browser tests take them; a page whose main thread is never free cannot be captured).
//
//   cargo build --release && (cd tests/web && npm ci) && node benches/dashboard_page.mjs [--seconds 20]
import { readFileSync } from 'node:fs';
import { join } from 'node:path';
import { tmpdir } from 'node:os';
import { startServer, driveLive, browsers, sleep, until, getJSON } from '../tests/web/lib.mjs';

const arg = (name, dflt) => {
  const i = process.argv.indexOf(name);
  return i > 0 ? Number(process.argv[i + 1]) : dflt;
};
const SECONDS = arg('--seconds', 20);
const loadavg = () => Number(readFileSync('/proc/loadavg', 'utf8').split(' ')[0]);

const server = await startServer(['--sim', '2']);
const drivers = [];
let chromium;
try {
  const sessions = [];
  for (const rig of ['sim-0', 'sim-1']) {
    const d = driveLive('long', server.grpc, rig, '10000000');
    drivers.push(d);
    sessions.push((await d.next((l) => l.session)).session);
  }
  await until('both sessions in closed loop', async () => {
    const ss = await Promise.all(sessions.map((s) => getJSON(`${server.http}/api/sessions/${s}`)));
    return ss.every((s) => s.mode === 'closed' && s.state === 'running');
  }, 120_000, 200);

  chromium = await browsers();
  const pages = {};
  for (const [name, path] of [['overview', '/'], ['rig', '/rigs/sim-0'], ['session', `/sessions/${sessions[0]}`]]) {
    const ctx = await chromium.newContext({ viewport: { width: 1360, height: 900 } });
    const page = await ctx.newPage();
    await page.goto(`${server.http}${path}`);
    await page.waitForFunction(() => window.__pamrc && (window.__pamrc.frames > 2 || (location.pathname === "/" && window.__pamrc.overview)), null, { timeout: 120_000 });
    const cdp = await ctx.newCDPSession(page);
    await cdp.send('Performance.enable');
    pages[name] = { page, cdp };
  }
  const metrics = async (cdp) => Object.fromEntries((await cdp.send('Performance.getMetrics')).metrics.map((m) => [m.name, m.value]));
  const before = {};
  for (const [name, { page, cdp }] of Object.entries(pages)) before[name] = { m: await metrics(cdp), frames: await page.evaluate(() => window.__pamrc.frames), t: Date.now() };
  await sleep(SECONDS * 1000);
  console.log(`pages watching two full-speed closed loops, ${SECONDS} s, load average ${loadavg().toFixed(2)} on ${(await import('node:os')).cpus().length} cores:`);
  for (const [name, { page, cdp }] of Object.entries(pages)) {
    const m = await metrics(cdp);
    const b = before[name];
    const wall = (Date.now() - b.t) / 1000;
    const busy = (m.TaskDuration - b.m.TaskDuration) / wall;
    const script = (m.ScriptDuration - b.m.ScriptDuration) / wall;
    const layout = (m.LayoutDuration - b.m.LayoutDuration + m.RecalcStyleDuration - b.m.RecalcStyleDuration) / wall;
    const frames = (await page.evaluate(() => window.__pamrc.frames)) - b.frames;
    const points = await page.evaluate(() => window.__pamrc.points);
    console.log(`  ${name.padEnd(8)} main thread busy ${(100 * busy).toFixed(0).padStart(3)} % (script ${(100 * script).toFixed(0)} %, style+layout ${(100 * layout).toFixed(0)} %), stream frames ${(frames / wall).toFixed(1)}/s, points held ${points}`);
  }
  const t0 = Date.now();
  await pages.session.page.screenshot({ path: join(tmpdir(), 'pamrc-bench-session.png'), fullPage: true, timeout: 120_000 });
  console.log(`  full-page screenshot of the session page: ${Date.now() - t0} ms`);
} finally {
  if (chromium) await chromium.close();
  for (const d of drivers) d.child.kill();
  await server.stop();
}

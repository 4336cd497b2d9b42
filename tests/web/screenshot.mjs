// The README's screenshot: the session page during `pamrc demo`'s load sweep, taken in
// headless Chromium while the diagram fills in.
//
//   cargo build --release && (cd tests/web && npm ci) && node tests/web/screenshot.mjs [OUT.png]
import { spawn } from 'node:child_process';
import { mkdtempSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { createInterface } from 'node:readline';
import { ROOT, pamrcBin, browser, getJSON, until, sleep } from './lib.mjs';

const out = process.argv[2] || join(ROOT, 'crates', 'pamrc-server', 'web', 'screenshots', 'session.png');
const work = mkdtempSync(join(tmpdir(), 'pamrc-demo-'));
// The browser first: the demo's sweep takes well under a minute on a lockstep twin, less
// than Chromium may need to start on a busy machine.
const ctx = await browser();
const page = await ctx.newPage();
await page.setViewportSize({ width: 1360, height: 900 });
const demo = spawn(pamrcBin(), ['demo', '--out', work, '--http', '127.0.0.1:0', '--keep'], { stdio: ['ignore', 'inherit', 'pipe'] });
let url = null;
createInterface({ input: demo.stderr }).on('line', (l) => {
  process.stderr.write(`${l}\n`);
  const m = l.match(/dashboard on (http:\/\/[^/\s]+)/);
  if (m && !url) url = m[1];
});
try {
  await until('the demo to print its dashboard', () => url, 60_000);
  const session = await until('the demo session', async () => (await getJSON(`${url}/api/overview`)).sessions[0], 60_000, 50);
  await page.goto(`${url}/sessions/${session.id}`);
  // Mid-sweep: a dozen load columns drawn, the loop still running.
  await page.waitForFunction(() => window.__pamrc.diagram.windows.length >= 12, null, { timeout: 300_000, polling: 50 });
  await page.screenshot({ path: out, fullPage: true });
  const st = await page.evaluate(() => ({ windows: window.__pamrc.diagram.windows.length, points: window.__pamrc.points, state: window.__pamrc.info.state, phase: window.__pamrc.info.phase }));
  console.log(`wrote ${out}: ${st.windows} load columns, ${st.points} points, session ${st.state} (${st.phase || 'no phase'})`);
  if (st.state !== 'running') throw new Error('the sweep had ended before the screenshot: run it again on a quieter machine');
} finally {
  await ctx.close();
  demo.kill('SIGINT');
  await Promise.race([new Promise((r) => demo.once('exit', r)), sleep(20_000)]);
}

// The dashboard's pools and bookings (issue 27) in a real headless browser against a real
// `pamrc serve --sim 2 --pool pam-std=sim-0,sim-1 --http`: the overview lists the pool, the
// Bookings page draws each booking in its day's column and lists it, and links the
// iCalendar feed. Screenshot: $PAMRC_WEB_OUT/bookings.png.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { mkdirSync } from 'node:fs';
import { join } from 'node:path';

import { HERE, startServer, getJSON, browser, pamrc, shown } from './lib.mjs';

const OUT = process.env.PAMRC_WEB_OUT || join(HERE, 'out');
/** Hang guard of every wait of these tests, ms. */
const GUARD_MS = 120_000;

let server;
let ctx;

before(async () => {
  mkdirSync(OUT, { recursive: true });
  server = await startServer(['--sim', '2', '--pool', 'pam-std=sim-0,sim-1']);
  ctx = await browser();
});

after(async () => {
  if (ctx) await ctx.close();
  if (server) await server.stop();
});

test('the overview lists the pool and the Bookings page draws every booking in its day', async () => {
  const url = `http://${server.grpc}`;
  // Tomorrow 09:00-11:00 UTC on the pool, the day after on one rig.
  const day = 86_400_000;
  const midnight = Math.floor(Date.now() / day) * day;
  const iso = (ms) => new Date(ms).toISOString().replace('.000Z', 'Z');
  pamrc('book', 'add', 'pool:pam-std', '--from', iso(midnight + day + 9 * 3_600_000), '--for', '2h', '--note', 'class', '--server', url);
  pamrc('book', 'add', 'sim-1', '--from', iso(midnight + 2 * day + 14 * 3_600_000), '--for', '1h', '--server', url);
  const page = await ctx.newPage();
  await page.goto(`${server.http}/`);
  const pool = await shown(page, 'p.pool[data-pool="pam-std"]', GUARD_MS);
  assert.match(await pool.innerText(), /pool:pam-std — 2 of 2 free: sim-0, sim-1/);
  await page.goto(`${server.http}/bookings`);
  await shown(page, 'tr[data-booking="b2"]', GUARD_MS);
  const slots = await page.$$eval('.slot[data-booking]', (s) => s.map((e) => [e.dataset.booking, e.textContent, e.closest('td').querySelector('.day').textContent]));
  const ymd = (ms) => new Date(ms).toISOString().slice(0, 10);
  assert.deepEqual(
    slots.map(([id, text, dayText]) => [id, text, dayText]),
    [
      ['b1', '09:00–11:00 pool:pam-std · pamrc-book', ymd(midnight + day)],
      ['b2', '14:00–15:00 sim-1 · pamrc-book', ymd(midnight + 2 * day)],
    ],
  );
  const feed = await page.$eval('#ics-link', (a) => a.getAttribute('href'));
  assert.equal(feed, '/api/bookings.ics');
  const d = await getJSON(`${server.http}/api/bookings`);
  assert.deepEqual(d.bookings.map((b) => [b.booking_id, b.state]), [['b1', 'approved'], ['b2', 'approved']]);
  await page.screenshot({ path: join(OUT, 'bookings.png'), fullPage: true, timeout: GUARD_MS });
  await page.close();
});

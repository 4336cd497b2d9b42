// The dashboard on a server with API keys (issue 14 with issue 11's access control), in a
// real headless Chromium against a real `pamrc serve --sim 2 --http 127.0.0.1:0` whose
// keys `pamrc keys add` made: login by API key for an HttpOnly, SameSite=Strict cookie;
// observers see no controls and their (or forged) control requests get 403; an operator
// controls its own session and not another's; an admin every one; a revoked key's login
// ends; every control is in the audit log.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { mkdirSync, mkdtempSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';

import { HERE, startServer, driveAs, pamrc, browsers, until, sleep, shown } from './lib.mjs';

// The hang guard of a wait that must end (never a figure: those are printed).
const GUARD_MS = 60_000;

const OUT = process.env.PAMRC_WEB_OUT || join(HERE, 'out');

let server;
let chromium;
let data;
const keys = {};

before(async () => {
  mkdirSync(OUT, { recursive: true });
  data = mkdtempSync(join(tmpdir(), 'pamrc-web-keys-'));
  for (const [name, role] of [['ada', 'admin'], ['olga', 'operator'], ['otto', 'operator'], ['oscar', 'observer']]) {
    keys[name] = pamrc('keys', 'add', name, '--role', role, '--data-dir', data).trim().split('\n').at(-1).trim();
    assert.match(keys[name], /^pamrc_[0-9A-Za-z]{8}_[0-9A-Za-z]+$/, `the key of ${name}`);
  }
  server = await startServer(['--sim', '2'], { data });
  chromium = await browsers();
});

after(async () => {
  if (chromium) await chromium.close();
  if (server) await server.stop();
});

/** A fetch as a browser's page would send it: this dashboard's origin, JSON. */
const api = (path, { method = 'GET', cookie, csrf, body, origin } = {}) => {
  const headers = { accept: 'application/json' };
  if (cookie) headers.cookie = cookie;
  if (csrf) headers['x-pamrc-csrf'] = csrf;
  if (origin) headers.origin = origin;
  if (body !== undefined) headers['content-type'] = 'application/json';
  return fetch(`${server.http}${path}`, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
};

/** Logs `name` in through the page's form in a fresh browser context. */
async function loginPage(name) {
  const ctx = await chromium.newContext({ viewport: { width: 1360, height: 900 } });
  const page = await ctx.newPage();
  await page.goto(`${server.http}/`);
  await page.waitForSelector('#login-form', { timeout: GUARD_MS });
  await page.fill('#login-key', keys[name]);
  await Promise.all([page.waitForNavigation({ timeout: GUARD_MS }), page.click('#login-submit')]);
  await page.waitForFunction(() => window.__pamrc.page === 'overview' && window.__pamrc.overview, null, { timeout: GUARD_MS });
  const cookies = await ctx.cookies();
  const cookie = cookies.find((c) => c.name === 'pamrc_session');
  assert.ok(cookie, `${name}: a session cookie`);
  const who = await page.evaluate(() => fetch('/api/whoami').then((r) => r.json()));
  return { ctx, page, cookie, header: `pamrc_session=${cookie.value}`, who };
}

async function sessionState(id, cookie) {
  const r = await api(`/api/sessions/${id}`, { cookie });
  assert.equal(r.status, 200, await r.clone().text());
  return r.json();
}

test('a dashboard with keys: login, observer without controls, forged requests refused, operators on their own, admins on all', async () => {
  // Nothing without a login: the data routes answer 401 and say how to log in.
  const anon = await api('/api/overview');
  assert.equal(anon.status, 401);
  assert.match((await anon.json()).error, /log in with your API key/);
  assert.equal((await api('/healthz')).status, 200);
  const badLogin = await api('/api/login', { method: 'POST', body: { api_key: 'pamrc_AAAAAAAA_nope' } });
  assert.equal(badLogin.status, 401);

  // Two operators each run a session (through the Python client with their keys).
  const [{ session: olgas }] = driveAs(keys.olga, 'long', server.grpc, 'sim-0', '10000000');
  const [{ session: ottos }] = driveAs(keys.otto, 'long', server.grpc, 'sim-1', '10000000');

  // The observer logs in through the page: an HttpOnly, SameSite=Strict cookie, not
  // visible to the page's JavaScript.
  const oscar = await loginPage('oscar');
  assert.equal(oscar.cookie.httpOnly, true);
  assert.equal(oscar.cookie.sameSite, 'Strict');
  assert.equal(await oscar.page.evaluate(() => document.cookie.includes('pamrc_session')), false);
  assert.equal(oscar.who.role, 'observer');
  assert.equal(oscar.who.controls, false);
  const sessions = await oscar.page.evaluate(() => window.__pamrc.overview.sessions.map((s) => s.id));
  assert.ok(sessions.includes(olgas) && sessions.includes(ottos), `the observer sees both sessions: ${sessions}`);

  // Its session and rig pages have no controls.
  await oscar.page.goto(`${server.http}/sessions/${olgas}`);
  await oscar.page.waitForFunction(() => window.__pamrc.info && window.__pamrc.frames > 2, null, { timeout: GUARD_MS });
  assert.equal(await oscar.page.locator('#ses-controls button').count(), 0, 'no control buttons for an observer');
  assert.equal(await oscar.page.isVisible('#ses-controls-card'), false);
  await oscar.page.screenshot({ path: join(OUT, 'observer-session.png'), fullPage: true, timeout: GUARD_MS });
  await oscar.page.goto(`${server.http}/rigs/sim-0`);
  await oscar.page.waitForFunction(() => window.__pamrc.info && window.__pamrc.info.holder, null, { timeout: GUARD_MS });
  assert.equal(await oscar.page.locator('#rig-controls button, #rig-controls input').count(), 0, 'no load control for an observer');

  // Forged control requests: the observer's own cookie and token, no token at all, another
  // site's origin — all 403, and the session runs on.
  const forged = [
    ['observer cookie and token', { cookie: oscar.header, csrf: oscar.who.csrf_token }],
    ['observer cookie, no token', { cookie: oscar.header }],
  ];
  const olga = await loginPage('olga');
  assert.equal(olga.who.role, 'operator');
  assert.equal(olga.who.controls, true);
  forged.push(['operator cookie, no token', { cookie: olga.header }]);
  forged.push(['operator cookie, token of another login', { cookie: olga.header, csrf: oscar.who.csrf_token }]);
  forged.push(['operator cookie and token, from another site', { cookie: olga.header, csrf: olga.who.csrf_token, origin: 'http://evil.example' }]);
  for (const [what, how] of forged) {
    for (const [path, body] of [[`/api/sessions/${olgas}/stop`, {}], [`/api/sessions/${olgas}/mode`, { closed: false }], ['/api/rigs/sim-0/load', { load_n: 140 }]]) {
      const r = await api(path, { method: 'POST', body, ...how });
      assert.equal(r.status, 403, `${what} → ${path}: ${r.status} ${await r.text()}`);
    }
  }
  const observerLoad = await api('/api/rigs/sim-0/load', { method: 'POST', body: { load_n: 140 }, cookie: oscar.header, csrf: oscar.who.csrf_token });
  assert.match((await observerLoad.json()).error, /observer/);
  let olgaNow = await sessionState(olgas, olga.header);
  assert.equal(olgaNow.state, 'running');
  assert.equal(olgaNow.mode, 'closed');

  // An operator has controls on its own session, none on another's (and 403 if forged).
  await olga.page.goto(`${server.http}/sessions/${ottos}`);
  await olga.page.waitForFunction(() => window.__pamrc.info && window.__pamrc.frames > 2, null, { timeout: GUARD_MS });
  assert.equal(await olga.page.locator('#ses-controls button').count(), 0, "no controls on another operator's session");
  const intrude = await api(`/api/sessions/${ottos}/stop`, { method: 'POST', body: {}, cookie: olga.header, csrf: olga.who.csrf_token });
  assert.equal(intrude.status, 403);
  assert.match((await intrude.json()).error, /belongs to `otto`/);

  // Her own rig's load, through the page.
  await olga.page.goto(`${server.http}/rigs/sim-0`);
  await olga.page.waitForSelector('#rig-load-set', { timeout: GUARD_MS });
  await olga.page.fill('#rig-load-n', '150');
  await olga.page.click('#rig-load-set');
  await olga.page.waitForFunction(() => /from step/.test(document.getElementById('rig-load-note').textContent), null, { timeout: GUARD_MS });
  await until('the load of sim-0 to be 150 N', async () => Math.abs((await (await api('/api/rigs/sim-0', { cookie: olga.header })).json()).load_n - 150) < 1e-9, GUARD_MS, 100);

  // Her own session: switch to open loop, then stop it, with the page's buttons.
  await olga.page.goto(`${server.http}/sessions/${olgas}`);
  await shown(olga.page, '#ses-controls button', GUARD_MS, join(OUT, 'operator-session-failed.png'));
  await olga.page.screenshot({ path: join(OUT, 'operator-session.png'), fullPage: true, timeout: GUARD_MS });
  await olga.page.click('text=Open the loop');
  await until('olga\'s session in open loop', async () => (await sessionState(olgas, olga.header)).mode === 'open', GUARD_MS, 100);
  await olga.page.click('text=Stop the session');
  await until('olga\'s session to stop', async () => (await sessionState(olgas, olga.header)).state === 'idle', GUARD_MS, 100);

  // An admin acts on anyone's: otto's session to open loop, then stopped.
  const ada = await loginPage('ada');
  assert.equal(ada.who.role, 'admin');
  await ada.page.goto(`${server.http}/sessions/${ottos}`);
  await shown(ada.page, '#ses-controls button', GUARD_MS, join(OUT, 'admin-session-failed.png'));
  await ada.page.click('text=Open the loop');
  await until('otto\'s session in open loop', async () => (await sessionState(ottos, ada.header)).mode === 'open', GUARD_MS, 100);
  await ada.page.click('text=Stop the session');
  await until('otto\'s session to stop', async () => (await sessionState(ottos, ada.header)).state === 'idle', GUARD_MS, 100);

  // Every control is in the audit log, refusals with their code.
  const audit = pamrc('audit', '--data-dir', data);
  assert.match(audit, /pamrc\.dashboard\/StopSession/);
  assert.match(audit, /pamrc\.dashboard\/SetRigLoad/);
  assert.match(audit, /pamrc\.dashboard\/Login/);
  assert.match(audit, /PERMISSION_DENIED|PermissionDenied|\b7\b/);

  // A revoked key's login ends: its requests get 401 and every live stream of it ends
  // (overview, a session's, a rig's), whatever each was waiting on.
  const readers = [];
  for (const path of ['/api/overview/events', `/api/sessions/${olgas}/events`, '/api/rigs/sim-1/events']) {
    const stream = await fetch(`${server.http}${path}`, { headers: { cookie: oscar.header, accept: 'text/event-stream' } });
    assert.equal(stream.status, 200, path);
    const reader = stream.body.getReader();
    await reader.read();
    readers.push([path, reader]);
  }
  pamrc('keys', 'revoke', 'oscar', '--data-dir', data);
  const t0 = Date.now();
  for (const [path, reader] of readers) {
    const ended = await Promise.race([
      (async () => { for (;;) { const { done } = await reader.read(); if (done) return true; } })(),
      sleep(GUARD_MS).then(() => false),
    ]);
    assert.ok(ended, `the revoked observer's live stream ${path} ended`);
    console.log(`revoked observer's stream ${path} ended after ${Date.now() - t0} ms`);
  }
  const after = await api('/api/overview', { cookie: oscar.header });
  assert.equal(after.status, 401);
  assert.match((await after.json()).error, /revoked/);
  // Failed logins are throttled per address: past the burst a try gets 429 with
  // Retry-After and its key is not even looked at (a valid one neither), and the audit log
  // gets one aggregate row for the throttled tries, not one row each. (Last in this test:
  // every login here comes from 127.0.0.1.)
  let throttled = null;
  for (let i = 0; i < 40 && !throttled; i++) {
    const r = await api('/api/login', { method: 'POST', body: { api_key: `pamrc_AAAAAAAA_wrong${i}` } });
    if (r.status === 429) throttled = r;
    else assert.equal(r.status, 401, `failed login ${i}`);
  }
  assert.ok(throttled, 'failed logins from one address are throttled');
  assert.ok(Number(throttled.headers.get('retry-after')) >= 1, 'Retry-After');
  assert.match((await throttled.json()).error, /too many failed authentications/);
  assert.equal((await api('/api/login', { method: 'POST', body: { api_key: keys.olga } })).status, 429, 'a throttled address waits, even with a valid key');
  assert.match(pamrc('audit', '--data-dir', data), /throttled login attempt/);
  for (const u of [oscar, olga, ada]) await u.ctx.close();
});

// Helpers of the dashboard tests and benchmark: the real `pamrc serve` process, the Python
// driver (drive.py, through the Python client), Debian's Chromium through playwright-core,
// and a raw server-sent-events client that can stop reading.
import { spawn, execFileSync } from 'node:child_process';
import { createInterface } from 'node:readline';
import { existsSync, mkdtempSync, readFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, dirname, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';
import net from 'node:net';

export const HERE = dirname(fileURLToPath(import.meta.url));
export const ROOT = resolve(HERE, '..', '..');
/** How long a server may take to print its address line. */
export const SERVER_START_MS = 60_000;

/** The pamrc binary: $PAMRC_BIN, else the release build in $CARGO_TARGET_DIR or ./target. */
export function pamrcBin() {
  const candidates = [
    process.env.PAMRC_BIN,
    process.env.CARGO_TARGET_DIR && join(process.env.CARGO_TARGET_DIR, 'release', 'pamrc'),
    join(ROOT, 'target', 'release', 'pamrc'),
  ].filter(Boolean);
  const found = candidates.find((p) => existsSync(p));
  if (!found) throw new Error(`no pamrc binary among ${candidates.join(', ')}: run cargo build --release first`);
  return found;
}

export const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

/** Waits for `pred()` to be truthy (polling every `everyMs`), up to `ms`; returns its value. */
export async function until(what, pred, ms, everyMs = 100) {
  const end = Date.now() + ms;
  for (;;) {
    const v = await pred();
    if (v) return v;
    if (Date.now() > end) throw new Error(`timed out after ${ms} ms waiting for ${what}`);
    await sleep(everyMs);
  }
}

/**
 * Waits up to `ms` for `selector` to be visible on `page` (its first match). On a timeout the
 * error says what the page showed: whether the first match is displayed and its box, the
 * page's frames and errors, and whether the page answered at all (a page whose main thread
 * does not answer in 5 s is named so); a screenshot goes to `shot` when given.
 */
export async function shown(page, selector, ms, shot) {
  try {
    return await page.waitForSelector(selector, { timeout: ms });
  } catch (e) {
    const probe = page.evaluate((sel) => {
      const el = document.querySelector(sel);
      const box = el ? el.getBoundingClientRect() : null;
      const hiddenBy = [];
      for (let a = el; a; a = a.parentElement) if (getComputedStyle(a).display === 'none') hiddenBy.push(a.id || a.tagName);
      const P = window.__pamrc || {};
      return {
        matches: document.querySelectorAll(sel).length,
        box: box && [box.x, box.y, box.width, box.height].map(Math.round),
        hiddenBy,
        checkVisibility: el ? el.checkVisibility() : null,
        visibilityState: document.visibilityState,
        page: P.page, frames: P.frames, points: P.points, connected: P.connected, lagMs: P.lagMs, resyncs: P.resyncs,
        errors: (P.errors || []).slice(-5),
      };
    }, selector);
    const diag = await Promise.race([probe.catch((x) => `evaluate failed: ${x.message}`), sleep(5000).then(() => 'the page did not answer in 5 s (its main thread busy)')]);
    if (shot) await Promise.race([page.screenshot({ path: shot, fullPage: true }).catch(() => {}), sleep(5000)]);
    throw new Error(`${selector} not visible after ${ms} ms; the page: ${JSON.stringify(diag)}`, { cause: e });
  }
}

/**
 * `pamrc serve --grpc 127.0.0.1:0 --http 127.0.0.1:0 ARGS`, with its addresses read back
 * from the line it prints when ready.
 */
export async function startServer(args, { data = mkdtempSync(join(tmpdir(), 'pamrc-web-')) } = {}) {
  // The long closed loops of the stall test (drive.py long: 10,000,000 steps) are above the
  // default request limits (issue 12: 864,000 steps a phase, 2,000,000 a request), raised here.
  const limits = ['--max-phase-steps', '20000000', '--max-request-steps', '20000000', '--max-queued-steps', '20000000'];
  const child = spawn(pamrcBin(), ['serve', '--grpc', '127.0.0.1:0', '--http', '127.0.0.1:0', '--data-dir', data, ...limits, ...args], {
    stdio: ['ignore', 'pipe', 'inherit'],
  });
  const lines = createInterface({ input: child.stdout });
  const first = await new Promise((ok, fail) => {
    const t = setTimeout(() => fail(new Error('pamrc serve printed no address in time')), SERVER_START_MS);
    lines.once('line', (l) => { clearTimeout(t); ok(l); });
    child.once('exit', (code) => fail(new Error(`pamrc serve exited with ${code}`)));
  });
  lines.on('line', () => {}); // keep draining
  const m = first.match(/^pamrc serve listening on (\S+) .*dashboard on (http:\/\/\S+?)\/?$/);
  if (!m) throw new Error(`unexpected first line: ${first}`);
  return {
    child,
    grpc: m[1],
    http: m[2],
    data,
    async stop() {
      if (child.exitCode !== null) return;
      child.kill('SIGINT');
      await Promise.race([new Promise((r) => child.once('exit', r)), sleep(15_000)]);
      if (child.exitCode === null) child.kill('SIGKILL');
    },
  };
}

const PYTHON = process.env.PYTHON || 'python3';

/** Runs `drive.py ARGS` to its end; its JSON lines. */
export function drive(...args) {
  return driveAs(null, ...args);
}

/** `drive` with API key `key` (PAMRC_API_KEY, which the Python client reads). */
export function driveAs(key, ...args) {
  const env = { ...process.env };
  if (key) env.PAMRC_API_KEY = key;
  else delete env.PAMRC_API_KEY;
  const text = execFileSync(PYTHON, [join(HERE, 'drive.py'), ...args], { encoding: 'utf8', timeout: 120_000, env });
  return text.trim().split('\n').filter(Boolean).map((l) => JSON.parse(l));
}

/** `pamrc ARGS` to its end; its standard output. */
export function pamrc(...args) {
  return execFileSync(pamrcBin(), args, { encoding: 'utf8', timeout: 60_000 });
}

/** Starts `drive.py ARGS` and hands back its lines as they come. */
export function driveLive(...args) {
  const child = spawn(PYTHON, [join(HERE, 'drive.py'), ...args], { stdio: ['ignore', 'pipe', 'inherit'] });
  const got = [];
  const waiters = [];
  createInterface({ input: child.stdout }).on('line', (l) => {
    const v = JSON.parse(l);
    got.push(v);
    waiters.splice(0).forEach((w) => w());
  });
  return {
    child,
    lines: got,
    async next(pred, ms = 60_000) {
      return until('a line of drive.py', () => got.find(pred), ms);
    },
  };
}

/** GET `url` as JSON. */
export async function getJSON(url) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`${url}: ${r.status} ${await r.text()}`);
  return r.json();
}

/** Headless Debian Chromium with a fresh profile. */
export async function browser() {
  const { chromium } = await import('playwright-core');
  const profile = mkdtempSync(join(tmpdir(), 'pamrc-chromium-'));
  return chromium.launchPersistentContext(profile, {
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    headless: true,
    viewport: { width: 1360, height: 900 },
    // The fresh profile is the --user-data-dir (playwright passes it from `profile`).
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking', '--no-first-run'],
  });
}

/**
 * A server-sent-events client on a raw socket, with a small receive buffer, that counts
 * bytes and parses `steps` events; `pause()` stops reading the socket entirely (the kernel
 * buffers fill, then the server's), `resume()` reads on.
 */
export function sseClient(httpUrl, path, { onEvent, headers = {} } = {}) {
  const u = new URL(httpUrl);
  const sock = net.createConnection({ host: u.hostname, port: Number(u.port) });
  const state = { bytes: 0, events: 0, frames: [], headers: null, buf: '', sock, closed: false };
  sock.setNoDelay(true);
  sock.on('connect', () => {
    const extra = Object.entries(headers).map(([k, v]) => `${k}: ${v}\r\n`).join('');
    sock.write(`GET ${path} HTTP/1.1\r\nHost: ${u.host}\r\nAccept: text/event-stream\r\nConnection: keep-alive\r\n${extra}\r\n`);
  });
  let raw = Buffer.alloc(0); // undecoded transfer-encoding bytes
  let chunked = false;
  sock.on('data', (chunk) => {
    const recvNs = BigInt(Date.now()) * 1_000_000n;
    state.bytes += chunk.length;
    raw = Buffer.concat([raw, chunk]);
    if (!state.headers) {
      const i = raw.indexOf('\r\n\r\n');
      if (i < 0) return;
      state.headers = raw.subarray(0, i).toString('latin1');
      chunked = /transfer-encoding:\s*chunked/i.test(state.headers);
      raw = raw.subarray(i + 4);
    }
    // De-chunk (HTTP/1.1 chunked transfer encoding) into the event text.
    if (chunked) {
      for (;;) {
        const eol = raw.indexOf('\r\n');
        if (eol < 0) break;
        const size = parseInt(raw.subarray(0, eol).toString('latin1'), 16);
        if (raw.length < eol + 2 + size + 2) break;
        state.buf += raw.subarray(eol + 2, eol + 2 + size).toString('utf8');
        raw = raw.subarray(eol + 2 + size + 2);
      }
    } else {
      state.buf += raw.toString('utf8');
      raw = Buffer.alloc(0);
    }
    let k;
    while ((k = state.buf.indexOf('\n\n')) >= 0) {
      const block = state.buf.slice(0, k);
      state.buf = state.buf.slice(k + 2);
      let event = 'message';
      let id = null;
      const data = [];
      for (const line of block.split('\n')) {
        if (line.startsWith('event:')) event = line.slice(6).trim();
        else if (line.startsWith('id:')) id = line.slice(3).trim();
        else if (line.startsWith('data:')) data.push(line.slice(5).replace(/^ /, ''));
      }
      if (!data.length) continue;
      state.events += 1;
      const v = JSON.parse(data.join('\n'));
      if (onEvent) onEvent(event, v, recvNs);
      if (event === 'steps' || event === 'samples') {
        state.frames.push({ recvNs, id, skipped: v.skipped, skippedTotal: v.skipped_total, lastN: v.last_n, sentMs: v.sent_unix_ms, first: v.frame.first_n, last: v.frame.last_n, t0: BigInt(v.frame.t0_ns || 0) });
      }
    }
  });
  sock.on('close', () => { state.closed = true; });
  sock.on('error', () => { state.closed = true; });
  return {
    state,
    pause() { sock.pause(); },
    resume() { sock.resume(); },
    close() { sock.destroy(); },
  };
}

/**
 * The value of counter `name` with label `stream` on the server's `/metrics` (OpenMetrics
 * text), 0 when absent.
 */
export async function streamCounter(httpUrl, name, stream) {
  const r = await fetch(`${httpUrl}/metrics`);
  if (!r.ok) throw new Error(`/metrics: ${r.status}`);
  const text = await r.text();
  const line = text.split('\n').find((l) => l.startsWith(`${name}{`) && l.includes(`stream="${stream}"`));
  return line ? Number(line.trim().split(/\s+/).at(-1)) : 0;
}

/** Reads a JSON file, or null. */
export function readJSON(p) {
  try { return JSON.parse(readFileSync(p, 'utf8')); } catch { return null; }
}

/**
 * Headless Debian Chromium for several users at once: `newContext()` on the result gives
 * each its own cookies (playwright's temporary profile per context).
 */
export async function browsers() {
  const { chromium } = await import('playwright-core');
  return chromium.launch({
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    headless: true,
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking', '--no-first-run'],
  });
}

// Dashboard load: 20 live clients of a session page on a server with 10 simulated rigs and
// one running session (closed loop on an embedded lockstep twin, as fast as it goes: the
// heaviest stream a page can watch). Three phases of equal length — no client, 20 clients,
// no client — measured in one run:
//
//   extra server CPU      (utime + stime of the server process, /proc)
//   session steps/s       (SessionInfo.steps over each phase)
//   bytes/s per client    (everything read from the socket, headers and framing included)
//   step-to-client latency (client receive time minus the server time of the oldest step
//                          in the frame: the worst step of each frame; p50 / p99 / max)
//
//   cargo build --release && (cd tests/web && npm ci) && node benches/dashboard.mjs [--seconds 30] [--clients 20]
//
// The clients are raw server-sent-events readers (tests/web/lib.mjs), not browsers: 20
// Chromium tabs would eat the two cores this is measured on and confound the server's CPU.
import { readFileSync } from 'node:fs';
import { startServer, drive, getJSON, sseClient, sleep, until } from '../tests/web/lib.mjs';

const arg = (name, dflt) => {
  const i = process.argv.indexOf(name);
  return i > 0 ? Number(process.argv[i + 1]) : dflt;
};
const SECONDS = arg('--seconds', 30);
const CLIENTS = arg('--clients', 20);
const TICKS_PER_S = 100; // CLK_TCK on Linux

function cpuTicks(pid) {
  const stat = readFileSync(`/proc/${pid}/stat`, 'utf8');
  const f = stat.slice(stat.lastIndexOf(')') + 2).split(' ');
  return Number(f[11]) + Number(f[12]);
}

/** The machine's 1-minute load average (the machine is shared: report it with the figures). */
const loadavg = () => Number(readFileSync('/proc/loadavg', 'utf8').split(' ')[0]);

function quantile(sorted, q) {
  if (!sorted.length) return NaN;
  return sorted[Math.min(sorted.length - 1, Math.floor(q * sorted.length))];
}

const server = await startServer(['--sim', '10']);
try {
  const [{ session }] = drive('long', server.grpc, 'sim-0', '20000000');
  const base = `${server.http}/api/sessions/${session}`;
  await until('the closed loop', async () => (await getJSON(base)).phase === 'closed-long', 60_000, 200);
  await sleep(2000);

  async function phase(name, clients) {
    const a = await getJSON(base);
    const c0 = cpuTicks(server.child.pid);
    const t0 = performance.now();
    const b0 = clients.map((c) => c.state.bytes);
    const f0 = clients.map((c) => c.state.frames.length);
    await sleep(SECONDS * 1000);
    const dt = (performance.now() - t0) / 1000;
    const b = await getJSON(base);
    const cpu = (cpuTicks(server.child.pid) - c0) / TICKS_PER_S / dt;
    const out = { name, steps_per_s: (b.steps - a.steps) / dt, cpu_cores: cpu, seconds: dt, loadavg_1m: loadavg() };
    if (clients.length) {
      const lat = [];
      let skipped = 0;
      clients.forEach((c, i) => {
        for (const f of c.state.frames.slice(f0[i])) {
          lat.push(Number(f.recvNs - f.t0) / 1e6);
          skipped += f.skipped;
        }
      });
      lat.sort((x, y) => x - y);
      out.bytes_per_s_per_client = clients.reduce((s, c, i) => s + c.state.bytes - b0[i], 0) / clients.length / dt;
      out.frames_per_s_per_client = clients.reduce((s, c, i) => s + c.state.frames.length - f0[i], 0) / clients.length / dt;
      out.latency_ms = { p50: quantile(lat, 0.5), p99: quantile(lat, 0.99), max: lat.at(-1), frames: lat.length };
      out.skipped_steps = skipped;
    }
    console.log(JSON.stringify(out));
    return out;
  }

  const before = await phase('no clients', []);
  const clients = Array.from({ length: CLIENTS }, () => sseClient(server.http, `/api/sessions/${session}/events`));
  await until('every client to receive frames', () => clients.every((c) => c.state.frames.length > 3), 20_000);
  const during = await phase(`${CLIENTS} clients`, clients);
  clients.forEach((c) => c.close());
  await sleep(1000);
  const afterPhase = await phase('no clients again', []);

  const refRate = (before.steps_per_s + afterPhase.steps_per_s) / 2;
  const refCpu = (before.cpu_cores + afterPhase.cpu_cores) / 2;
  console.log('\n| quantity | measured |\n|---|---|');
  console.log(`| session steps/s without clients (before / after) | ${before.steps_per_s.toFixed(0)} / ${afterPhase.steps_per_s.toFixed(0)} |`);
  console.log(`| session steps/s with ${CLIENTS} clients | ${during.steps_per_s.toFixed(0)} (${((100 * (during.steps_per_s - refRate)) / refRate).toFixed(1)} %) |`);
  console.log(`| server CPU without / with clients | ${(100 * refCpu).toFixed(0)} % / ${(100 * during.cpu_cores).toFixed(0)} % of one core (extra ${(100 * (during.cpu_cores - refCpu)).toFixed(1)} %) |`);
  console.log(`| bytes/s per client | ${(during.bytes_per_s_per_client / 1024).toFixed(1)} KiB/s (${during.frames_per_s_per_client.toFixed(1)} frames/s) |`);
  console.log(`| step-to-client latency p50 / p99 / max | ${during.latency_ms.p50.toFixed(0)} / ${during.latency_ms.p99.toFixed(0)} / ${during.latency_ms.max.toFixed(0)} ms (${during.latency_ms.frames} frames) |`);
  console.log(`| steps skipped by the clients | ${during.skipped_steps} |`);
  console.log(`| machine load average (1 min) at the end of each phase | ${[before, during, afterPhase].map((p) => p.loadavg_1m.toFixed(2)).join(' / ')} (2 cores) |`);
  drive('stop', server.grpc, session);
} finally {
  await server.stop();
}

#!/usr/bin/env python3
"""A slowloris on the dashboard port, side by side: this build against a baseline binary.

    python benches/slowloris.py [--baseline PATH] [--connections 1100] [--nofile 1024]

For each binary: `pamrc serve --sim 1 --http 127.0.0.1:0` under an open-file limit of
`--nofile` (soft and hard, the systemd default), then `--connections` TCP connections to
the dashboard from one peer (127.0.0.1), each sending the start of a request head and then
one header line every few seconds (a slowloris). While they are held, 200 gRPC health
checks, each on a new connection (what fails when the descriptors are gone), with a 2 s
deadline (after 20 failures in a row the rest count as failed). Printed per binary: connections the server still holds after the flood (the
others were closed by it), file descriptors of the process, health checks failed, and the
health latency p50/p99. Loopback only; every wait bounded.

This is a benchmark, not a test: the figures go to tests/ROBUSTNESS.md.
"""

import argparse
import os
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import time

import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc

#: Deadline of one health check, s; after FAILS_IN_A_ROW failures in a row the rest count as
#: failed (a server whose gRPC side is down would otherwise keep the run for minutes).
HEALTH_DEADLINE_S = 2
FAILS_IN_A_ROW = 20
HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def start(binary, nofile, data):
    cmd = [
        "prlimit", f"--nofile={nofile}:{nofile}", "--",
        binary, "serve", "--grpc", "127.0.0.1:0", "--http", "127.0.0.1:0", "--sim", "1", "--data-dir", data,
    ]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    line = p.stdout.readline()
    m = re.search(r"listening on (\S+) .*dashboard on http://([^/\s]+)", line)
    if not m:
        p.kill()
        sys.exit(f"{binary}: unexpected first line {line!r}")
    return p, m.group(1), m.group(2)


def fds(pid):
    try:
        return len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return -1


def health_once(grpc_addr):
    t0 = time.perf_counter()
    try:
        with grpc.insecure_channel(grpc_addr, options=[("grpc.use_local_subchannel_pool", 1)]) as ch:
            stub = health_pb2_grpc.HealthStub(ch)
            stub.Check(health_pb2.HealthCheckRequest(service=""), timeout=HEALTH_DEADLINE_S)
        return time.perf_counter() - t0, True
    except grpc.RpcError:
        return time.perf_counter() - t0, False


def run(binary, connections, nofile):
    with tempfile.TemporaryDirectory() as data:
        p, grpc_addr, http_addr = start(binary, nofile, data)
        host, port = http_addr.rsplit(":", 1)
        idle_fds = fds(p.pid)
        socks, refused_at_connect = [], 0
        for _ in range(connections):
            s = socket.socket()
            s.settimeout(5)
            try:
                s.connect((host, int(port)))
                s.sendall(b"GET / HTTP/1.1\r\nHost: " + http_addr.encode() + b"\r\n")
                socks.append(s)
            except OSError:
                refused_at_connect += 1
                s.close()
        # Trickle: one header line per held connection, twice, 3 s apart.
        for _ in range(2):
            time.sleep(3)
            for s in socks:
                try:
                    s.sendall(b"X-Slow: 1\r\n")
                except OSError:
                    pass
        # Which connections does the server still hold? Those it closed read EOF (or a 503).
        held = 0
        for s in socks:
            s.setblocking(False)
            try:
                data_ = s.recv(4096)
                if data_ == b"":
                    continue  # closed by the server
                if data_.startswith(b"HTTP/1.1 503"):
                    continue
                held += 1
            except BlockingIOError:
                held += 1
            except OSError:
                continue
        fds_flood = fds(p.pid)
        lat, failed, in_a_row = [], 0, 0
        for i in range(200):
            if in_a_row >= FAILS_IN_A_ROW:
                failed += 200 - i
                break
            dt, ok = health_once(grpc_addr)
            if ok:
                lat.append(dt)
                in_a_row = 0
            else:
                failed += 1
                in_a_row += 1
        for s in socks:
            s.close()
        p.terminate()
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
        lat.sort()
        q = lambda f: lat[min(len(lat) - 1, int(f * len(lat)))] * 1e3 if lat else float("nan")
        return {
            "held": held,
            "opened": len(socks),
            "refused_at_connect": refused_at_connect,
            "fds_idle": idle_fds,
            "fds_flood": fds_flood,
            "health_failed": failed,
            "health_p50_ms": q(0.5),
            "health_p99_ms": q(0.99),
        }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--binary", default=os.environ.get("PAMRC_BIN") or os.path.join(ROOT, "target/release/pamrc"))
    ap.add_argument("--baseline", help="a pamrc binary to compare with (e.g. one built at ffe2f69)")
    ap.add_argument("--connections", type=int, default=1100)
    ap.add_argument("--nofile", type=int, default=1024)
    args = ap.parse_args()
    rows = [("this build", args.binary)] + ([("baseline", args.baseline)] if args.baseline else [])
    print(f"slowloris: {args.connections} connections from one peer to the dashboard, open-file limit {args.nofile}; load {os.getloadavg()[0]:.1f}")
    print("| binary | held by the server | fds idle -> flooded | gRPC health failed (of 200, new connection each) | health p50 / p99 ms |")
    print("|---|---|---|---|---|")
    for name, b in rows:
        r = run(b, args.connections, args.nofile)
        print(
            f"| {name} | {r['held']} of {r['opened']} (connect refused {r['refused_at_connect']}) | "
            f"{r['fds_idle']} -> {r['fds_flood']} | {r['health_failed']} | {r['health_p50_ms']:.1f} / {r['health_p99_ms']:.1f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()

"""Recorder throughput and CPU share.

1. The writer alone (in-process, no zenoh): messages/s for the synthetic landing's mix of topics.
2. The recorder process (`deckland run recorder`) over a real zenoh router on loopback:
   a) at a SIL-like load (default 400 msg/s): CPU share of one core, recorded vs published;
   b) saturated (publish as fast as possible for a few seconds): messages/s recorded, drops.

    .venv/bin/python bench/bench_recorder.py [--rate 400] [--seconds 5]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil
import zenoh
from deckland.services.recorder.params import RecorderParams
from deckland.services.recorder.reader import read_log
from deckland.services.recorder.synthetic import synthetic_landing
from deckland.services.recorder.writer import LogWriter
from deckland.shared import keys
from deckland.shared.codec import decode
from deckland.shared.messages import Health
from deckland.shared.zenoh_config import ZenohSettings, build_config


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bench_writer(tmp: Path) -> None:
    events = synthetic_landing(time.time())
    events = [e for e in events if not e[1].endswith("binary")]
    reps = 10
    w = LogWriter(tmp / "writer", "hexa1", "ground", RecorderParams())
    t_cpu, t_wall = time.process_time(), time.perf_counter()
    n = 0
    for r in range(reps):
        for t, k, p in events:
            now = t + r * 10.0
            w.write(k, p, now)
            w.tick(now)
            n += 1
    w.close(time.time())
    wall = time.perf_counter() - t_wall
    cpu = time.process_time() - t_cpu
    size = sum(f.stat().st_size for f in w.files)
    print(f"writer alone (validate on):  {n / wall:9.0f} msg/s   {cpu / n * 1e6:6.1f} us CPU/msg   "
          f"{size / n:5.0f} B/msg in file")
    w = LogWriter(tmp / "writer2", "hexa1", "ground", RecorderParams(validate=False))
    t_wall = time.perf_counter()
    for r in range(reps):
        for t, k, p in events:
            w.write(k, p, t + r * 10.0)
            w.tick(t + r * 10.0)
    w.close(time.time())
    print(f"writer alone (validate off): {n / (time.perf_counter() - t_wall):9.0f} msg/s")


def run_process(tmp: Path, rate: float, seconds: float) -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(build_config(ZenohSettings(mode="router", listen=[ep])))
    sess = zenoh.open(build_config(ZenohSettings(mode="peer", connect=[ep])))
    out = tmp / "proc"
    proc = subprocess.Popen([sys.executable, "-m", "deckland", "run", "recorder", "--connect", ep, "--output-dir",
                             str(out), "--log-level", "warning"], start_new_session=True)
    health: list[Health] = []
    sub = sess.declare_subscriber(keys.health("ground", "recorder"),
                                  lambda s: health.append(decode(s.payload.to_bytes(), Health)))
    try:
        deadline = time.time() + 30
        while not any(h.status == "ok" for h in health):
            if time.time() > deadline:
                raise SystemExit("recorder did not start")
            time.sleep(0.1)
        ps = psutil.Process(proc.pid)
        events = [e for e in synthetic_landing(time.time()) if not e[1].endswith("binary")]
        pubs = {k: sess.declare_publisher(k) for k in {e[1] for e in events}}

        def load(rate_hz: float | None, dur: float) -> tuple[int, float, float]:
            ps.cpu_percent(None)
            cpu0 = ps.cpu_times()
            t0 = time.perf_counter()
            i = 0
            while True:
                now = time.perf_counter()
                if now - t0 >= dur:
                    break
                if rate_hz is not None:
                    due = t0 + i / rate_hz
                    if due > now:
                        time.sleep(due - now)
                _, k, p = events[i % len(events)]
                pubs[k].put(p)
                i += 1
            wall = time.perf_counter() - t0
            cpu1 = ps.cpu_times()
            return i, wall, (cpu1.user + cpu1.system - cpu0.user - cpu0.system)

        def recorded() -> int:
            time.sleep(1.5)  # next heartbeat carries the counters
            return health[-1].counters.get("recorded", 0) if health else 0

        base = recorded()
        c0, w0 = ps.cpu_times(), time.perf_counter()
        time.sleep(min(seconds, 3.0))  # nothing published: the idle cost
        c1, wall = ps.cpu_times(), time.perf_counter() - w0
        cpu = c1.user + c1.system - c0.user - c0.system
        print(f"process idle:                CPU {100 * cpu / wall:5.1f} % of one core")
        base = recorded()
        n, wall, cpu = load(rate, seconds)
        rec = recorded() - base
        print(f"process at {rate:.0f} msg/s:       published {n}, recorded {rec} (incl. own health), "
              f"CPU {100 * cpu / wall:5.1f} % of one core, {cpu / max(n, 1) * 1e6:6.1f} us CPU/msg")
        base = rec + base
        n, wall, cpu = load(None, seconds)
        time.sleep(1.0)
        rec = recorded() - base
        drops = health[-1].counters.get("dropped_queue_full", 0)
        print(f"process saturated:           published {n / wall:7.0f} msg/s, recorded {rec / wall:7.0f} msg/s "
              f"({rec} of {n}; queue drops {drops}), CPU {100 * cpu / wall:5.1f} % of one core")
        for p in pubs.values():
            p.undeclare()
    finally:
        sub.undeclare()
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)
        sess.close()
        router.close()
    files = sorted(out.glob("*.mcap"))
    total = sum(len(read_log(f).messages) for f in files)
    size = sum(f.stat().st_size for f in files)
    print(f"files: {len(files)}, {total} messages, {size / 1e6:.1f} MB; closed cleanly: "
          f"{all(read_log(f).walk.has_footer for f in files)}")
    print(json.dumps({"note": "2-core machine shared with other work; figures vary run to run"}))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=400.0, help="published messages/s for the steady run")
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_recorder_") as d:
        tmp = Path(d)
        bench_writer(tmp)
        run_process(tmp, args.rate, args.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())

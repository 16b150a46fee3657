"""CPU time and peak RSS per service over a scripted SIL landing (default: 60 s of hover+landing).

    .venv/bin/python bench/bench_services.py [--land-after 20] [--wind 4] [--sea-state 4]

Samples every child process of `deckland sil` with psutil every 0.25 s and prints a table:
service, CPU seconds (user+system), mean CPU share of one core, peak RSS. The airborne services must fit a BeagleBone
Black (1 GHz Cortex-A8, 512 MB): on this x86 machine multiply CPU by roughly 10-20 for an estimate there.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil


def service_name(cmdline: list[str]) -> str | None:
    if "run" not in cmdline:
        return None
    i = cmdline.index("run")
    if i + 1 >= len(cmdline):
        return None
    name = cmdline[i + 1]
    if name == "rtk-relay" and "--rover" in cmdline:
        name += ":" + cmdline[cmdline.index("--rover") + 1]
    return name


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--land-after", type=float, default=20.0)
    ap.add_argument("--wind", type=float, default=4.0)
    ap.add_argument("--sea-state", type=int, default=4)
    ap.add_argument("--timeout", type=float, default=300.0)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="deckland-bench-"))
    cmd = [sys.executable, "-m", "deckland", "sil", "--headless", "--free-ports", "--quiet", "--land-after",
           str(args.land_after), "--until-landed", "--timeout", str(args.timeout), "--seed", "1", "--wind",
           str(args.wind), "--sea-state", str(args.sea_state), "--report", str(tmp / "report.json"),
           "--record", "--log-dir", str(tmp / "logs")]
    t0 = time.monotonic()
    launcher = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    parent = psutil.Process(launcher.pid)
    stats: dict[str, dict[str, float]] = {}
    while launcher.poll() is None:
        try:
            kids = parent.children(recursive=True)
        except psutil.NoSuchProcess:
            break
        for k in kids:
            try:
                with k.oneshot():
                    name = service_name(k.cmdline())
                    if name is None:
                        continue
                    ct = k.cpu_times()
                    rss = k.memory_info().rss
                    start = k.create_time()
            except (psutil.NoSuchProcess, psutil.AccessDenied):
                continue
            s = stats.setdefault(name, {"cpu_s": 0.0, "peak_rss": 0.0, "start": start, "last": start})
            s["cpu_s"] = max(s["cpu_s"], ct.user + ct.system)
            s["peak_rss"] = max(s["peak_rss"], rss)
            s["last"] = time.time()
        time.sleep(0.25)
    wall = time.monotonic() - t0
    rep = json.loads((tmp / "report.json").read_text()) if (tmp / "report.json").exists() else {}
    print(f"scripted landing: outcome {rep.get('outcome')}, wall {wall:.1f} s, "
          f"touchdown error {rep.get('touchdown_error_m')} m")
    print(f"{'service':28s} {'CPU s':>8s} {'CPU %':>7s} {'peak RSS MB':>12s}")
    for name, s in sorted(stats.items()):
        life = max(1e-3, s["last"] - s["start"])
        print(f"{name:28s} {s['cpu_s']:8.2f} {100 * s['cpu_s'] / life:6.1f}% {s['peak_rss'] / 2**20:12.1f}")
    recorder_throughput(tmp / "logs", stats.get("recorder"))
    return 0


def recorder_throughput(log_dir: Path, rec: dict[str, float] | None) -> None:
    """Messages the recorder wrote during the landing, per second, and its CPU per message."""
    try:
        from deckland.services.recorder.reader import read_logs
    except ImportError:
        return
    files = sorted(log_dir.glob("*.mcap"))
    if not files:
        print("recorder: no MCAP file written")
        return
    log = read_logs(files)
    n = len(log.messages)
    span = (log.messages[-1].log_time_s - log.messages[0].log_time_s) if n > 1 else 0.0
    line = f"recorder: {n} messages over {span:.1f} s = {n / max(span, 1e-9):.0f} msg/s"
    if rec:
        line += f", {1e6 * rec['cpu_s'] / max(n, 1):.0f} us CPU per message (whole process)"
    print(line)


if __name__ == "__main__":
    sys.exit(main())

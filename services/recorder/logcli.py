"""`deckland log info FILE` and `deckland log recover FILE [-o OUT]`."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, IndexType, Writer

from .reader import LogError, WalkResult, read_log, walk_records


def _utc(t_s: float) -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(t_s)) + f".{int((t_s % 1) * 1000):03d} UTC"


def info(path: Path, out=None) -> int:
    out = out or sys.stdout
    log = read_log(path, sort=False)
    w = log.walk
    size = path.stat().st_size
    print(f"file:      {path} ({size / 1e6:.2f} MB)", file=out)
    if w.has_footer:
        state = "complete (summary and footer present)"
    elif w.complete:
        state = "data intact, no footer"
    else:
        state = f"TRUNCATED: {w.reason}; `deckland log recover` rewrites it"
    print(f"state:     {state}", file=out)
    for md in log.metadata:
        if md.name == "deckland":
            items = ", ".join(f"{k}={v}" for k, v in md.metadata.items() if v)
            print(f"metadata:  {items}", file=out)
    msgs = log.messages
    if not msgs:
        print("messages:  0", file=out)
        return 0
    t0 = min(m.log_time_ns for m in msgs) * 1e-9
    t1 = max(m.log_time_ns for m in msgs) * 1e-9
    span = t1 - t0
    print(f"start:     {_utc(t0)}", file=out)
    print(f"end:       {_utc(t1)}", file=out)
    print(f"duration:  {span:.3f} s", file=out)
    print(f"messages:  {len(msgs)}" + (f" (+{log.orphans} without channel)" if log.orphans else ""), file=out)
    per: dict[str, list[int]] = {}
    schema: dict[str, str] = {}
    for m in msgs:
        per.setdefault(m.topic, []).append(m.log_time_ns)
        schema[m.topic] = m.schema_name or "(schemaless json)"
    width = max(len(t) for t in per)
    print(f"\n{'topic':{width}s}  {'messages':>8s}  {'rate Hz':>8s}  {'first s':>8s}  {'last s':>8s}  schema",
          file=out)
    for topic in sorted(per):
        ts = per[topic]
        n = len(ts)
        a, b = min(ts) * 1e-9, max(ts) * 1e-9
        rate = (n - 1) / (b - a) if n > 1 and b > a else 0.0
        print(f"{topic:{width}s}  {n:8d}  {rate:8.2f}  {a - t0:8.2f}  {b - t0:8.2f}  {schema[topic]}", file=out)
    return 0


def recover(src: Path, dst: Path) -> tuple[int, WalkResult]:
    """Rewrite ``src`` (possibly truncated) into a complete MCAP ``dst`` with every complete message.
    Returns (messages written, how the walk over ``src`` ended)."""
    res = WalkResult()
    if dst.resolve() == src.resolve():
        raise LogError("recover needs an output different from the input")
    tmp = dst.with_name(dst.name + ".part")
    n = 0
    with open(tmp, "wb") as fh:
        w = Writer(fh, compression=CompressionType.NONE, index_types=IndexType.ALL)
        w.start(profile="", library="deckland-recorder (recovered)")
        schema_map: dict[int, int] = {0: 0}
        chan_map: dict[int, int] = {}
        for rec in walk_records(src, res):
            if isinstance(rec, Schema):
                if rec.id not in schema_map:
                    schema_map[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel):
                if rec.id not in chan_map:
                    chan_map[rec.id] = w.register_channel(rec.topic, rec.message_encoding,
                                                          schema_map.get(rec.schema_id, 0), dict(rec.metadata))
            elif isinstance(rec, Message):
                cid = chan_map.get(rec.channel_id)
                if cid is None:
                    continue
                w.add_message(channel_id=cid, log_time=rec.log_time, data=rec.data,
                              publish_time=rec.publish_time, sequence=rec.sequence)
                n += 1
            elif isinstance(rec, Metadata):
                w.add_metadata(rec.name, dict(rec.metadata))
            elif isinstance(rec, Attachment):
                w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
        w.add_metadata("deckland_recovery", {"source": src.name, "stopped_at_byte": str(res.stopped_at),
                                             "reason": res.reason or "complete"})
        w.finish()
    tmp.replace(dst)
    return n, res


def main_log(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="deckland log", description="inspect and repair deckland MCAP logs")
    sub = p.add_subparsers(dest="cmd", required=True)
    pi = sub.add_parser("info", help="topics, counts, rates, time span")
    pi.add_argument("file", type=Path, nargs="+")
    pr = sub.add_parser("recover", help="rewrite a truncated log into a valid one (every complete message)")
    pr.add_argument("file", type=Path)
    pr.add_argument("-o", "--output", type=Path, default=None,
                    help="output file (default FILE with .recovered.mcap)")
    args = p.parse_args(argv)
    files = args.file if isinstance(args.file, list) else [args.file]
    missing = [f for f in files if not f.is_file()]
    if missing:
        print(f"deckland log: no such file: {missing[0]}", file=sys.stderr)
        return 2
    try:
        if args.cmd == "info":
            for i, f in enumerate(files):
                if i:
                    print()
                info(f)
            return 0
        out = args.output or args.file.with_name(args.file.stem + ".recovered.mcap")
        n, res = recover(args.file, out)
    except LogError as exc:
        print(f"deckland log: {exc}", file=sys.stderr)
        return 2
    how = "input was complete" if res.has_footer else f"input stopped: {res.reason}"
    print(f"recovered {n} messages into {out} ({how}; {res.dropped_chunks} incomplete chunk(s) dropped)")
    return 0

"""`deckland replay FILE [--speed X] [--topics KEYEXPR ...]`: republish a log on zenoh with its original timing
(log-time gaps / speed), payloads unchanged, so any service or the ground station runs against recorded data.

``--restamp`` shifts ``stamp_s`` and ``sample_time_s`` of every JSON object by (replay start - log start), for
consumers that judge freshness by stamps; otherwise payloads are byte-for-byte the recorded ones.

Command topics (operator commands, autopilot commands, parameter changes) are left out unless
``--include-commands``: replayed next to live services they would arm, take off, land or retune them.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time
from pathlib import Path
from typing import Any

from deckland.shared.zenoh_config import add_zenoh_arguments, open_session, settings_from

from .reader import LogError, LogMessage, read_logs, topic_matcher

log = logging.getLogger("deckland.replay")

#: topics that make live services act (operator and autopilot commands, parameter changes): never replayed
#: unless --include-commands, so a replay next to live services cannot arm, take off, land or retune them
COMMAND_TOPICS = ("deckland/*/fsm/command", "deckland/*/autopilot/command", "deckland/*/params/*/set")


def restamp(data: bytes, offset_s: float) -> bytes:
    try:
        obj = json.loads(data)
    except ValueError:
        return data
    if not isinstance(obj, dict):
        return data
    for k in ("stamp_s", "sample_time_s"):
        if isinstance(obj.get(k), int | float) and not isinstance(obj.get(k), bool):
            obj[k] = obj[k] + offset_s
    return json.dumps(obj, separators=(",", ":")).encode()


def declare_publishers(session: Any, topics: list[str], settle_s: float = 1.0) -> dict[str, Any]:
    """Declare one publisher per topic (congestion control BLOCK: a replay must not drop), then wait until the
    subscribers' routes reached this new session (a publisher matches) or ``settle_s`` passed, so the first
    messages are not put into the void."""
    import zenoh

    pubs = {t: session.declare_publisher(t, congestion_control=zenoh.CongestionControl.BLOCK) for t in topics}
    deadline = time.monotonic() + settle_s
    while time.monotonic() < deadline:
        if any(p.matching_status.matching for p in pubs.values()):
            time.sleep(0.1)  # the other routes arrive together
            break
        time.sleep(0.02)
    return pubs


def replay(session: Any, msgs: list[LogMessage], speed: float = 1.0, restamp_stamps: bool = False,
           stop: threading.Event | None = None, settle_s: float = 1.0) -> int:
    """Publish ``msgs`` (sorted by log time) with their timing; returns the number published.
    ``invalid/...`` channels (payloads that failed their schema when recorded) are not replayed."""
    msgs = [m for m in msgs if not m.topic.startswith("invalid/")]
    if not msgs:
        return 0
    stop = stop or threading.Event()
    pubs = declare_publishers(session, sorted({m.topic for m in msgs}), settle_s)
    t_log0 = msgs[0].log_time_ns
    wall0 = time.time()
    mono0 = time.monotonic()
    offset = wall0 - t_log0 * 1e-9
    n = 0
    try:
        for m in msgs:
            due = mono0 + (m.log_time_ns - t_log0) * 1e-9 / speed
            delay = due - time.monotonic()
            if delay > 0 and stop.wait(delay):
                break
            pubs[m.topic].put(restamp(m.data, offset) if restamp_stamps else m.data)
            n += 1
    finally:
        for pub in pubs.values():
            pub.undeclare()
    return n


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="deckland replay", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("file", type=Path, nargs="+", help="MCAP log (several: a rotated chain, replayed as one)")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed factor (default 1 = real time)")
    p.add_argument("--topics", action="append", default=None, metavar="KEYEXPR",
                   help="only these topics (zenoh key expressions such as 'deckland/sim/**'), repeatable")
    p.add_argument("--exclude", action="append", default=None, metavar="KEYEXPR",
                   help="leave out these topics, repeatable (e.g. 'deckland/*/health/*')")
    p.add_argument("--include-commands", action="store_true",
                   help="also replay " + ", ".join(COMMAND_TOPICS) + " (left out by default: they act on live services)")
    p.add_argument("--restamp", action="store_true", help="shift stamp_s/sample_time_s to the replay time")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    add_zenoh_arguments(p)
    args = p.parse_args(argv)
    from deckland.cli import setup_logging

    setup_logging(args.log_level)
    if not (args.speed > 0):
        print("deckland replay: --speed must be > 0", file=sys.stderr)
        return 2
    missing = [f for f in args.file if not f.is_file()]
    if missing:
        print(f"deckland replay: no such file: {missing[0]}", file=sys.stderr)
        return 2
    try:
        zs = settings_from(args)
        contents = read_logs(args.file, args.topics)
    except (LogError, ValueError) as exc:
        print(f"deckland replay: {exc}", file=sys.stderr)
        return 2
    msgs = contents.messages
    exclude = list(args.exclude or []) + ([] if args.include_commands else list(COMMAND_TOPICS))
    if exclude:
        excl = topic_matcher(exclude)
        msgs = [m for m in msgs if not excl(m.topic)]
    if not msgs:
        print("deckland replay: no messages to replay (check --topics/--exclude)", file=sys.stderr)
        return 1
    span = (msgs[-1].log_time_ns - msgs[0].log_time_ns) * 1e-9
    log.info("replaying %d messages on %d topics, %.1f s of log at %gx", len(msgs),
             len({m.topic for m in msgs}), span, args.speed)
    session = open_session(zs)
    stop = threading.Event()
    try:
        n = replay(session, msgs, args.speed, args.restamp, stop)
    except KeyboardInterrupt:
        stop.set()
        n = -1
    finally:
        time.sleep(0.2)  # let the last samples leave
        session.close()
    if n >= 0:
        log.info("replayed %d messages", n)
    return 0

"""Recorder: MCAP content (both mcap readers, JSON Schemas, validation), rotation, write errors, kill -9 + recover.

Layers: the writer in-process (fake time, real files, /dev/full for a real ENOSPC), then the recorder as a process
over a real zenoh router (SIGKILL mid-recording; output directory taken away under it).
"""

from __future__ import annotations

import io
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from deckland.services.recorder.core import INVALID_PREFIX, classify, log_file_name
from deckland.services.recorder.logcli import recover
from deckland.services.recorder.params import RecorderParams
from deckland.services.recorder.reader import read_log
from deckland.services.recorder.synthetic import (
    BINARY_KEY,
    SCHEMALESS_KEY,
    synthetic_landing,
    write_log,
)
from deckland.services.recorder.writer import LogWriter
from deckland.shared import keys
from deckland.shared.codec import encode
from deckland.shared.graph import schema_for_key
from deckland.shared.messages import FsmState, Health, OperatorCommand

mcap_reader = pytest.importorskip("mcap.reader")
from conftest import wait_for  # noqa: E402
from mcap.stream_reader import StreamReader  # noqa: E402

# ------------------------------------------------------------------------------------------ JSON Schema checks

try:
    import jsonschema  # type: ignore[import-not-found]
except ImportError:  # not installed here: a small structural validator for what msgspec's schemas use
    jsonschema = None


def _check(inst, sch: dict, root: dict, path: str = "$") -> list[str]:
    if "$ref" in sch:
        name = sch["$ref"].split("/")[-1]
        return _check(inst, root["$defs"][name], root, path)
    if "anyOf" in sch:
        if any(not _check(inst, s, root, path) for s in sch["anyOf"]):
            return []
        return [f"{path}: {inst!r} matches none of anyOf"]
    errs = []
    if "enum" in sch and inst not in sch["enum"]:
        errs.append(f"{path}: {inst!r} not in {sch['enum']}")
    t = sch.get("type")
    ok = {"object": lambda x: isinstance(x, dict), "array": lambda x: isinstance(x, list),
          "string": lambda x: isinstance(x, str), "boolean": lambda x: isinstance(x, bool),
          "integer": lambda x: isinstance(x, int) and not isinstance(x, bool),
          "number": lambda x: isinstance(x, int | float) and not isinstance(x, bool),
          "null": lambda x: x is None}
    if t is not None and not ok[t](inst):
        return errs + [f"{path}: {inst!r} is not {t}"]
    if t == "object":
        props = sch.get("properties", {})
        for r in sch.get("required", []):
            if r not in inst:
                errs.append(f"{path}: missing {r}")
        for k, v in inst.items():
            if k in props:
                errs += _check(v, props[k], root, f"{path}.{k}")
            elif sch.get("additionalProperties") is False:
                errs.append(f"{path}: unexpected {k}")
            elif isinstance(sch.get("additionalProperties"), dict):
                errs += _check(v, sch["additionalProperties"], root, f"{path}.{k}")
    if t == "array" and "items" in sch:
        for i, v in enumerate(inst):
            errs += _check(v, sch["items"], root, f"{path}[{i}]")
    return errs


def validate(instance, schema: dict) -> None:
    if jsonschema is not None:
        jsonschema.validate(instance, schema)
        return
    errs = _check(instance, schema, schema)
    assert not errs, errs[:5]


def test_validator_catches_bad_messages():
    from deckland.shared.codec import json_schema

    s = json_schema(FsmState)
    good = json.loads(encode(FsmState(stamp_s=1, sample_time_s=1, state="HOVER", time_in_state_s=0,
                                      land_requested=False, land_permission=False, permission_policy="x",
                                      retries=0, attempt=0, reason="", data_ok=True, engaged=True,
                                      height_ref_m=1, descent_rate_mps=0, use_filtered_deck=True)))
    validate(good, s)
    for bad in ({**good, "state": "JUMP"}, {**good, "retries": 1.5}, {**good, "nope": 1},
                {k: v for k, v in good.items() if k != "attempt"}):
        with pytest.raises(AssertionError if jsonschema is None else jsonschema.ValidationError):
            validate(bad, s)


# ------------------------------------------------------------------------------------------ core

def test_classify_routes_schema_schemaless_invalid_and_binary():
    key = keys.fsm_command("hexa1")
    good = encode(OperatorCommand(stamp_s=12.5, sample_time_s=12.0, id="a", command="land"))
    e = classify(key, good)
    assert e is not None and e.topic == key and e.schema is OperatorCommand and e.publish_time_s == 12.5
    e = classify(key, b'{"stamp_s": 3.0, "command": "jump"}')
    assert e is not None and e.topic == INVALID_PREFIX + key and e.schema is None and e.kind == "invalid"
    e = classify(SCHEMALESS_KEY, b'{"stamp_s": 7.0, "x": 1}')
    assert e is not None and e.schema is None and e.kind == "schemaless" and e.publish_time_s == 7.0
    e = classify(SCHEMALESS_KEY, b"[1, 2]")
    assert e is not None and e.publish_time_s is None
    assert classify(SCHEMALESS_KEY, b"\x00\x01") is None
    assert classify(key, b"\x00\x01") is None
    name = log_file_name("hexa1", "ground", 1_700_000_000.0, 3)
    assert name == "deckland_20231114_221320_hexa1_ground_003.mcap"


# ------------------------------------------------------------------------------------------ file content

def _expected(events):
    return [(k, p) for _, k, p in events if k != BINARY_KEY]


def test_log_reads_completely_with_seeking_and_nonseeking_readers(tmp_path):
    t0 = 1_797_000_000.0
    events = synthetic_landing(t0)
    w = write_log(events, tmp_path)
    assert len(w.files) == 1 and w.stats["skipped_not_json"] == sum(1 for e in events if e[1] == BINARY_KEY)
    path = w.files[0]
    expected = _expected(events)

    # seeking reader on a seekable file: summary present, every message, in order
    with open(path, "rb") as fh:
        r = mcap_reader.make_reader(fh)
        summary = r.get_summary()
        assert summary is not None and summary.statistics.message_count == len(expected)
        got = [(ch.topic, msg.data, sch) for sch, ch, msg in r.iter_messages(log_time_order=True)]
    assert [(t, d) for t, d, _ in got] == expected

    # non-seeking: make_reader over a pipe, and the StreamReader
    rfd, wfd = os.pipe()
    data = path.read_bytes()

    def feed():
        with os.fdopen(wfd, "wb") as out:
            out.write(data)
    th = threading.Thread(target=feed)
    th.start()
    with os.fdopen(rfd, "rb") as pipe:
        assert not pipe.seekable()
        r2 = mcap_reader.make_reader(pipe)
        assert type(r2).__name__ == "NonSeekingReader"
        got2 = [(ch.topic, msg.data) for _, ch, msg in r2.iter_messages(log_time_order=False)]
    th.join()
    assert got2 == expected
    recs = list(StreamReader(io.BytesIO(data), validate_crcs=True).records)
    assert sum(1 for x in recs if type(x).__name__ == "Message") == len(expected)

    # schemas: JSON Schema objects from shared; every message validates; schemaless channel has schema id 0
    with open(path, "rb") as fh:
        r = mcap_reader.make_reader(fh)
        summary = r.get_summary()
        channels = summary.channels
        schemas = summary.schemas
        for ch in channels.values():
            assert ch.message_encoding == "json"
            cls = schema_for_key(ch.topic)
            if cls is None:
                assert ch.schema_id == 0 and ch.topic == SCHEMALESS_KEY
                continue
            sch = schemas[ch.schema_id]
            assert sch.encoding == "jsonschema" and sch.name == f"deckland.{cls.__name__}"
            assert json.loads(sch.data)["type"] == "object"
        n = 0
        for sch, _ch, msg in r.iter_messages():
            obj = json.loads(msg.data)
            assert msg.log_time == int((obj["stamp_s"] + 0.0002) * 1e9) or abs(
                msg.log_time - (obj["stamp_s"] + 0.0002) * 1e9) < 2000
            assert msg.publish_time == int(obj["stamp_s"] * 1e9)
            if sch is not None:
                validate(obj, json.loads(sch.data))
                n += 1
        assert n == len(expected) - sum(1 for k, _ in expected if k == SCHEMALESS_KEY)
        # one schema record per class, shared by channels of the same type
        assert len(schemas) == len({schema_for_key(c.topic) for c in channels.values()} - {None})


def test_invalid_payloads_are_kept_apart_and_counted(tmp_path):
    t = 1_797_000_000.0
    w = LogWriter(tmp_path, "hexa1", "ground", RecorderParams())
    key = keys.fsm_command("hexa1")
    w.write(key, encode(OperatorCommand(stamp_s=t, sample_time_s=t, id="a", command="land")), t)
    w.write(key, b'{"stamp_s": 1.0, "command": "jump"}', t + 0.1)
    w.write(key, b"garbage", t + 0.2)
    w.close(t + 1)
    assert (w.stats["recorded"], w.stats["invalid"], w.stats["skipped_not_json"]) == (2, 1, 1)
    log = read_log(w.files[0])
    assert [m.topic for m in log.messages] == [key, INVALID_PREFIX + key]


# ------------------------------------------------------------------------------------------ rotation

def _ticks(n: int, t0: float, dt: float, size: int = 200):
    key = keys.health("hexa1", "x")
    for i in range(n):
        t = t0 + i * dt
        yield t, key, encode(Health(stamp_s=t, sample_time_s=t, service="x", scope="hexa1", pid=1, uptime_s=t - t0,
                                    status="ok", detail="y" * size))


def test_rotation_by_size(tmp_path):
    p = RecorderParams(max_file_size_mb=0.05, chunk_size_bytes=8192)
    events = list(_ticks(1000, 1_797_000_000.0, 0.01))  # ~400 B each: ~400 kB
    w = write_log(events, tmp_path, params=p)
    assert len(w.files) >= 6, w.files
    assert len(set(w.files)) == len(w.files)
    total = 0
    for f in w.files:
        size = f.stat().st_size
        assert size < 0.05e6 + 8192 + 20_000, (f, size)  # limit + one chunk + summary
        with open(f, "rb") as fh:
            total += sum(1 for _ in mcap_reader.make_reader(fh).iter_messages())
    assert total == len(events)
    assert w.stats["rotations"] == len(w.files) - 1
    # the chain is documented in each file's metadata
    md = [m for m in read_log(w.files[1]).metadata if m.name == "deckland"][0]
    assert md.metadata["previous_file"] == w.files[0].name


def test_rotation_by_duration(tmp_path):
    p = RecorderParams(max_file_duration_s=2.0)
    events = list(_ticks(100, 1_797_000_000.0, 0.1, size=10))  # 10 s
    w = write_log(events, tmp_path, params=p)
    assert len(w.files) == 5, w.files
    for f in w.files:
        log = read_log(f)
        assert log.walk.has_footer
        span = (log.messages[-1].log_time_ns - log.messages[0].log_time_ns) * 1e-9
        assert span < 2.0
    assert sum(len(read_log(f).messages) for f in w.files) == 100


# ------------------------------------------------------------------------------------------ write errors

def test_disk_full_at_open_is_reported_and_recording_resumes_with_nothing_lost(tmp_path):
    """A real ENOSPC from the kernel (/dev/full) on the first two files, then a working disk."""
    statuses: list[tuple[str, str]] = []
    fails = {"n": 2}

    def opener(path: Path):
        if fails["n"] > 0:
            fails["n"] -= 1
            return open("/dev/full", "wb")  # noqa: SIM115
        return open(path, "xb")  # noqa: SIM115

    p = RecorderParams(retry_period_s=1.0, flush_period_s=0.2)
    w = LogWriter(tmp_path, "hexa1", "ground", p, opener=opener, on_status=lambda s, d: statuses.append((s, d)))
    events = list(_ticks(60, 1_797_000_000.0, 0.1, size=10))
    for t, k, pl in events:
        w.write(k, pl, t)  # never raises
        w.tick(t)
    w.close(events[-1][0] + 1)
    assert statuses and statuses[0][0] == "error" and "No space left" in statuses[0][1], statuses
    assert [s for s, _ in statuses] == ["error", "error", "ok"]
    assert w.stats["write_errors"] == 2 and w.stats["lost_write_error"] == 0
    good = [f for f in w.files if f.exists() and f.stat().st_size > 0]
    assert len(good) == 1
    log = read_log(good[0])
    assert log.walk.has_footer
    assert [m.data for m in log.messages] == [pl for _, _, pl in events]  # the backlog went into the new file


class _FillingFile(io.FileIO):
    """A real file whose disk 'fills up' after ``limit`` bytes: ENOSPC like the kernel's."""

    def __init__(self, path, limit: int):
        super().__init__(path, "xb")
        self.limit = limit

    def write(self, b):
        if self.tell() + len(b) > self.limit:
            import errno
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return super().write(b)


def test_disk_full_mid_file_counts_the_lost_chunk_and_continues(tmp_path):
    statuses: list[tuple[str, str]] = []
    opened = {"n": 0}

    def opener(path: Path):
        opened["n"] += 1
        return _FillingFile(path, 3000 if opened["n"] == 1 else 10**9)

    p = RecorderParams(retry_period_s=0.5, flush_period_s=0.2)
    w = LogWriter(tmp_path, "hexa1", "ground", p, opener=opener, on_status=lambda s, d: statuses.append((s, d)))
    events = list(_ticks(60, 1_797_000_000.0, 0.1, size=10))
    for t, k, pl in events:
        w.write(k, pl, t)
        w.tick(t)
    w.close(events[-1][0] + 1)
    assert statuses[0][0] == "error" and "No space left" in statuses[0][1] and statuses[-1] == ("ok", "")
    assert w.stats["lost_write_error"] > 0
    first, second = w.files
    n_first, _ = recover(first, tmp_path / "first.recovered.mcap")  # the full disk's file: what reached it
    assert n_first > 0
    log2 = read_log(second)
    assert log2.walk.has_footer
    assert n_first + len(log2.messages) + w.stats["lost_write_error"] == len(events)
    assert log2.messages[-1].data == events[-1][2]


def test_deleted_log_file_is_detected_and_a_new_one_started(tmp_path):
    out = tmp_path / "logs"
    statuses: list[tuple[str, str]] = []
    p = RecorderParams(retry_period_s=0.5, flush_period_s=0.2)
    w = LogWriter(out, "hexa1", "ground", p, on_status=lambda s, d: statuses.append((s, d)))
    events = list(_ticks(40, 1_797_000_000.0, 0.1, size=10))
    for i, (t, k, pl) in enumerate(events):
        if i == 15:
            shutil.rmtree(out)
        w.write(k, pl, t)
        w.tick(t)
    w.close(events[-1][0] + 1)
    assert statuses[0][0] == "error" and "deleted" in statuses[0][1]
    assert statuses[-1] == ("ok", "")
    files = sorted(out.glob("*.mcap"))
    assert len(files) == 1 and files[0] == w.files[-1]
    # what arrived after the deletion was detected (kept in memory while waiting to retry) is in the new file;
    # everything before is counted lost (detection at the next flush: <= 0.2 s = 2 messages late)
    got = [m.data for m in read_log(files[0]).messages]
    k = len(events) - len(got)
    assert 15 <= k <= 18 and got == [pl for _, _, pl in events[k:]]
    assert w.stats["lost_write_error"] == k


# ------------------------------------------------------------------------------------------ truncation

def test_recover_keeps_every_complete_message_of_a_truncated_file(tmp_path):
    t0 = 1_797_000_000.0
    events = synthetic_landing(t0)
    p = RecorderParams(flush_period_s=0.5, chunk_size_bytes=16384)
    full = write_log(events, tmp_path / "full", params=p).files[0]
    data = full.read_bytes()
    all_msgs = [(m.topic, m.data) for m in read_log(full, sort=False).messages]
    for cut in (len(data) // 3, len(data) // 2 + 17, len(data) - 500, 40):
        src = tmp_path / f"cut{cut}.mcap"
        src.write_bytes(data[:cut])
        dst = tmp_path / f"cut{cut}.recovered.mcap"
        n, res = recover(src, dst)
        assert not res.has_footer and res.reason
        with open(dst, "rb") as fh:
            r = mcap_reader.make_reader(fh)
            assert r.get_summary() is not None
            got = [(ch.topic, msg.data) for _, ch, msg in r.iter_messages(log_time_order=False)]
        assert len(got) == n
        assert got == all_msgs[:n]  # a prefix: nothing invented, nothing reordered
        # nothing complete was left behind: the next chunk must extend beyond the cut
        if cut > 1000:
            assert n > 0
            assert n >= len(all_msgs) * (cut / len(data)) - 150


# ------------------------------------------------------------------------------------------ process tests

def _recorder(procs, ep: str, out: Path, *extra: str):
    return procs.deckland("run", "recorder", "--connect", ep, "--output-dir", str(out), "--log-level", "warning",
                          *extra)


def _health_watch(zsession, scope: str = "ground"):
    from deckland.shared.codec import decode

    got: list[tuple[float, Health]] = []
    sub = zsession.declare_subscriber(keys.health(scope, "recorder"),
                                      lambda s: got.append((time.time(), decode(s.payload.to_bytes(), Health))))
    return got, sub


@pytest.mark.process
def test_sigkill_loses_less_than_a_second(procs, zenoh_router, zsession, tmp_path):
    out = tmp_path / "logs"
    health, sub = _health_watch(zsession)
    p = _recorder(procs, zenoh_router, out, "--param", "flush_period_s=0.5")
    wait_for(lambda: any(h.status == "ok" for _, h in health), 20, what="recorder health ok")
    pub = zsession.declare_publisher("deckland/test/counter")
    wait_for(lambda: pub.matching_status.matching, 10, what="the recorder's subscription to reach us")
    t_end = time.time() + 3.0
    i = 0
    while time.time() < t_end:
        pub.put(json.dumps({"stamp_s": time.time(), "i": i}).encode())
        i += 1
        time.sleep(0.01)
    kill_s = time.time()
    os.killpg(p.pid, signal.SIGKILL)
    p.wait(5)
    sub.undeclare()
    files = sorted(out.glob("*.mcap"))
    assert len(files) == 1
    assert not read_log(files[0]).walk.has_footer  # really cut: no summary, no footer
    dst = tmp_path / "recovered.mcap"
    r = subprocess.run([sys.executable, "-m", "deckland", "log", "recover", str(files[0]), "-o", str(dst)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    with open(dst, "rb") as fh:
        msgs = [(ch.topic, msg) for _, ch, msg in mcap_reader.make_reader(fh).iter_messages()]
    counter = [json.loads(m.data)["i"] for t, m in msgs if t == "deckland/test/counter"]
    assert counter == list(range(len(counter)))  # complete from the first one, no gap
    last_s = max(m.log_time for _, m in msgs) * 1e-9
    print(f"kill -9: last recorded message {kill_s - last_s:.3f} s before the kill")
    assert kill_s - last_s < 1.0, f"lost {kill_s - last_s:.2f} s"
    assert any(t == keys.health("ground", "recorder") for t, _ in msgs)  # it records itself too


@pytest.mark.process
def test_write_error_is_reported_on_health_and_the_recorder_keeps_running(procs, zenoh_router, zsession, tmp_path):
    out = tmp_path / "logs"
    health, sub = _health_watch(zsession)
    _recorder(procs, zenoh_router, out, "--param", "flush_period_s=0.2", "--param", "retry_period_s=0.5")
    wait_for(lambda: any(h.status == "ok" for _, h in health), 20, what="recorder health ok")
    pub = zsession.declare_publisher("deckland/test/counter")
    wait_for(lambda: pub.matching_status.matching, 10, what="the recorder's subscription to reach us")
    stop = threading.Event()

    def feed():
        i = 0
        while not stop.is_set():
            pub.put(json.dumps({"stamp_s": time.time(), "i": i}).encode())
            i += 1
            time.sleep(0.02)
    th = threading.Thread(target=feed)
    th.start()
    try:
        wait_for(lambda: list(out.glob("*.mcap")), 10, what="first log file")
        time.sleep(0.5)
        shutil.rmtree(out)
        out.write_text("not a directory")  # the recorder can neither write nor recreate its directory
        err = wait_for(lambda: next((h for _, h in health if h.status == "error"), None), 10,
                       what="Health status error")
        assert "write failed" in err.detail and str(out) in err.detail
        t_err = time.time()
        wait_for(lambda: sum(1 for t, h in health if t > t_err) >= 2, 10, what="heartbeats after the error")
        assert health[-1][1].status == "error" and health[-1][1].counters["write_errors"] >= 2  # retrying
        out.unlink()
        wait_for(lambda: health[-1][1].status == "ok", 10, what="recovery to ok")
        time.sleep(1.0)
    finally:
        stop.set()
        th.join()
    sub.undeclare()
    procs.stop_all()
    files = sorted(out.glob("*.mcap"))
    assert len(files) == 1
    log = read_log(files[0])
    assert log.walk.has_footer  # closed cleanly on SIGINT
    assert sum(1 for m in log.messages if m.topic == "deckland/test/counter") > 30


# ------------------------------------------------------------------------------------------ a really full disk

#: every counter of a message received but not in the files (the recorder's ``lost`` is their sum)
LOSS_COUNTERS = ("dropped_queue_full", "dropped_backlog_full", "lost_write_error", "lost_at_stop")


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MB tmpfs (needs root); unmounted at teardown."""
    d = tmp_path / "disk"
    d.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(d)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {r.stderr.strip()}")
    try:
        yield d
    finally:
        if subprocess.run(["umount", str(d)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(d)], capture_output=True)


def _fill(path: Path) -> int:
    """Write a ballast file until the file system says ENOSPC; returns its size."""
    block = b"\xa5" * 65536
    n = 0
    with open(path, "wb", buffering=0) as fh:
        while True:
            try:
                w = fh.write(block)
            except OSError as exc:
                assert exc.errno == 28, exc  # ENOSPC
                return n
            n += w or 0


@pytest.mark.process
def test_full_tmpfs_loses_only_counted_messages_and_recovers(procs, zenoh_router, zsession, small_disk):
    """The recorder as a process over a real router, writing into a 2 MB tmpfs that a ballast file fills, then
    frees: no empty files, status back to ok, and messages read back + counted losses == messages sent."""
    out = small_disk / "logs"
    health, sub = _health_watch(zsession)
    _recorder(procs, zenoh_router, out, "--param", "key_filter=deckland/test/**", "--param", "flush_period_s=0.2",
              "--param", "retry_period_s=0.3", "--param", "backlog_max_mb=0.05",
              "--param", "min_free_space_mb=0.1")
    wait_for(lambda: any(h.status == "ok" for _, h in health), 20, what="recorder health ok")
    pub = zsession.declare_publisher("deckland/test/counter")
    wait_for(lambda: pub.matching_status.matching, 10, what="the recorder's subscription to reach us")
    sent = 0

    def send_for(duration_s: float) -> None:
        nonlocal sent
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            pub.put(json.dumps({"stamp_s": time.time(), "i": sent, "pad": "x" * 250}).encode())
            sent += 1
            time.sleep(0.005)

    send_for(1.0)
    ballast = small_disk / "ballast"
    stop = threading.Event()
    filler = threading.Thread(target=lambda: _fill(ballast))
    filler.start()  # fills while we keep publishing
    while filler.is_alive():
        send_for(0.05)
    filler.join()
    t_full = time.time()
    send_for(1.0)
    wait_for(lambda: any(t > t_full and h.status == "error" for t, h in health), 10, what="Health status error")
    send_for(2.0)  # ~130 kB while the disk is full: more than the 50 kB backlog
    ballast.unlink()
    t_free = time.time()
    send_for(1.5)
    wait_for(lambda: any(t > t_free and h.status == "ok" for t, h in health), 10, what="recovery to ok")
    send_for(0.5)
    stop.set()

    def settled():
        c = health[-1][1].counters
        return c.get("rx") == sent and c.get("queued") == 0 and c.get("backlog_messages", 0) == 0
    wait_for(settled, 10, what="the recorder to receive everything and empty its backlog")
    c = dict(health[-1][1].counters)
    assert health[-1][1].status == "ok", health[-1][1]
    sub.undeclare()
    procs.stop_all()

    files = sorted(out.glob("*.mcap"))
    sizes = {f.name: f.stat().st_size for f in files}
    assert all(s > 0 for s in sizes.values()), sizes
    got: list[int] = []
    for f in files:
        msgs = read_log(f).messages
        assert msgs, f"{f.name}: no message in the file"
        got += [json.loads(m.data)["i"] for m in msgs]
    assert len(got) == len(set(got)), "a message was written twice"
    lost = sum(c.get(k, 0) for k in LOSS_COUNTERS)
    print(f"sent {sent}, read back {len(got)}, counted lost {lost} {({k: c.get(k, 0) for k in LOSS_COUNTERS})}, "
          f"files {sizes}")
    assert c["lost"] == lost
    assert len(got) + lost == sent
    assert c["dropped_backlog_full"] > 0  # the backlog bound was reached and counted
    assert len(files) >= 2  # a new file after the recovery


def test_failed_opens_leave_no_empty_files_and_the_backlog_is_bounded_in_bytes(tmp_path):
    """Files whose header cannot be written are removed; the in-memory backlog keeps at most backlog_max_mb, the
    oldest dropped and counted, and what is still waiting at close is counted too."""
    def opener(path: Path):
        return _FillingFile(path, 0)  # created, then ENOSPC on the first byte: a 0-byte file

    p = RecorderParams(retry_period_s=0.5, flush_period_s=0.2, backlog_max_mb=0.01, min_free_space_mb=0.0)
    w = LogWriter(tmp_path, "hexa1", "ground", p, opener=opener)
    events = list(_ticks(200, 1_797_000_000.0, 0.05, size=100))  # ~250 B each, 10 s: 20 retries
    for t, k, pl in events:
        w.write(k, pl, t)
        w.tick(t)
        assert w.stats["backlog_bytes"] <= 10_000
    assert w.stats["write_errors"] >= 19 and w.stats["files_removed_empty"] == w.stats["write_errors"]
    assert list(tmp_path.iterdir()) == [] and w.files == []
    waiting = w.stats["backlog_messages"]
    assert waiting > 0
    w.close(events[-1][0] + 1)  # the last attempt fails too
    assert w.stats["lost_at_stop"] == waiting and w.stats["backlog_messages"] == 0
    assert w.stats["dropped_backlog_full"] + w.stats["lost_at_stop"] == len(events) == w.lost
    assert list(tmp_path.iterdir()) == []


def test_low_free_space_closes_cleanly_waits_and_recovers_with_exact_counts(tmp_path):
    """The free-space reserve: below it the file is finished (footer), no file is created until twice the reserve
    is free, then the backlog goes into the new file; read back + counted losses == messages given."""
    free = {"b": 10**9}
    statuses: list[str] = []
    p = RecorderParams(retry_period_s=0.5, flush_period_s=0.2, backlog_max_mb=0.005, min_free_space_mb=1.0)
    w = LogWriter(tmp_path, "hexa1", "ground", p, free_space=lambda d: free["b"],
                  on_status=lambda s, d: statuses.append(s))
    events = list(_ticks(300, 1_797_000_000.0, 0.05, size=100))
    for i, (t, k, pl) in enumerate(events):
        if i == 50:
            free["b"] = 900_000  # below the 1 MB reserve
        if i == 150:
            free["b"] = 1_500_000  # above it, but not twice: still waiting
        if i == 200:
            free["b"] = 2_500_000
        w.write(k, pl, t)
        w.tick(t)
        if i == 199:
            assert len(w.files) == 1 and w.error and "disk full" in w.error
    w.close(events[-1][0] + 1)
    assert [s for i, s in enumerate(statuses) if i == 0 or statuses[i - 1] != s] == ["error", "ok"]
    assert len(w.files) == 2 and all(read_log(f).walk.has_footer for f in w.files)
    got = [m.data for f in w.files for m in read_log(f).messages]
    assert len(got) == len(set(got)) and len(got) + w.lost == len(events)
    assert w.stats["dropped_backlog_full"] > 0 and w.stats["lost_write_error"] == 0
    sent = [pl for _, _, pl in events]
    assert got == [pl for pl in sent if pl in set(got)]  # in order; what is lost is the oldest of the backlog
    counters = [m for m in read_log(w.files[-1]).metadata if m.name == "deckland_recorder_counters"]
    assert counters and int(counters[0].metadata["dropped_backlog_full"]) == w.stats["dropped_backlog_full"]


def test_enospc_mid_file_truncates_to_the_last_good_flush(tmp_path):
    """What a file holds after a write error is exactly what was recorded minus what was counted lost."""
    opened = {"n": 0}

    def opener(path: Path):
        opened["n"] += 1
        return _FillingFile(path, 20_000 if opened["n"] == 1 else 10**9)

    p = RecorderParams(retry_period_s=0.5, flush_period_s=0.3, chunk_size_bytes=2048, min_free_space_mb=0.0)
    w = LogWriter(tmp_path, "hexa1", "ground", p, opener=opener)
    events = list(_ticks(200, 1_797_000_000.0, 0.05, size=150))
    for t, k, pl in events:
        w.write(k, pl, t)
        w.tick(t)
    w.close(events[-1][0] + 1)
    first, second = w.files
    assert w.stats["lost_write_error"] > 0
    n_first = len(read_log(first).messages)  # the truncated file, read directly
    assert n_first > 0 and read_log(first).walk.dropped_chunks == 0
    assert n_first + len(read_log(second).messages) + w.lost == len(events)

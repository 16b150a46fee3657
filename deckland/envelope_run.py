"""Running a sweep's landings: the local process pool or a Dask cluster, the landings file that makes a sweep
resumable, and the scheduler (fixed seeds per cell, or sequential batches until each cell is decided).

Determinism: a landing is a pure function of its spec (profile, weather, seed), so where and in which order it flies
does not matter; the sequential rule looks at a cell only when a whole batch (seed indices 0..n-1) has finished, so
its decisions do not depend on the workers' scheduling either.
"""

from __future__ import annotations

import hashlib
import json
import logging
import multiprocessing as mp
import queue
import signal
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from deckland.envelope_stats import LandingResult, sequential_step

log = logging.getLogger("deckland.envelope")

#: a cell: (profile name, wind (or wind over deck for SHOL) m/s, sea state, relative wind deg or None)
CellKey = tuple[str, float, int, float | None]
LANDINGS_FILE = "landings.jsonl"


class SweepError(Exception):
    """A sweep that cannot run or resume as asked (exit 2)."""


def _init_worker() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C


# ---------------------------------------------------------------------------------------------------- runners
class LocalRunner:
    """Worker processes (fork on Linux). Finished landings arrive on ``done`` as (tag, result dict | exception)."""

    def __init__(self, workers: int) -> None:
        ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
        self.workers = workers
        self.done: queue.Queue = queue.Queue()
        self._pool = ctx.Pool(workers, initializer=_init_worker)

    def submit(self, fn: Callable[[dict], dict], spec: dict, tag: Any) -> None:
        self._pool.apply_async(fn, (spec,), callback=lambda r: self.done.put((tag, r)),
                               error_callback=lambda e: self.done.put((tag, e)))

    def close(self, *, cancel: bool) -> None:
        if cancel:
            self._pool.terminate()
        else:
            self._pool.close()
        self._pool.join()


class DaskRunner:
    """The same on a Dask distributed cluster (``--cluster tcp://scheduler:8786``)."""

    def __init__(self, address: str) -> None:
        try:
            from distributed import Client
        except ImportError as exc:
            raise SweepError(f"--cluster needs Dask distributed ({exc}): pip install -e '.[cluster]'") from exc
        try:
            self._client = Client(address, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"--cluster {address}: cannot reach the scheduler ({exc})") from exc
        self.workers = max(1, sum(self._client.nthreads().values()))
        self.done: queue.Queue = queue.Queue()
        self._futures: set = set()

    def submit(self, fn: Callable[[dict], dict], spec: dict, tag: Any) -> None:
        fut = self._client.submit(fn, spec, pure=False)
        self._futures.add(fut)

        def _done(f: Any, tag: Any = tag) -> None:
            self._futures.discard(f)
            if f.cancelled():
                return
            exc = f.exception()
            self.done.put((tag, exc if exc is not None else f.result()))

        fut.add_done_callback(_done)

    def close(self, *, cancel: bool) -> None:
        if cancel and self._futures:
            self._client.cancel(list(self._futures))
        self._client.close()


# ---------------------------------------------------------------------------------------------------- landings file
def fingerprint(settings: dict[str, Any]) -> str:
    """What every landing of a sweep depends on besides its weather and seed (profiles, deck radius, timeout...)."""
    return hashlib.sha256(json.dumps(settings, sort_keys=True, default=str).encode()).hexdigest()[:16]


class LandingStore:
    """``landings.jsonl`` in ``--out``: a header line with the settings' fingerprint, then one line per finished
    landing (its cell, seed index and result), flushed as it completes. ``resume`` reads it back (a torn last line,
    from a kill mid-write, is dropped); otherwise the file is started anew."""

    def __init__(self, out: Path, settings: dict[str, Any], *, resume: bool) -> None:
        out.mkdir(parents=True, exist_ok=True)
        self.path = out / LANDINGS_FILE
        fp = fingerprint(settings)
        self.results: dict[tuple[CellKey, int], LandingResult] = {}
        if resume and self.path.is_file():
            self._read(fp)
            self._fh = self.path.open("a")
            log.info("resuming: %d finished landings in %s", len(self.results), self.path)
        else:
            if resume:
                log.info("--resume: no %s yet, starting the sweep", self.path)
            elif self.path.is_file():
                log.warning("%s is started anew (--resume continues an earlier sweep instead)", self.path)
            self._fh = self.path.open("w")
            self._write({"header": {"fingerprint": fp, "settings": settings}})

    def _read(self, fp: str) -> None:
        lines = self.path.read_text().splitlines()
        try:
            header = json.loads(lines[0])["header"] if lines else None
        except (json.JSONDecodeError, KeyError, TypeError):
            header = None
        if header is None:
            raise SweepError(f"{self.path}: no header line; not a deckland landings file")
        if header.get("fingerprint") != fp:
            raise SweepError(f"{self.path} was flown with other settings (profile, deck radius, timeout or SHOL "
                             "scenario); resume with the same options, or use another --out")
        good = 0
        for i, line in enumerate(lines[1:], start=2):
            try:
                rec = json.loads(line)
                cell = tuple(rec["cell"])
                key = ((str(cell[0]), float(cell[1]), int(cell[2]), None if cell[3] is None else float(cell[3])),
                       int(rec["k"]))
                self.results[key] = LandingResult(**rec["result"])
                good += 1
            except (json.JSONDecodeError, KeyError, TypeError, IndexError, ValueError) as exc:
                if i == len(lines):
                    log.warning("%s: dropping a torn last line (%s)", self.path, exc)
                    # rewrite without it so the appended lines start on a fresh line
                    self.path.write_text("\n".join(lines[:-1]) + "\n")
                else:
                    raise SweepError(f"{self.path}:{i}: unreadable landing ({exc})") from exc
        log.debug("%d landings read", good)

    def _write(self, obj: dict) -> None:
        self._fh.write(json.dumps(obj) + "\n")
        self._fh.flush()

    def add(self, cell: CellKey, k: int, result: LandingResult) -> None:
        self.results[(cell, k)] = result
        self._write({"cell": list(cell), "k": k, "result": result.to_dict()})

    def close(self) -> None:
        self._fh.close()


# ---------------------------------------------------------------------------------------------------- scheduler
@dataclass
class CellPlan:
    key: CellKey
    spec: Callable[[int], dict]  # seed index -> task spec
    scheduled: int = 0  # landings 0..scheduled-1 are asked for
    decision: str | None = None  # sequential: pass / fail / undecided once decided
    submitted: set[int] = field(default_factory=set)


@dataclass
class SweepOutcome:
    results: dict[CellKey, list[LandingResult]]  # per cell, the landings that count (seed index order)
    decisions: dict[CellKey, str | None]
    new_landings: int
    new_sim_seconds: float
    interrupted: bool
    workers: int


def run_sweep(plans: list[CellPlan], runner: Any, store: LandingStore, *, seeds: int, sequential: bool,
              max_seeds: int, target: float, confidence: float, deck_radius_m: float, fn: Callable[[dict], dict],
              max_landings: int | None = None, progress: Any = None) -> SweepOutcome:
    """Fly every cell's landings (``seeds`` each; sequential: batches of ``seeds`` until decided or ``max_seeds``),
    skipping those already in ``store``. ``max_landings`` stops (as an interruption) after that many new ones."""
    by_key = {p.key: p for p in plans}
    new = 0
    new_sim = 0.0
    interrupted = False

    def ok(r: LandingResult) -> bool:
        return (r.outcome == "landed" and r.touchdown_error_m is not None
                and r.touchdown_error_m <= deck_radius_m)

    def advance(p: CellPlan) -> None:
        """Schedule the next batch while the scheduled ones are all done and the cell is open; submit the missing."""
        while True:
            if p.scheduled == 0:
                p.scheduled = seeds
            elif all((p.key, k) in store.results for k in range(p.scheduled)):
                if not sequential:
                    break
                k_ok = sum(ok(store.results[(p.key, k)]) for k in range(p.scheduled))
                d = sequential_step(k_ok, p.scheduled, target=target, confidence=confidence, max_n=max_seeds)
                if d is not None:
                    p.decision = d
                    break
                p.scheduled = min(max_seeds, p.scheduled + seeds)
            else:
                break
        for k in range(p.scheduled):
            if (p.key, k) not in store.results and k not in p.submitted:
                p.submitted.add(k)
                runner.submit(fn, p.spec(k), (p.key, k))
                if progress is not None:
                    progress.total += 1

    for p in plans:
        advance(p)
    outstanding = sum(len(p.submitted) for p in plans)
    try:
        while outstanding:
            try:
                tag, res = runner.done.get(timeout=0.2)
            except queue.Empty:
                continue
            outstanding -= 1
            if isinstance(res, BaseException):
                raise res
            cell, k = tag
            r = LandingResult(**res)
            store.add(cell, k, r)
            new += 1
            new_sim += r.sim_seconds
            if progress is not None:
                progress.update(1)
            if max_landings is not None and new >= max_landings:
                log.warning("--max-landings %d reached: stopping as if interrupted", max_landings)
                interrupted = True
                break
            p = by_key[cell]
            before = len(p.submitted)
            advance(p)
            outstanding += len(p.submitted) - before
        runner.close(cancel=interrupted)
    except KeyboardInterrupt:
        interrupted = True
        log.warning("interrupted: keeping the finished landings (%s) and cells", store.path)
        runner.close(cancel=True)
    except BaseException:
        runner.close(cancel=True)
        raise
    results: dict[CellKey, list[LandingResult]] = {}
    decisions: dict[CellKey, str | None] = {}
    for p in plans:
        n = p.scheduled
        rs = [store.results.get((p.key, k)) for k in range(n)]
        if n and all(r is not None for r in rs) and (not sequential or p.decision is not None):
            results[p.key] = [r for r in rs if r is not None]
            decisions[p.key] = p.decision
    return SweepOutcome(results=results, decisions=decisions, new_landings=new, new_sim_seconds=new_sim, interrupted=interrupted,
                        workers=runner.workers)

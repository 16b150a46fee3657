"""`deckland export FILE --format mat|csv [--out DIR]`: one table per topic, one column per field.

Columns: ``log_time_s`` (recorder receive time, UNIX s), ``publish_time_s`` (the message's stamp_s), then every
field. Nested objects are flattened with ``_`` (``counters_rx``); fixed-length numeric lists become columns
``name_0 .. name_k`` in CSV and an (n x k) matrix in .mat; lists of objects and variable-length lists are skipped
(named in the printout). Missing values: NaN for numbers, "" for text.

.mat (scipy.io.savemat, MATLAB 5 format): one struct per topic, like Neptus's exporter; the variable name is the
topic without ``deckland/`` with ``/`` -> ``_`` (``hexa1_fsm_state``); ``deckland_topics`` maps names to topics.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import sys
from pathlib import Path
from typing import Any

from .reader import LogError, LogMessage, read_logs


def var_name(topic: str, taken: set[str]) -> str:
    base = topic[len("deckland/"):] if topic.startswith("deckland/") else topic
    name = re.sub(r"[^0-9A-Za-z_]", "_", base).strip("_") or "topic"
    if not name[0].isalpha():
        name = "t_" + name
    name = name[:63]
    cand, i = name, 1
    while cand in taken:
        suffix = f"_{i}"
        cand = name[: 63 - len(suffix)] + suffix
        i += 1
    taken.add(cand)
    return cand


def _flatten(obj: dict, prefix: str, out: dict[str, Any], skipped: set[str]) -> None:
    for k, v in obj.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            _flatten(v, name + "_", out, skipped)
        elif isinstance(v, list):
            if all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
                out[name] = tuple(float(x) for x in v)
            else:
                skipped.add(name)
        else:
            out[name] = v


class Table:
    """Columns of one topic: {column: list of values (None = missing)}."""

    def __init__(self, topic: str, msgs: list[LogMessage]) -> None:
        import json

        self.topic = topic
        self.skipped: set[str] = set()
        rows: list[dict[str, Any]] = []
        for m in msgs:
            try:
                obj = json.loads(m.data)
            except ValueError:
                continue
            row: dict[str, Any] = {"log_time_s": m.log_time_ns * 1e-9, "publish_time_s": m.publish_time_ns * 1e-9}
            if isinstance(obj, dict):
                _flatten(obj, "", row, self.skipped)
            else:
                row["value"] = obj
            rows.append(row)
        cols: list[str] = []
        for r in rows:
            for k in r:
                if k not in cols:
                    cols.append(k)
        self.n = len(rows)
        self.columns: dict[str, list[Any]] = {c: [r.get(c) for r in rows] for c in cols}
        # variable-length numeric lists cannot be one matrix: skip them
        for c, vals in list(self.columns.items()):
            lens = {len(v) for v in vals if isinstance(v, tuple)}
            if lens and (len(lens) > 1 or any(v is not None and not isinstance(v, tuple) for v in vals)):
                self.skipped.add(c)
                del self.columns[c]

    @staticmethod
    def kind(vals: list[Any]) -> str:
        present = [v for v in vals if v is not None]
        if present and all(isinstance(v, tuple) for v in present):
            return "vector"
        if present and all(isinstance(v, bool) for v in present):
            return "bool"
        if present and all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
            return "number"
        return "text"


def _mat_struct(t: Table) -> dict[str, Any]:
    import numpy as np

    st: dict[str, Any] = {}
    for c, vals in t.columns.items():
        k = Table.kind(vals)
        field = re.sub(r"[^0-9A-Za-z_]", "_", c)[:63]
        if not field[0].isalpha():
            field = "f_" + field[:61]
        if k == "vector":
            width = len(next(v for v in vals if v is not None))
            st[field] = np.array([v if v is not None else (math.nan,) * width for v in vals], dtype=float)
        elif k in ("number", "bool"):
            st[field] = np.array([math.nan if v is None else float(v) for v in vals], dtype=float).reshape(-1, 1)
        else:
            arr = np.empty((len(vals), 1), dtype=object)
            for i, v in enumerate(vals):
                arr[i, 0] = "" if v is None else str(v)
            st[field] = arr
    return st


def export_mat(tables: list[Table], path: Path) -> None:
    import scipy.io

    taken: set[str] = {"deckland_topics"}
    data: dict[str, Any] = {}
    names: dict[str, str] = {}
    for t in tables:
        name = var_name(t.topic, taken)
        data[name] = _mat_struct(t)
        names[name] = t.topic
    data["deckland_topics"] = names
    scipy.io.savemat(path, data, long_field_names=True, do_compression=True, oned_as="column")


def export_csv(tables: list[Table], out: Path) -> list[Path]:
    taken: set[str] = set()
    paths = []
    for t in tables:
        p = out / f"{var_name(t.topic, taken)}.csv"
        header: list[str] = []
        for c, vals in t.columns.items():
            if Table.kind(vals) == "vector":
                width = len(next(v for v in vals if v is not None))
                header += [f"{c}_{i}" for i in range(width)]
            else:
                header.append(c)
        with p.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            cols = [(vals, Table.kind(vals)) for vals in t.columns.values()]
            widths = [len(next(x for x in vals if x is not None)) if k == "vector" else 0 for vals, k in cols]
            for i in range(t.n):
                row: list[Any] = []
                for (vals, k), width in zip(cols, widths, strict=True):
                    v = vals[i]
                    if k == "vector":
                        row += list(v) if v is not None else [""] * width
                    elif v is None:
                        row.append("")
                    elif isinstance(v, bool):
                        row.append(int(v))
                    elif isinstance(v, float):
                        row.append(repr(v))
                    else:
                        row.append(v)
                w.writerow(row)
        paths.append(p)
    return paths


def tables_of(path: Path | list[Path], topics: list[str] | None = None) -> list[Table]:
    log = read_logs(path if isinstance(path, list) else [path], topics)
    return [Table(topic, msgs) for topic, msgs in sorted(log.by_topic().items())]


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="deckland export", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("file", type=Path, nargs="+", help="MCAP log (several: a rotated chain, exported as one)")
    p.add_argument("--format", choices=["mat", "csv"], required=True)
    p.add_argument("--out", type=Path, default=None, help="output directory (default: beside FILE)")
    p.add_argument("--topics", action="append", default=None, metavar="KEYEXPR",
                   help="only these topics (zenoh key expressions), repeatable")
    args = p.parse_args(argv)
    missing = [f for f in args.file if not f.is_file()]
    if missing:
        print(f"deckland export: no such file: {missing[0]}", file=sys.stderr)
        return 2
    try:
        tables = tables_of(args.file, args.topics)
    except LogError as exc:
        print(f"deckland export: {exc}", file=sys.stderr)
        return 2
    first = args.file[0]
    out = args.out or first.parent
    out.mkdir(parents=True, exist_ok=True)
    if args.format == "mat":
        dest = out / (first.stem + ".mat")
        export_mat(tables, dest)
        print(f"wrote {dest}: {len(tables)} structs")
    else:
        paths = export_csv(tables, out)
        print(f"wrote {len(paths)} CSV files in {out}")
    for t in tables:
        skipped = f" (skipped: {', '.join(sorted(t.skipped))})" if t.skipped else ""
        print(f"  {t.topic}: {t.n} rows, {len(t.columns)} columns{skipped}")
    return 0

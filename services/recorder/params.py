"""Parameters of the recorder (one structure, editable live; a change takes effect at the next file)."""

from __future__ import annotations

from typing import Annotated

from deckland.shared.params import Bool, Float, Int, Params, Text


class RecorderParams(Params, kw_only=True):
    key_filter: Annotated[str, Text("Zenoh key expression the recorder subscribes to (read at start)")] = "deckland/**"
    max_file_size_mb: Annotated[float, Float("MB", 0.01, 100000.0,
                                             "Rotate to a new file when the current one reaches this size")] = 512.0
    max_file_duration_s: Annotated[float, Float("s", 1.0, 86400.0,
                                                "Rotate to a new file when the current one is this old")] = 3600.0
    flush_period_s: Annotated[float, Float("s", 0.05, 5.0,
                                           "Close the open chunk and write it to the file at least this often "
                                           "(bounds the data a kill -9 can lose)")] = 0.5
    fsync_period_s: Annotated[float, Float("s", 0.0, 60.0,
                                           "os.fsync the file at least this often (power loss); 0 = never")] = 1.0
    chunk_size_bytes: Annotated[int, Int("B", 1024, 64 * 1024 * 1024,
                                         "Close a chunk early when it holds this many bytes")] = 256 * 1024
    queue_max_messages: Annotated[int, Int("messages", 100, 10_000_000,
                                           "Messages buffered between zenoh and the writer thread; beyond: dropped, counted")] = 100_000
    backlog_max_mb: Annotated[float, Float("MB", 0.0, 10000.0,
                                           "Bytes of messages kept in memory while no file can be written, written first into the "
                                           "next file; beyond: the oldest are dropped, counted (dropped_backlog_full)")] = 16.0
    min_free_space_mb: Annotated[float, Float("MB", 0.0, 1e6,
                                              "Free-space reserve of the output file system: below it the current file is closed "
                                              "(cleanly) and messages wait in the backlog; a new file is opened only when twice "
                                              "this is free")] = 20.0
    retry_period_s: Annotated[float, Float("s", 0.1, 600.0,
                                           "After a write error, try a new file this often")] = 2.0
    validate: Annotated[bool, Bool("Check each payload against its topic's schema; invalid ones go to invalid/<key>")] = True

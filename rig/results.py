"""A run's directory: results appended as they are produced, so a crash loses nothing finished.

    DIR/run.json       what was run (plan, options, controllers, seed, station), for resume
    DIR/results.csv    one row per scored target, appended and flushed as each finishes
    DIR/summary.json   the scores per controller and the verdict
    DIR/report.md      the tables laid out like the paper's
    DIR/can-<controller>.asc, .log   the CAN traffic (ASC and candump), per controller and session
    DIR/run.rrd        the Rerun recording
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from pathlib import Path

import pandas as pd

COLUMNS = ("plan", "controller", "axis", "index", "case", "target_mm", "encoder_mm", "reference_mm",
           "error_um", "settle_time_s", "fine_tune_loops", "pass", "tick")


class ResultsFile:
    """results.csv, opened for appending; each row is flushed to the OS as it is written
    and fsynced at most every `sync_s` seconds (and on close)."""

    def __init__(self, path: Path, sync_s: float = 1.0):
        self.path = Path(path)
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._file = open(self.path, "a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=COLUMNS, extrasaction="ignore")
        if new:
            self._writer.writeheader()
            self._file.flush()
        self._sync_s = sync_s
        self._last_sync = time.monotonic()

    def append(self, row: dict) -> None:
        self._writer.writerow({k: _cell(row.get(k, "")) for k in COLUMNS})
        self._file.flush()
        if time.monotonic() - self._last_sync > self._sync_s:
            os.fsync(self._file.fileno())
            self._last_sync = time.monotonic()

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _cell(value):
    if isinstance(value, float):
        return repr(round(value, 6)) if math.isfinite(value) else "nan"
    return value


def read_results(directory: Path) -> pd.DataFrame:
    """All rows so far (an interrupted last line, if any, is dropped)."""
    path = Path(directory) / "results.csv"
    if not path.exists() or path.stat().st_size == 0:
        return pd.DataFrame(columns=COLUMNS)
    rows = pd.read_csv(path, on_bad_lines="skip", dtype={"case": "string"})
    rows = rows.dropna(subset=["error_um", "index"])
    rows["index"] = rows["index"].astype(int)
    rows["pass"] = rows["pass"].astype(str).str.lower().eq("true")
    return rows


def write_json(path: Path, data: dict) -> None:
    """Write atomically: a crash leaves the old file or the new one, never half of one."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_jsonable) + "\n")
    os.replace(tmp, path)


def read_json(path: Path) -> dict:
    return json.loads(Path(path).read_text())


def _jsonable(value):
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"not JSON serialisable: {value!r}")

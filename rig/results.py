"""A run's directory: results appended as they are produced, so a crash loses nothing finished.

    DIR/run.json       what was run (plan, options, controllers, seed, station), for resume
    DIR/results.csv    one row per scored target, appended and flushed as each finishes
    DIR/extras.json    per finished controller what its plan returned besides rows; _aborted if it stopped early
    DIR/summary.json   the scores per controller and the verdict
    DIR/report.md      the tables laid out like the paper's
    DIR/can-<controller>.asc, .log   the CAN traffic (ASC and candump), per controller and session
    DIR/run.rrd        the Rerun recording
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from pathlib import Path

import pandas as pd


class RunDirectoryError(ValueError):
    """A run folder (or one of its files) the rig cannot use or trust."""


COLUMNS = ("plan", "controller", "axis", "index", "case", "target_mm", "encoder_mm", "reference_mm",
           "error_um", "settle_time_s", "fine_tune_loops", "pass", "tick")


class ResultsFile:
    """results.csv, opened for appending; each row is flushed to the OS as it is written
    and fsynced at most every `sync_s` seconds (and on close)."""

    def __init__(self, path: Path, sync_s: float = 1.0):
        self.path = Path(path)
        new = not self.path.exists() or self.path.stat().st_size == 0
        if not new:
            _cut_torn_last_line(self.path)  # so the next row starts on a line of its own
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
    if hasattr(value, "item"):  # a numpy scalar: its Python value (repr would say np.float64(...))
        value = value.item()
    if isinstance(value, float):
        return repr(round(value, 6)) if math.isfinite(value) else "nan"
    return value


def _cut_torn_last_line(path: Path) -> None:
    with open(path, "rb+") as f:
        data = f.read()
        if not data.endswith(b"\n"):
            f.truncate(data.rfind(b"\n") + 1)


NUMBERS = ("index", "target_mm", "encoder_mm", "reference_mm", "error_um", "settle_time_s", "fine_tune_loops", "tick")


def read_results(directory: Path) -> pd.DataFrame:
    """All rows so far. A torn last line (a crash while writing it) is dropped; any other
    row that cannot be read makes the file untrustworthy: RunDirectoryError."""
    path = Path(directory) / "results.csv"
    if not path.exists() or path.stat().st_size == 0:
        return pd.DataFrame(columns=COLUMNS)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise RunDirectoryError(f"{path} cannot be read: {err}") from None
    text = text[: text.rfind("\n") + 1]
    if text.split("\n", 1)[0].strip() != ",".join(COLUMNS):
        raise RunDirectoryError(f"{path} is not a results file of the rig (its first line is not the header {','.join(COLUMNS[:4])},...)")
    try:
        rows = pd.read_csv(io.StringIO(text), dtype={c: "string" for c in ("plan", "controller", "axis", "case", "pass")})
        for column in NUMBERS:
            rows[column] = pd.to_numeric(rows[column], errors="raise")
    except (ValueError, pd.errors.ParserError) as err:
        raise RunDirectoryError(f"{path} holds a row that cannot be read: {str(err).splitlines()[0]}") from None
    if rows[["plan", "controller", "axis", "index"]].isna().any().any() or not rows["pass"].isin(["True", "False"]).all():
        raise RunDirectoryError(f"{path} holds a row with a missing plan, controller, axis, index or pass")
    rows = rows.dropna(subset=["error_um"])
    rows["index"] = rows["index"].astype(int)
    rows["pass"] = rows["pass"].eq("True")
    return rows


def write_json(path: Path, data: dict) -> None:
    """Write atomically: a crash leaves the old file or the new one, never half of one."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_jsonable) + "\n")
    os.replace(tmp, path)


def read_json(path: Path) -> dict:
    """A JSON object the rig wrote; RunDirectoryError if it is not one."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise RunDirectoryError(f"{path} cannot be read: {err}") from None
    if not isinstance(data, dict):
        raise RunDirectoryError(f"{path} does not hold a JSON object")
    return data


def _jsonable(value):
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"not JSON serialisable: {value!r}")

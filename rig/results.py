"""A run's directory: results appended as they are produced, so a crash loses nothing finished.

    DIR/run.json       what was run (plan, options, controllers, seed, station), for resume
    DIR/results.csv    one row per scored target, appended and flushed as each finishes (controllers
                       run side by side interleave theirs; the file is put in controller order at the end)
    DIR/extras.json    per finished controller what its plan returned besides rows; _aborted if it stopped early;
                       sealed (_run: run.json's digest, _digest: its own), so a copy or an edit is seen, with
                       each finished controller's row count and rows' digest (_rows, _rows_sha256)
    DIR/summary.json   the scores per controller and the verdict
    DIR/report.md      the tables laid out like the paper's
    DIR/can-<controller>.asc, .log   the CAN traffic (ASC and candump), per controller and session
    DIR/run.rrd        the Rerun recording
    DIR/run.sha256     the digest of what run.json said when the run began (so a later edit is seen)
    DIR/rig.lock       flock'ed by the rig working in DIR (run, resume, report); holds its pid; removed when it is done
    (and RUN_FILES below: every name the rig keeps there)
"""

from __future__ import annotations

import csv
import fcntl
import fnmatch
import hashlib
import io
import json
import math
import numbers
import os
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import RunDirectoryError, failed_write


COLUMNS = ("plan", "controller", "axis", "index", "case", "target_mm", "encoder_mm", "reference_mm",
           "error_um", "settle_time_s", "fine_tune_loops", "pass", "tick")


LOCK_NAME = "rig.lock"

# Every file the rig keeps in a run folder (fnmatch patterns of the path inside it): what nothing
# else the rig writes (a --junit file) may take. *.tmp: write_json's and put_in_controller_order's.
RUN_FILES = ("run.json", "run.sha256", "results.csv", "extras.json", "summary.json", "report.md", "report.html",
             "figures/*", LOCK_NAME, "plant-sim.log", "run.rrd", "run-*.rrd", "can-*.asc", "can-*.log",
             "telemetry-*.parquet", "telemetry-*.parquet/*", "*.tmp")


def run_file_of(path: Path, run_folders=()) -> Path | None:
    """The run folder (one of `run_folders`, or one holding a run.json) that keeps `path` (through
    links) as one of its RUN_FILES, or None."""
    where = Path(os.path.realpath(path))
    held = [folder for folder in list(where.parents)[:3] if (folder / "run.json").is_file()]  # DIR/, DIR/figures/, ...
    for folder in [Path(os.path.realpath(f)) for f in run_folders] + held:
        if where.is_relative_to(folder) and any(fnmatch.fnmatchcase(where.relative_to(folder).as_posix(), pattern)
                                                for pattern in RUN_FILES):
            return folder
    return None


class RunFolderLock:
    """DIR/rig.lock, flock'ed while one rig works in DIR: a second rig is refused at once
    (RunDirectoryError naming the holder's pid) instead of writing into the same files.
    The holder removes it when done, so a folder no rig works in has none."""

    def __init__(self, directory: Path):
        self.directory = Path(directory)
        self._file = None

    def __enter__(self):
        path = self.directory / LOCK_NAME
        while True:
            try:
                self._file = open(path, "a+")
            except OSError as err:
                if failed_write(err):
                    raise  # a full or read-only disk: the machine's (exit 3)
                raise RunDirectoryError(f"cannot lock the run folder {self.directory}: {err.strerror or err}") from None
            try:
                fcntl.flock(self._file, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                self._file.seek(0)
                pid = self._file.read().strip() or "unknown"
                self._file.close()
                raise RunDirectoryError(f"{self.directory} is in use by another rig (pid {pid})") from None
            if _same_file(self._file, path):
                break
            self._file.close()  # its holder removed it as we opened it: lock the one at the path now
        self._file.seek(0)
        self._file.truncate()
        self._file.write(f"{os.getpid()}\n")
        self._file.flush()
        return self

    def __exit__(self, *exc):
        try:
            (self.directory / LOCK_NAME).unlink()  # still held: a rig that opened it meanwhile sees it gone and retries
        except OSError:
            pass
        self._file.close()  # releases the lock


def _same_file(opened, path: Path) -> bool:
    try:
        return os.path.samestat(os.fstat(opened.fileno()), os.stat(path))
    except FileNotFoundError:
        return False


class ResultsFile:
    """results.csv, opened for appending; each row is flushed to the OS as it is written
    and fsynced at most every `sync_s` seconds (and on close). Rows may come from several
    threads (controllers run side by side): each is written whole."""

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
        self._lock = threading.Lock()

    def append(self, row: dict) -> None:
        cells = {k: _cell(row.get(k, "")) for k in COLUMNS}
        with self._lock:
            self._writer.writerow(cells)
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


def put_in_controller_order(path: Path, controllers: list[str]) -> None:
    """Controllers run side by side append their rows as each is measured, interleaved; once
    all have finished, results.csv is rewritten (atomically) with each controller's rows together
    in the run's controller order, each in the order measured: the bytes of a run of one
    controller after the other. A file in that order already is left as it is."""
    path = Path(path)
    if not path.exists():
        return
    with open(path, newline="") as f:  # records, not lines: a quoted cell may hold a line break
        header, *records = list(csv.reader(f)) or [[]]
    where = COLUMNS.index("controller")
    rank = {c: i for i, c in enumerate(controllers)}
    ordered = sorted(records, key=lambda record: rank.get(record[where] if len(record) > where else "", len(rank)))
    if ordered == records:  # (sorted is stable: each controller's rows stay in the order measured)
        return
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w", newline="") as f:
        csv.writer(f).writerows([header, *ordered])  # the writer ResultsFile wrote them with: the same bytes
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def rows_digests(directory: Path) -> dict[str, str]:
    """sha256 of each controller's rows of results.csv, as written, in the order measured (what
    extras.json seals when a controller finishes: rows copied in from another run are seen). A
    torn last line, another controller's still being written, is not read."""
    path = Path(directory) / "results.csv"
    try:
        text = path.read_text() if path.exists() else ""
    except (OSError, UnicodeDecodeError) as err:
        raise RunDirectoryError(f"{path} cannot be read: {err}") from None
    where = COLUMNS.index("controller")
    digests: dict[str, hashlib._Hash] = {}
    for record in list(csv.reader(io.StringIO(text[: text.rfind("\n") + 1])))[1:]:
        if len(record) > where:
            digests.setdefault(record[where], hashlib.sha256()).update((json.dumps(record) + "\n").encode())
    return {controller: digest.hexdigest() for controller, digest in digests.items()}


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
    _check_whole(path, rows)
    rows["index"] = rows["index"].astype(int)
    _check_rows(path, rows)
    rows["pass"] = rows["pass"].eq("True")
    return rows


# error_um is (reference_mm - target_mm) * 1000; each of the three is written rounded to 6 decimals,
# so they may disagree by 2 * 0.5e-6 mm (1e-3 um) plus 0.5e-6 um, and no more.
ROUNDING_UM = 1e-3 + 1e-6 + 1e-9


def _check_whole(path: Path, rows: pd.DataFrame) -> None:
    """Refuse what a resume could not use: an index or tick that is not a whole number >= 0, a
    fine-tuning count or settle time, where given, that is not a whole number / a number >= 0
    (row_problem keeps the rig from writing them)."""
    for column in ("index", "tick", "fine_tune_loops", "settle_time_s"):
        values = rows[column].to_numpy(dtype=float)
        given = ~np.isnan(values) | (column in ("index", "tick"))  # fine_tune_loops and settle_time_s may be empty
        bad = given & ~(np.isfinite(values) & (values >= 0) & ((values == np.round(values)) | (column == "settle_time_s")))
        if bad.any():
            i = int(bad.argmax())
            raise RunDirectoryError(f"{path} line {rows.index[i] + 2}: {column} {rows[column].iloc[i]} is not "
                                    f"{'a number' if column == 'settle_time_s' else 'a whole number'} >= 0")


def _check_rows(path: Path, rows: pd.DataFrame) -> None:
    """Refuse rows that the rig cannot have written: an error that its target and reference do not
    give (a hand edit), or a target scored twice."""
    line = rows.index + 2  # the header is line 1
    implied = (rows["reference_mm"] - rows["target_mm"]) * 1000
    wrong = ~((rows["error_um"] - implied).abs() <= ROUNDING_UM)
    if wrong.any():
        i = wrong.to_numpy().argmax()
        row = rows[wrong].iloc[0]
        raise RunDirectoryError(f"{path} line {line[i]}: error_um {row['error_um']} is not what its reference_mm and "
                                f"target_mm give ({implied[wrong].iloc[0]:.6f} um): the row was changed")
    twice = rows.duplicated(["controller", "axis", "index"])
    if twice.any():
        row = rows[twice].iloc[0]
        raise RunDirectoryError(f"{path} line {line[twice.to_numpy().argmax()]}: {row['controller']} {row['axis']} "
                                f"target {row['index']} is recorded twice")


REQUIRED = ("plan", "controller", "axis", "index", "target_mm", "reference_mm", "error_um", "pass", "tick")


def row_problem(row, plan: str, controller: str, axes, recorded: set) -> str | None:
    """Why read_results would refuse (or drop) this row of `plan` and `controller`, or None:
    checked before the row is written, so results.csv never holds one that strands the run.
    `recorded`: the (axis, index) pairs this controller has already."""
    if not isinstance(row, dict):
        return f"a {type(row).__name__}, not a dict"
    missing = [key for key in REQUIRED if key not in row]
    if missing:
        return f"it has no {', '.join(missing)}"
    if row["plan"] != plan or row["controller"] != controller:
        return f"plan {row['plan']!r} and controller {row['controller']!r}, not {plan} and {controller}"
    if row["axis"] not in axes:
        return f"axis {row['axis']!r} is not one of {', '.join(axes)}"
    for key in ("index", "tick"):
        if not isinstance(row[key], numbers.Integral) or isinstance(row[key], bool) or row[key] < 0:
            return f"{key} {row[key]!r} is not a whole number >= 0"
    for key in (k for k in NUMBERS if k in row and k not in ("index", "tick")):
        value = row[key]
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return f"{key} {value!r} is not a number"
        if key in ("target_mm", "reference_mm", "error_um", "settle_time_s") and not math.isfinite(value):
            return f"{key} is {value!r}"
    if row.get("settle_time_s", 0) < 0:
        return f"settle_time_s {row['settle_time_s']!r} is below 0"
    loops = row.get("fine_tune_loops", 0)
    if not isinstance(loops, numbers.Integral) or isinstance(loops, bool) or loops < 0:
        return f"fine_tune_loops {loops!r} is not a whole number >= 0"
    if not isinstance(row.get("case", ""), str):
        return f"case {row['case']!r} is not text"
    if not isinstance(row["pass"], (bool, np.bool_)):
        return f"pass {row['pass']!r} is not true or false"
    cells = {key: _cell(row[key]) for key in ("target_mm", "reference_mm", "error_um")}
    implied = (float(cells["reference_mm"]) - float(cells["target_mm"])) * 1000
    if not abs(float(cells["error_um"]) - implied) <= ROUNDING_UM:
        return f"error_um {row['error_um']!r} is not what its reference_mm and target_mm give ({implied:.6f} um)"
    if (row["axis"], int(row["index"])) in recorded:
        return f"{row['axis']} target {row['index']} is recorded already"
    return None


REPLAYED = ("case", "target_mm", "encoder_mm", "reference_mm", "error_um", "settle_time_s", "fine_tune_loops", "tick")


def replay_differs(row: dict, kept: dict) -> str | None:
    """What a replayed target's row (a resume drives the finished targets again on a deterministic
    simulated stage) shows differently from the row results.csv has for it, as written, or None."""
    for key in REPLAYED:
        new, old = _cell(row.get(key, "")), kept.get(key, "")
        if key == "case":
            new, old = str(new or ""), "" if pd.isna(old) else str(old)
        else:
            new, old = _cell(float(new)), _cell(float(old))
        if new != old:
            return f"{key} {new} where results.csv has {old}"
    return None


def json_problem(value) -> str | None:
    """Why `value` cannot be extras.json's entry for a controller (a dict, JSON as write_json writes it), or None."""
    if not isinstance(value, dict):
        return f"a {type(value).__name__}, not a dict"
    try:
        json.dumps(value, default=jsonable)
    except (TypeError, ValueError) as err:
        return str(err).splitlines()[0] if str(err) else type(err).__name__
    return None


def write_json(path: Path, data: dict) -> None:
    """Write atomically: a crash leaves the old file or the new one, never half of one."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=jsonable) + "\n")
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


def jsonable(value):
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"not JSON serialisable: {value!r}")

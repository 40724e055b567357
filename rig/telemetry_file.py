"""Every telemetry frame a run receives, saved as Parquet (`-o telemetry_file=1`).

One dataset per controller and session, `telemetry-<controller>.parquet` (a resumed run's
later sessions: `telemetry-<controller>-2.parquet`, ...), never overwritten: a folder of
complete Parquet files, `part-00000.parquet`, `part-00001.parquet`, ... of ROW_GROUP frames
each (the last shorter), written as the frames come (the layout Spark and pyarrow write; `pd.read_parquet(path)`
or `pyarrow.parquet.read_table(path)` reads it whole, in order). Each part is written under a
hidden name and renamed when complete, so a run that dies (killed, a full disk) keeps every
part written before, readable, and loses only the frames not yet a part's worth; readers skip
the hidden leftover. A run never holds more than one part in memory. Columns are the decoded
frame's (docs/telemetry.md): seq, tick, X.target, X.profile, X.reference (m), X.encoder
(counts), X.voltage (V), X.sigma (m), X.state, and the same for Y.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

ROW_GROUP = 100_000  # frames per part


class TelemetryFile:
    def __init__(self, path: Path, row_group: int = ROW_GROUP):
        self.path = Path(path)  # the dataset's folder, made with its first part
        self.row_group = row_group
        self.rows = 0  # frames written to complete parts so far
        self.parts = 0
        self._pending: list[dict] = []
        self._pending_rows = 0

    def write(self, columns: dict) -> None:
        """A batch of frames as {column: array}; written once a part's worth waits."""
        n = len(columns["tick"])
        if not n:
            return
        self._pending.append(columns)
        self._pending_rows += n
        if self._pending_rows >= self.row_group:
            table = self._take()
            while table.num_rows >= self.row_group:  # parts of exactly row_group frames: the same frames, the same parts
                self._write(table.slice(0, self.row_group))
                table = table.slice(self.row_group)
            if table.num_rows:
                self._pending, self._pending_rows = [{k: table.column(k).to_numpy() for k in table.column_names}], table.num_rows

    def flush(self) -> None:
        """Write what waits as one more part (close: the last, shorter one)."""
        if self._pending:
            self._write(self._take())

    def _take(self) -> pa.Table:
        table = pa.table({k: np.concatenate([c[k] for c in self._pending]) for k in self._pending[0]})
        self._pending, self._pending_rows = [], 0
        return table

    def _write(self, table: pa.Table) -> None:
        self.path.mkdir(exist_ok=True)
        name = f"part-{self.parts:05d}.parquet"
        unfinished = self.path / f".{name}.writing"  # hidden: readers skip it
        pq.write_table(table, unfinished, compression="zstd")
        os.replace(unfinished, self.path / name)
        self.parts += 1
        self.rows += table.num_rows

    def close(self) -> None:
        self.flush()

"""Every telemetry frame a run receives, saved as Parquet (`-o telemetry_file=1`).

One file per controller and session, `telemetry-<controller>.parquet` (a resumed run's
later sessions: `telemetry-<controller>-2.parquet`, ...), never overwritten. Frames are
appended in row groups of ROW_GROUP rows as they come, so a run never holds more than
one row group in memory; close() writes the last one and the footer. Columns are the
decoded frame's (docs/telemetry.md): seq, tick, X.target, X.profile, X.reference (m),
X.encoder (counts), X.voltage (V), X.sigma (m), X.state, and the same for Y.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

ROW_GROUP = 100_000


class TelemetryFile:
    def __init__(self, path: Path, row_group: int = ROW_GROUP):
        self.path = Path(path)
        self.row_group = row_group
        self.rows = 0  # frames written to the file so far
        self._writer: pq.ParquetWriter | None = None
        self._pending: list[dict] = []
        self._pending_rows = 0

    def write(self, columns: dict) -> None:
        """A batch of frames as {column: array}; written once a row group's worth waits."""
        n = len(columns["tick"])
        if not n:
            return
        self._pending.append(columns)
        self._pending_rows += n
        if self._pending_rows >= self.row_group:
            self.flush()

    def flush(self) -> None:
        """Write what waits as one row group."""
        if not self._pending:
            return
        table = pa.table({k: np.concatenate([c[k] for c in self._pending]) for k in self._pending[0]})
        self._pending, self._pending_rows = [], 0
        if self._writer is None:
            self._writer = pq.ParquetWriter(self.path, table.schema, compression="zstd")
        self._writer.write_table(table)
        self.rows += table.num_rows

    def close(self) -> None:
        self.flush()
        if self._writer is not None:
            self._writer.close()
            self._writer = None

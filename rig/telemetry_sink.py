"""The rig's end of a stage's telemetry: a sink on the telemetry history (drivers.telemetry)
that forwards every batch of frames to the run's recording (rig/recording.py) and, when
asked, to its Parquet file (rig/telemetry_file.py). The history is the one buffer the plans
read from; this holds only what waits to be sent.

    sink = RecordingSink(recording, "smc-ft", telemetry_file=file)
    reader.add_sink(sink)
    ...
    reader.close(); sink.close()     # sends what waits; raises what a send raised

The sends run on a thread of their own, in order, so the port is read on while the
recording writes (plant-sim takes a reader that took nothing for 1 s as gone), and in
batches of LOG_BATCH_ROWS frames (a send per port read would dominate).
"""

from __future__ import annotations

import threading
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from drivers.protocol import AXES

LOG_BATCH_ROWS = 20_000


class RecordingSink:
    def __init__(self, recording=None, controller: str = "", axes=AXES, telemetry_file=None):
        self.recording, self.controller, self.axes = recording, controller, axes
        self.telemetry_file = telemetry_file  # a TelemetryFile that every frame also goes to
        self._pending: list[np.ndarray] = []
        self._pending_rows = 0
        self._lock = threading.Lock()
        self._sends: list[Future] = []
        self._sender = ThreadPoolExecutor(max_workers=1, thread_name_prefix="telemetry sink")

    def __call__(self, frames: np.ndarray) -> None:
        """A batch of decoded frames, as the history took it (called in the reader's thread)."""
        if self.recording is None and self.telemetry_file is None:
            return
        with self._lock:
            self._pending.append(frames)
            self._pending_rows += len(frames)
            if self._pending_rows >= LOG_BATCH_ROWS:
                self._send_pending()

    def _send_pending(self) -> None:
        for done in [s for s in self._sends if s.done()]:
            self._sends.remove(done)
            done.result()  # a send that failed stops the telemetry, and with it the run
        if self._pending:
            batch, self._pending, self._pending_rows = self._pending, [], 0
            self._sends.append(self._sender.submit(self._send, batch))

    def _send(self, batch: list[np.ndarray]) -> None:
        frames = np.concatenate(batch)
        columns = {name: np.ascontiguousarray(frames[name]) for name in frames.dtype.names or ()}
        if self.telemetry_file is not None:
            self.telemetry_file.write(columns)
        if self.recording is not None:
            self.recording.log_frames(self.controller, columns, self.axes)

    def close(self) -> None:
        """Send what waits and wait for every send (after the history's source has stopped)."""
        with self._lock:
            self._send_pending()
        self._sender.shutdown(wait=True)
        if self.telemetry_file is not None:
            self.telemetry_file.flush()
        sends, self._sends = self._sends, []
        for send in sends:
            send.result()

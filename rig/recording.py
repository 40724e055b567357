"""The Rerun recording of one test-plan run.

Everything goes to ``<run directory>/run.rrd``; "spawn", "serve" and "connect" also
stream it live to a viewer. Entity paths (controller and axis as logged):

    telemetry/{controller}/{axis}/{position,target,profile}   mm
    telemetry/{controller}/{axis}/error                       um (profile - position)
    telemetry/{controller}/{axis}/voltage                     V
    targets/{controller}/{axis}/{error,target}                um, mm  (one row per target)
    histogram/{controller}/{axis}                             BarChart of per-target error
    summary                                                   markdown

Timelines: "stage_time" (duration since the stage clock's zero, ticks * 102 us) and,
for per-target rows, "target_index".
"""

from __future__ import annotations

import logging
import pathlib
import subprocess
import sys
from types import TracebackType

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

__all__ = ["MODES", "RunRecording", "view"]

log = logging.getLogger(__name__)

MODES = ("save", "spawn", "serve", "connect", "off")
AXES = ("X", "Y")
TICK = np.timedelta64(102_000, "ns")  # stage clock period Ts = 102 us, exact in ns
TARGET_FLUSH = 256  # per-target rows buffered before one send_columns
SPAWN_PORT = 9876
TELEMETRY_SIGNALS = ("position", "target", "profile", "error", "voltage")
SIGNAL_UNITS = {"position": "mm", "target": "mm", "profile": "mm", "error": "um", "voltage": "V"}


def _path(*parts: str) -> str:
    return "/".join(rr.escape_entity_path_part(part) for part in parts)


def _stage_time(ticks: np.ndarray) -> rr.TimeColumn:
    # Integer ns from integer ticks: no float rounding in the time column.
    return rr.TimeColumn("stage_time", duration=np.asarray(ticks, dtype=np.int64) * TICK)


def _blueprint(pairs: set[tuple[str, str]]) -> rrb.Blueprint:
    """Layout for the (controller, axis) pairs seen so far.

    View contents only accept a trailing ``/**`` wildcard, so "all controllers' X
    position" has to list each controller's entity explicitly.
    """

    def series(axis: str, signals: tuple[str, ...]) -> list[str]:
        return [_path("telemetry", c, a, s) for c, a in sorted(pairs) if a == axis for s in signals]

    def axis_tab(axis: str) -> rrb.Vertical:
        return rrb.Vertical(
            rrb.TimeSeriesView(
                name=f"{axis} position / target / profile (mm)",
                contents=series(axis, ("position", "target", "profile")),
            ),
            rrb.TimeSeriesView(name=f"{axis} error (um)", contents=series(axis, ("error",))),
            rrb.TimeSeriesView(name=f"{axis} control voltage (V)", contents=series(axis, ("voltage",))),
            name=axis,
        )

    targets = rrb.Vertical(
        rrb.TimeSeriesView(
            name="per-target error (um), timeline target_index",
            contents=[_path("targets", c, a, "error") for c, a in sorted(pairs)],
        ),
        rrb.Grid(
            *(
                rrb.BarChartView(origin=_path("histogram", c, a), name=f"{c} {a} error histogram (um)")
                for c, a in sorted(pairs)
            )
        ),
        name="targets",
    )
    return rrb.Blueprint(
        rrb.Tabs(
            *(axis_tab(axis) for axis in AXES),
            targets,
            rrb.TextDocumentView(origin="summary", name="summary"),
        ),
        rrb.TimePanel(timeline="stage_time"),
    )


class RunRecording:
    """One run's recording, on its own ``rr.RecordingStream`` (never the global one).

    All the logging methods are no-ops in mode "off" and after ``close()``.
    """

    def __init__(self, mode: str, directory: pathlib.Path, plan: str, url: str | None = None):
        if mode not in MODES:
            raise ValueError(f"recording mode must be one of {', '.join(MODES)}, not {mode!r}")
        self.path = pathlib.Path(directory) / "run.rrd"
        self.url: str | None = None  # where a viewer can see it live (spawn / serve / connect)
        self._rec: rr.RecordingStream | None = None
        self._pairs: set[tuple[str, str]] = set()
        self._targets: dict[tuple[str, str], list[tuple[int, int, float, float]]] = {}
        self._n_targets = 0
        if mode == "off":
            return

        self.path.parent.mkdir(parents=True, exist_ok=True)
        rec = rr.RecordingStream("stagerig", recording_id=self.path.parent.name)
        file_sink = rr.FileSink(self.path)
        if mode == "save":
            rec.set_sinks(file_sink)
        elif mode == "spawn":
            rec.spawn(port=SPAWN_PORT, connect=False)
            self.url = f"rerun+http://127.0.0.1:{SPAWN_PORT}/proxy"
            rec.set_sinks(rr.GrpcSink(self.url), file_sink)
        elif mode == "serve":
            # The server lives as long as this recording: close() shuts it down.
            server = rr.GrpcServerSink()
            self.url = server.uri
            rec.set_sinks(server, file_sink)
            log.info("serving the recording at %s", self.url)
        else:  # connect
            rec.set_sinks(rr.GrpcSink(url), file_sink)
            self.url = url or "rerun+http://127.0.0.1:9876/proxy"
        rec.send_recording_name(plan)
        self._rec = rec
        self._send_blueprint()

    def __enter__(self) -> RunRecording:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _send_blueprint(self) -> None:
        assert self._rec is not None
        self._rec.send_blueprint(_blueprint(self._pairs))

    def _see(self, controller: str, axis: str) -> None:
        """First data for a (controller, axis): name its series and add it to the layout."""
        if (controller, axis) in self._pairs:
            return
        assert self._rec is not None
        for signal in TELEMETRY_SIGNALS:
            self._rec.log(
                _path("telemetry", controller, axis, signal),
                rr.SeriesLines(names=f"{controller} {signal} ({SIGNAL_UNITS[signal]})"),
                static=True,
            )
        self._rec.log(
            _path("targets", controller, axis, "error"),
            rr.SeriesPoints(names=f"{controller} {axis} (um)", marker_sizes=3.0),
            static=True,
        )
        self._pairs.add((controller, axis))
        self._send_blueprint()

    def log_telemetry(
        self,
        axis: str,
        ticks: np.ndarray,
        *,
        position_m: np.ndarray,
        target_m: np.ndarray,
        profile_m: np.ndarray,
        voltage_v: np.ndarray,
        controller: str,
    ) -> None:
        """A batch of telemetry samples, one send_columns per signal (never one log per sample)."""
        if self._rec is None:
            return
        position = np.asarray(position_m, dtype=np.float64)
        profile = np.asarray(profile_m, dtype=np.float64)
        scaled = {
            "position": position * 1e3,
            "target": np.asarray(target_m, dtype=np.float64) * 1e3,
            "profile": profile * 1e3,
            "error": (profile - position) * 1e6,
            "voltage": np.asarray(voltage_v, dtype=np.float64),
        }
        shapes = {name: values.shape for name, values in scaled.items()} | {"ticks": np.shape(ticks)}
        if len(set(shapes.values())) != 1:
            raise ValueError(f"telemetry arrays must all have the same length: {shapes}")
        self._see(controller, axis)
        time = [_stage_time(ticks)]
        for signal, values in scaled.items():
            self._rec.send_columns(
                _path("telemetry", controller, axis, signal),
                indexes=time,
                columns=rr.Scalars.columns(scalars=values),
                strict=True,  # raise, not just warn, on anything rerun refuses
            )

    def log_target(self, *, controller: str, axis: str, index: int, target_m: float, error_um: float, tick: int) -> None:
        """One per-target result; buffered and sent in batches of TARGET_FLUSH."""
        if self._rec is None:
            return
        self._see(controller, axis)
        self._targets.setdefault((controller, axis), []).append((index, tick, target_m, error_um))
        self._n_targets += 1
        if self._n_targets >= TARGET_FLUSH:
            self._flush_targets()

    def _flush_targets(self) -> None:
        assert self._rec is not None
        for (controller, axis), rows in self._targets.items():
            index, tick, target_m, error_um = (np.array(column) for column in zip(*rows))
            times = [rr.TimeColumn("target_index", sequence=index), _stage_time(tick)]
            for name, values in (("error", error_um), ("target", target_m * 1e3)):
                self._rec.send_columns(
                    _path("targets", controller, axis, name),
                    indexes=times,
                    columns=rr.Scalars.columns(scalars=values.astype(np.float64)),
                    strict=True,
                )
        self._targets.clear()
        self._n_targets = 0

    def log_histogram(self, controller: str, axis: str, errors_um: np.ndarray, bin_um: float = 0.25) -> None:
        """Histogram of errors on fixed bins over -5..5 um, plus one bin each side for everything beyond."""
        if self._rec is None:
            return
        self._see(controller, axis)
        inner = np.linspace(-5.0, 5.0, round(10.0 / bin_um) + 1)
        edges = np.concatenate(([inner[0] - bin_um], inner, [inner[-1] + bin_um]))
        errors = np.asarray(errors_um, dtype=np.float64)
        errors = errors[np.isfinite(errors)]
        # Clipping into the outermost bins turns them into the under/overflow bins.
        counts, _ = np.histogram(np.clip(errors, edges[0], edges[-1]), bins=edges)
        self._rec.log(
            _path("histogram", controller, axis),
            rr.BarChart(counts, abscissa=(edges[:-1] + edges[1:]) / 2, widths=np.diff(edges)),
            static=True,  # a result of the run: visible whatever timeline the viewer shows
        )

    def log_summary(self, markdown: str) -> None:
        if self._rec is None:
            return
        self._rec.log("summary", rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN), static=True)

    def close(self) -> None:
        """Send what is buffered, then close every sink: run.rrd is then complete (footer written)."""
        if self._rec is None:
            return
        if self._targets:
            self._flush_targets()
        # disconnect() flushes every sink and finalizes the file; unlike flush() it does not
        # raise when a live viewer is unreachable, so the file is never lost to the viewer.
        self._rec.disconnect()
        self._rec = None


def view(directory: pathlib.Path) -> None:
    """Open ``directory/run.rrd`` in the Rerun viewer (blocks until the viewer is closed)."""
    path = pathlib.Path(directory) / "run.rrd"
    if not path.is_file():
        raise FileNotFoundError(f"no recording at {path} (was the run recorded with --record off?)")
    subprocess.run([sys.executable, "-m", "rerun", str(path)], check=True)

"""The Rerun recording of one test-plan run.

Everything goes to ``<run directory>/run.rrd``; "spawn", "serve" and "connect" also
stream it live to a viewer. One sign convention everywhere: an error is measured - target.
Entity paths (controller and axis as logged):

    telemetry/{controller}/{axis}/{position,encoder,target,profile}   mm (position: reference sensor)
    telemetry/{controller}/{axis}/error            um, position - target (what a target is scored by)
    telemetry/{controller}/{axis}/tracking_error   um, position - profile (how well the profile is followed)
    telemetry/{controller}/{axis}/{voltage,state}  V (the controller's output), AxisState number
    events/{controller}/{axis}                     TextLog: move start, done, fine-tuning shift, fault, push
    targets/{controller}/{axis}/{error,target}     um (reference - target), mm; one row per target
    tolerance/{stage_time,target_index}/{upper,lower}   the +-tolerance band (-o tolerance_um, 2 um), on each timeline
    histogram/{controller}/{axis}                  BarChart of per-target error
    summary                                        markdown

Every telemetry frame the rig gets is logged (all ticks of a landing, the overview elsewhere);
the stepwise signals (target, profile, encoder, state) only where a run of equal values
begins and ends, which draws the same steps with a fraction of the rows.

Timelines: "stage_time" (duration since the stage clock's zero, ticks * 102 us) and,
for per-target rows, "target_index". A resumed run writes a new run.rrd holding every
per-target row so far; the earlier session's file is kept as run-<n>.rrd (its own recording).
"""

from __future__ import annotations

import os
import pathlib
import re
import signal
import subprocess
import sys
import threading
from functools import wraps
from types import TracebackType

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.blueprint.archetypes import DataframeQuery

from drivers.protocol import COUNT_M, AxisState
from test_plans.scoring import TOLERANCE_UM  # the band when the run gives no tolerance

from .errors import RecordingFailed
from .rerun_address import SERVE_BIND, SERVE_PORT, serve_address, serve_url

__all__ = ["MODES", "NoDisplay", "RunRecording", "earlier_sessions", "has_display", "rerun_executable", "view"]

MODES = ("save", "spawn", "serve", "connect", "off")
AXES = ("X", "Y")
TICK = np.timedelta64(102_000, "ns")  # stage clock period Ts = 102 us, exact in ns
TARGET_FLUSH = 256  # per-target rows buffered before one send_columns
SPAWN_PORT = 9876
TELEMETRY_SIGNALS = {  # entity -> series name suffix
    "position": "position (mm)", "encoder": "encoder (mm)", "target": "target (mm)", "profile": "profile (mm)",
    "error": "error = position - target (um)", "tracking_error": "tracking error = position - profile (um)",
    "voltage": "drive voltage (V)", "state": "axis state",
}
STEPWISE = ("target", "profile", "encoder", "state")  # logged at the ends of each run of equal values
# X in blues, Y in oranges; one shade per controller in the order first seen.
AXIS_COLOURS = {"X": [(31, 119, 180), (23, 190, 207), (148, 103, 189)],
                "Y": [(255, 127, 14), (214, 39, 40), (188, 189, 34)]}
STATE_NAMES = "0 IDLE, 1 MOVING, 2 SETTLING, 3 MANUAL, 4 FAULT, 5 ESTOP, 6 OPEN_LOOP"
_EVENTS: dict[int, tuple[str, str]] = {  # state entered -> (text, level)
    AxisState.MOVING: ("move start", "INFO"), AxisState.IDLE: ("done", "INFO"),
    AxisState.SETTLING: ("profile ended: settling", "DEBUG"),
    AxisState.MANUAL: ("pushed by hand: drive off", "WARN"), AxisState.FAULT: ("FAULT: drive off", "ERROR"),
    AxisState.ESTOP: ("E-STOP", "ERROR"), AxisState.OPEN_LOOP: ("open-loop drive", "INFO"),
}


class NoDisplay(RuntimeError):
    """No display to open a native viewer on."""


def _first_line(err: BaseException) -> str:
    return (str(err).strip().splitlines() or [type(err).__name__])[0]


def _path(*parts: str) -> str:
    return "/".join(rr.escape_entity_path_part(part) for part in parts)


def _stage_time(ticks: np.ndarray) -> rr.TimeColumn:
    # Integer ns from integer ticks: no float rounding in the time column.
    return rr.TimeColumn("stage_time", duration=np.asarray(ticks, dtype=np.int64) * TICK)


def _run_ends(values: np.ndarray) -> np.ndarray:
    """Where a stepwise signal must be logged for the viewer to draw the same steps: the first
    and last sample of each run of equal values (and of the batch)."""
    keep = np.ones(len(values), dtype=bool)
    same = values[1:] == values[:-1]
    keep[1:-1] = ~(same[:-1] & same[1:])
    return keep


def rerun_executable() -> str:
    """The viewer of the environment rig runs from (a venv's bin/ need not be on PATH)."""
    beside = pathlib.Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    return str(beside) if beside.is_file() else "rerun"


def has_display() -> bool:
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def earlier_sessions(directory: pathlib.Path) -> list[pathlib.Path]:
    """The recordings of earlier sessions of a resumed run, oldest first."""
    def number(p: pathlib.Path) -> int:
        return int(p.stem.split("-")[-1])
    found = [p for p in pathlib.Path(directory).glob("run-*.rrd") if re.fullmatch(r"[0-9]+", p.stem.split("-")[-1])]
    return sorted(found, key=number)


def _blueprint(traced: list[tuple[str, str]], scored: list[tuple[str, str]],
               histograms: list[tuple[str, str]], tolerance_um: float = TOLERANCE_UM) -> rrb.Blueprint:
    """Layout for what was logged so far: a tab per axis that has telemetry, the targets
    tab once a target was scored (no empty views for a plan that moves one axis).

    View contents only accept a trailing ``/**`` wildcard, so "all controllers' X
    position" has to list each controller's entity explicitly.
    """
    def tolerance(timeline: str) -> list[str]:
        return [_path("tolerance", timeline, side) for side in ("upper", "lower")]

    um_range = rrb.ScalarAxis(range=(-3 * tolerance_um, 3 * tolerance_um))
    band = f"+-{tolerance_um:g} um band"

    def series(axis: str, *signals: str) -> list[str]:
        return [_path("telemetry", c, a, s) for c, a in traced if a == axis for s in signals]

    def axis_tab(axis: str) -> rrb.Vertical:
        return rrb.Vertical(
            rrb.TimeSeriesView(name=f"{axis} position, encoder, profile, target (mm)",
                               contents=series(axis, "position", "encoder", "profile", "target")),
            rrb.TimeSeriesView(name=f"{axis} error = position - target (um), {band}",
                               contents=series(axis, "error") + tolerance("stage_time"), axis_y=um_range),
            rrb.TimeSeriesView(name=f"{axis} tracking error = position - profile (um)",
                               contents=series(axis, "tracking_error")),
            rrb.TimeSeriesView(name=f"{axis} drive voltage (V)", contents=series(axis, "voltage")),
            rrb.TimeSeriesView(name=f"{axis} axis state ({STATE_NAMES})", contents=series(axis, "state")),
            rrb.TextLogView(name=f"{axis} events", contents=[_path("events", c, a) for c, a in traced if a == axis]),
            row_shares=[3, 3, 2, 2, 1, 2],
            name=axis,
        )

    tabs: list = [axis_tab(axis) for axis in AXES if any(a == axis for _, a in traced)]
    if scored:
        tabs.append(rrb.Vertical(
            rrb.TimeSeriesView(
                name=f"per-target error = reference - target (um), {band}; timeline target_index",
                contents=[_path("targets", c, a, "error") for c, a in scored] + tolerance("target_index"),
                axis_y=um_range,
            ),
            rrb.DataframeView(name="per-target rows (timeline target_index)", origin="targets",
                              query=DataframeQuery(timeline="target_index")),
            rrb.Grid(*(rrb.BarChartView(origin=_path("histogram", c, a), name=f"{c} {a} error histogram (um)")
                       for c, a in histograms)) if histograms else rrb.TextDocumentView(origin="summary"),
            name="targets",
        ))
    tabs.append(rrb.TextDocumentView(origin="summary", name="summary"))
    return rrb.Blueprint(rrb.Tabs(*tabs), rrb.TimePanel(timeline="stage_time"), collapse_panels=False)


def _one_at_a_time(method):
    """Telemetry is logged from the telemetry sink's thread, the rest from the run's: one
    call at a time keeps the series, tabs and blueprint consistent."""
    @wraps(method)
    def locked(self, *args, **kwargs):
        with self._lock:
            return method(self, *args, **kwargs)
    return locked


class RunRecording:
    """One run's recording, on its own ``rr.RecordingStream`` (never the global one).

    All the logging methods are no-ops in mode "off" and after ``close()``, and may be
    called from any thread. ``bind`` is where "serve" listens ("HOST" or "HOST:PORT";
    127.0.0.1 unless opened up). ``tolerance_um``: the band marked on the error plots
    (the run's -o tolerance_um).
    """

    def __init__(self, mode: str, directory: pathlib.Path, plan: str, url: str | None = None,
                 tolerance_um: float = TOLERANCE_UM):
        if mode not in MODES:
            raise ValueError(f"recording mode must be one of {', '.join(MODES)}, not {mode!r}")
        directory = pathlib.Path(directory)
        self.path = directory / "run.rrd"
        self.url: str | None = None  # where a viewer can see it live (spawn / serve / connect)
        self.tolerance_um = float(tolerance_um)
        self._rec: rr.RecordingStream | None = None
        self._lock = threading.RLock()
        self._traced: list[tuple[str, str]] = []  # (controller, axis) with telemetry, in order seen
        self._scored: list[tuple[str, str]] = []  # ... with per-target rows
        self._histograms: list[tuple[str, str]] = []
        self._controllers: list[str] = []
        self._targets: dict[tuple[str, str], list[tuple[int, int, float, float]]] = {}
        self._n_targets = 0
        self._targets_lock = threading.Lock()  # the buffer only (the sends hold self._lock)
        self._last: dict[tuple[str, str], tuple[int, float]] = {}  # last frame's (state, profile) per axis
        self._target_span: tuple[int, int] | None = None  # target_index range the tolerance band covers
        if mode == "off":
            return

        directory.mkdir(parents=True, exist_ok=True)
        session = 1 + len(earlier_sessions(directory))
        earlier = self.path.exists()  # a resumed run: the earlier session's recording is kept
        if earlier:
            session += 1
        recording_id = directory.name if session == 1 else f"{directory.name}-session{session}"
        rec = rr.RecordingStream("stagerig", recording_id=recording_id)
        live = self._live_sink(mode, url, rec)
        kept = directory / f"run-{session - 1}.rrd"
        if earlier:
            self.path.rename(kept)
        try:
            rec.set_sinks(*live, rr.FileSink(self.path))  # where a server starts listening
        except (RuntimeError, OSError, OverflowError, ValueError) as err:
            if earlier:  # the files as they were
                self.path.unlink(missing_ok=True)
                kept.rename(self.path)
            raise self._failed(mode, url, err) from None
        if mode == "serve":
            host, port = serve_address(url) if url else (SERVE_BIND, SERVE_PORT)
            print(f"Rerun: serving the recording on {host}:{port}; watch it live with "
                  f"`{rerun_executable()} --connect {self.url}`", file=sys.stderr, flush=True)
        rec.send_recording_name(plan if session == 1 else f"{plan} (session {session})")
        self._rec = rec
        self._send_blueprint()

    def _live_sink(self, mode: str, url: str | None, rec: rr.RecordingStream) -> list:
        """The sink that streams to a viewer (none for "save"); RecordingFailed, one line, if it cannot
        be made: exit 3 (the viewer or the machine), 2 for a viewer URL Rerun refuses."""
        try:
            if mode == "spawn":
                rr.spawn(port=SPAWN_PORT, connect=False, executable_path=rerun_executable(), recording=rec)
                self.url = serve_url("127.0.0.1", SPAWN_PORT)
                return [rr.GrpcSink(self.url)]
            if mode == "serve":
                # The server lives as long as this recording: close() shuts it down.
                host, port = serve_address(url) if url else (SERVE_BIND, SERVE_PORT)
                server = rr.GrpcServerSink(bind_ip=host, port=port)
                self.url = serve_url(host, port)  # (server.uri leaves an IPv6 host bare)
                return [server]
            if mode == "connect":
                self.url = url or serve_url("127.0.0.1", SERVE_PORT)
                return [rr.GrpcSink(self.url)]
        except (RuntimeError, OSError, OverflowError, ValueError) as err:
            raise self._failed(mode, url, err) from None
        return []

    @staticmethod
    def _failed(mode: str, url: str | None, err: BaseException) -> RecordingFailed:
        """One line: the user's (exit 2) for a viewer URL Rerun refuses, else the viewer's or the machine's."""
        if mode == "connect" and "invalid endpoint" in str(err).lower():
            return RecordingFailed(f"--rerun connect={url}: Rerun cannot use this URL: {_first_line(err)}", users=True)
        return RecordingFailed(f"the Rerun recording could not start (--rerun {mode}{'=' + url if url else ''}): "
                               f"{_first_line(err)}")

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
        self._rec.send_blueprint(_blueprint(self._traced, self._scored, self._histograms, self.tolerance_um))

    def _colour(self, controller: str, axis: str) -> tuple[int, int, int]:
        if controller not in self._controllers:
            self._controllers.append(controller)
        shades = AXIS_COLOURS.get(axis, AXIS_COLOURS["X"])
        return shades[self._controllers.index(controller) % len(shades)]

    def _see_telemetry(self, controller: str, axis: str) -> None:
        """First telemetry of a (controller, axis): name its series and add its tab."""
        if (controller, axis) in self._traced:
            return
        assert self._rec is not None
        for quantity, name in TELEMETRY_SIGNALS.items():
            colour = self._colour(controller, axis) if "error" in quantity else None
            self._rec.log(_path("telemetry", controller, axis, quantity),
                          rr.SeriesLines(names=f"{controller} {axis} {name}", colors=colour), static=True)
        self._band_style("stage_time")
        self._traced.append((controller, axis))
        self._send_blueprint()

    def _see_target(self, controller: str, axis: str) -> None:
        if (controller, axis) in self._scored:
            return
        assert self._rec is not None
        self._rec.log(_path("targets", controller, axis, "error"),
                      rr.SeriesPoints(names=f"{controller} {axis} error (um)", marker_sizes=3.0,
                                      colors=self._colour(controller, axis)),
                      static=True)
        self._band_style("target_index")
        self._scored.append((controller, axis))
        self._send_blueprint()

    def _band_style(self, timeline: str) -> None:
        """The grey +-tolerance lines' names and colour, beside the plots of `timeline`."""
        assert self._rec is not None
        for side in ("upper", "lower"):
            self._rec.log(_path("tolerance", timeline, side),
                          rr.SeriesLines(names=f"{'+' if side == 'upper' else '-'}{self.tolerance_um:g} um",
                                         colors=(120, 120, 120)),
                          static=True)

    def _band(self, timeline: rr.TimeColumn, n: int, where: str) -> None:
        """The +-tolerance band at these times (two points per call: the viewer draws the line between)."""
        assert self._rec is not None
        for side, value in (("upper", self.tolerance_um), ("lower", -self.tolerance_um)):
            self._rec.send_columns(_path("tolerance", where, side), indexes=[timeline],
                                   columns=rr.Scalars.columns(scalars=np.full(n, value)), strict=True)

    @_one_at_a_time
    def log_frames(self, controller: str, columns: dict, axes=AXES) -> None:
        """A batch of decoded telemetry frames ({"tick", "X.reference", ...}). An axis is
        logged from the first batch in which it is not idle (a plan may move one axis only)."""
        if self._rec is None:
            return
        for axis in axes:
            state = columns[f"{axis}.state"]
            if (controller, axis) not in self._traced and np.all(state == AxisState.IDLE):
                continue
            self.log_telemetry(axis, columns["tick"], position_m=columns[f"{axis}.reference"],
                               target_m=columns[f"{axis}.target"], profile_m=columns[f"{axis}.profile"],
                               voltage_v=columns[f"{axis}.voltage"], controller=controller,
                               encoder_m=columns[f"{axis}.encoder"] * COUNT_M, state=state)

    @_one_at_a_time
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
        encoder_m: np.ndarray | None = None,
        state: np.ndarray | None = None,
    ) -> None:
        """A batch of telemetry samples, one send_columns per signal (never one log per sample)."""
        if self._rec is None:
            return
        position = np.asarray(position_m, dtype=np.float64)
        profile = np.asarray(profile_m, dtype=np.float64)
        target = np.asarray(target_m, dtype=np.float64)
        scaled = {
            "position": position * 1e3,
            "target": target * 1e3,
            "profile": profile * 1e3,
            "error": (position - target) * 1e6,
            "tracking_error": (position - profile) * 1e6,
            "voltage": np.asarray(voltage_v, dtype=np.float64),
        }
        if encoder_m is not None:
            scaled["encoder"] = np.asarray(encoder_m, dtype=np.float64) * 1e3
        if state is not None:
            scaled["state"] = np.asarray(state, dtype=np.float64)
        shapes = {name: values.shape for name, values in scaled.items()} | {"ticks": np.shape(ticks)}
        if len(set(shapes.values())) != 1:
            raise ValueError(f"telemetry arrays must all have the same length: {shapes}")
        if len(ticks) == 0:
            return
        self._see_telemetry(controller, axis)
        ticks = np.asarray(ticks)
        every_tick = _stage_time(ticks)  # one time column for the signals logged at every frame
        for quantity, values in scaled.items():
            kept = _run_ends(values) if quantity in STEPWISE else None
            self._rec.send_columns(
                _path("telemetry", controller, axis, quantity),
                indexes=[every_tick if kept is None else _stage_time(ticks[kept])],
                columns=rr.Scalars.columns(scalars=values if kept is None else values[kept]),
                strict=True,  # raise, not just warn, on anything rerun refuses
            )
        self._band(_stage_time(np.asarray(ticks)[[0, -1]]), 2, "stage_time")
        if state is not None:
            self._log_events(controller, axis, np.asarray(ticks), np.asarray(state), profile, position, target)

    def _log_events(self, controller: str, axis: str, ticks: np.ndarray, state: np.ndarray,
                    profile: np.ndarray, position: np.ndarray, target: np.ndarray) -> None:
        """Events from the frames: a change of axis state, and a fine-tuning shift (the
        profile setpoint moving while the axis is settling). At full telemetry rate their
        times are exact; at a lower rate they are the first frame that shows them."""
        assert self._rec is not None
        key = (controller, axis)
        before_state, before_profile = self._last.get(key, (int(state[0]), float(profile[0])))
        prev_state = np.concatenate(([before_state], state[:-1]))
        prev_profile = np.concatenate(([before_profile], profile[:-1]))
        self._last[key] = (int(state[-1]), float(profile[-1]))
        changed = np.flatnonzero(state != prev_state)
        shifted = np.flatnonzero((state == AxisState.SETTLING) & (prev_state == AxisState.SETTLING)
                                 & (profile != prev_profile))
        rows = []
        for i in changed:
            text, level = _EVENTS.get(int(state[i]), (f"state {int(state[i])}", "INFO"))
            if state[i] == AxisState.MOVING:
                text += f" to {target[i] * 1e3:.4f} mm"
            elif state[i] == AxisState.IDLE and prev_state[i] == AxisState.MANUAL:
                text = "pushed: held where left"
            elif state[i] == AxisState.IDLE:
                text += f": error {(position[i] - target[i]) * 1e6:+.2f} um"
            rows.append((int(i), text, level))
        for i in shifted:
            rows.append((int(i), f"fine-tuning shift {(profile[i] - prev_profile[i]) * 1e6:+.2f} um "
                                 f"(error {(position[i] - target[i]) * 1e6:+.2f} um)", "INFO"))
        if not rows:
            return
        rows.sort()
        indices, texts, levels = zip(*rows)
        self._rec.send_columns(_path("events", controller, axis), indexes=[_stage_time(ticks[list(indices)])],
                               columns=rr.TextLog.columns(text=list(texts), level=list(levels)), strict=True)

    def log_target(self, *, controller: str, axis: str, index: int, target_m: float, error_um: float, tick: int) -> None:
        """One per-target result (error = reference - target); buffered and sent in batches of TARGET_FLUSH.
        Only the send waits for the recording's lock: the plan's thread does not wait behind a batch of
        telemetry the sink's thread is sending."""
        if self._rec is None:
            return
        if (controller, axis) not in self._scored:
            with self._lock:
                if self._rec is None:
                    return
                self._see_target(controller, axis)
        with self._targets_lock:
            self._targets.setdefault((controller, axis), []).append((index, tick, target_m, error_um))
            self._n_targets += 1
            full = self._n_targets >= TARGET_FLUSH
        if full:
            with self._lock:
                if self._rec is not None:
                    self._flush_targets()

    def _flush_targets(self) -> None:
        """Send the buffered per-target rows (under the recording's lock)."""
        assert self._rec is not None
        with self._targets_lock:
            targets, self._targets, self._n_targets = self._targets, {}, 0
        for (controller, axis), rows in targets.items():
            index, tick, target_m, error_um = (np.array(column) for column in zip(*rows))
            times = [rr.TimeColumn("target_index", sequence=index), _stage_time(tick)]
            for name, values in (("error", error_um), ("target", target_m * 1e3)):
                self._rec.send_columns(
                    _path("targets", controller, axis, name),
                    indexes=times,
                    columns=rr.Scalars.columns(scalars=values.astype(np.float64)),
                    strict=True,
                )
            low, high = int(index.min()), int(index.max())
            before = self._target_span
            span = (low, high) if before is None else (min(low, before[0]), max(high, before[1]))
            if span != before:
                self._target_span = span
                self._band(rr.TimeColumn("target_index", sequence=span), 2, "target_index")

    @_one_at_a_time
    def log_histogram(self, controller: str, axis: str, errors_um: np.ndarray, bin_um: float = 0.25) -> None:
        """Histogram of errors on fixed bins over -5..5 um, plus one bin each side for everything beyond."""
        if self._rec is None:
            return
        inner = np.linspace(-5.0, 5.0, round(10.0 / bin_um) + 1)
        edges = np.concatenate(([inner[0] - bin_um], inner, [inner[-1] + bin_um]))
        errors = np.asarray(errors_um, dtype=np.float64)
        errors = errors[np.isfinite(errors)]
        # Clipping into the outermost bins turns them into the under/overflow bins.
        counts, _ = np.histogram(np.clip(errors, edges[0], edges[-1]), bins=edges)
        self._rec.log(
            _path("histogram", controller, axis),
            rr.BarChart(counts, abscissa=(edges[:-1] + edges[1:]) / 2, widths=np.diff(edges),
                        color=self._colour(controller, axis)),
            static=True,  # a result of the run: visible whatever timeline the viewer shows
        )
        if (controller, axis) not in self._histograms:
            self._histograms.append((controller, axis))
            self._send_blueprint()

    @_one_at_a_time
    def log_summary(self, markdown: str) -> None:
        if self._rec is None:
            return
        self._rec.log("summary", rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN), static=True)

    @_one_at_a_time
    def close(self) -> None:
        """Send what is buffered, then close every sink: run.rrd is then complete (footer written)."""
        if self._rec is None:
            return
        self._flush_targets()
        # disconnect() flushes every sink and finalizes the file; unlike flush() it does not
        # raise when a live viewer is unreachable, so the file is never lost to the viewer.
        self._rec.disconnect()
        self._rec = None


WEB_PORT, WEB_GRPC_PORT = 9090, 9877


def view(directory: pathlib.Path, web: bool = False, bind: str = "127.0.0.1",
         web_port: int = WEB_PORT, grpc_port: int = WEB_GRPC_PORT) -> int:
    """Open ``directory/run.rrd`` (and an earlier session's run-<n>.rrd) in the Rerun viewer:
    the native one (needs a display), or with ``web`` Rerun's web viewer served on `bind`
    until Ctrl-C. Blocks; returns the viewer's exit code."""
    directory = pathlib.Path(directory)
    path = directory / "run.rrd"
    if not path.is_file():
        raise FileNotFoundError(f"no recording at {path} (was the run recorded with --rerun off?)")
    files = [str(p) for p in earlier_sessions(directory)] + [str(path)]
    if not web:
        if not has_display():
            raise NoDisplay("no display to open the Rerun viewer on (DISPLAY is not set); "
                            f"use `rig view {directory} --web` and open the printed URL in a browser")
        return _run_until_interrupted([rerun_executable(), *files])
    url = f"http://{bind}:{web_port}/?url=rerun%2Bhttp%3A%2F%2F{bind}%3A{grpc_port}%2Fproxy"
    print(f"Rerun web viewer of {path}: {url}\n(Ctrl-C to stop)", file=sys.stderr, flush=True)
    command = [rerun_executable(), "--serve-web", "--bind", bind, "--web-viewer-port", str(web_port),
               "--port", str(grpc_port), *files]
    return _run_until_interrupted(command)


def _run_until_interrupted(command: list[str]) -> int:
    """Run the viewer in a process group of its own and end the whole group on Ctrl-C: the
    `rerun` beside sys.executable is a Python wrapper whose binary would outlive it."""
    process = subprocess.Popen(command, start_new_session=True)
    try:
        return process.wait()
    except KeyboardInterrupt:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:  # a viewer that does not end on SIGTERM is ended all the same
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
        return 0

"""rig.recording: what lands in run.rrd, read back with the SDK's own reader (no viewer, no network)."""

from __future__ import annotations

import socket
from collections import defaultdict

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from drivers.protocol import AxisState
from rig import recording as recording_module
from rig.recording import NoDisplay, RunRecording, rerun_executable, view

TS_NS = 102_000


def read_rrd(path) -> dict[tuple[str, bool], pa.Table]:
    """The recording's chunks, concatenated per (entity path, static)."""
    tables = defaultdict(list)
    for chunk in RrdReader(path).store().stream():
        tables[chunk.entity_path, chunk.is_static].append(pa.table(chunk.to_record_batch()))
    return {key: pa.concat_tables(t, promote_options="default") for key, t in tables.items()}


def scalars(table: pa.Table) -> np.ndarray:
    return np.concatenate(table.column("Scalars:scalars").to_pylist())


def stage_time_ns(table: pa.Table) -> np.ndarray:
    return table.column("stage_time").cast(pa.int64()).to_numpy()


def last_blueprint(path) -> dict[str, list]:
    """The columns of the blueprint sent last (the viewer activates them in the order sent)."""
    reader = RrdReader(path)
    blueprints = []
    for entry in reader.blueprints():
        values = defaultdict(list)
        for chunk in reader.store(store=entry).stream():
            for name, column in chunk.to_record_batch().to_pydict().items():
                values[name] += column
        blueprints.append(values)
    return max(blueprints, key=lambda v: max(v["log_time"]))


def telemetry(n: int, start_tick: int = 0):
    ticks = np.arange(start_tick, start_tick + n)
    profile = np.linspace(0.0, 1e-3, n)
    return ticks, dict(
        position_m=profile - 0.5e-6,
        target_m=np.full(n, 1e-3),
        profile_m=profile,
        voltage_v=np.linspace(-12.0, 12.0, n),
    )


def test_save_writes_a_complete_readable_rrd(tmp_path):
    directory = tmp_path / "20250101-120000-fig11"
    ticks, signals = telemetry(1000, start_tick=7)
    errors = np.array([-9.0, -5.1, -4.9, -0.1, 0.0, 0.1, 2.0, 4.99, 5.0, 30.0])
    with RunRecording("save", directory, plan="fig11") as recording:
        recording.log_telemetry("X", ticks, **signals, controller="smc-ft")
        recording.log_telemetry("Y", ticks[:100], **{k: v[:100] for k, v in signals.items()}, controller="pid")
        for i in range(300):  # one flush at 256, the rest on close
            recording.log_target(controller="smc-ft", axis="X", index=i, target_m=i * 1e-4, error_um=0.01 * i, tick=1000 * i)
        recording.log_histogram("smc-ft", "X", errors)
        recording.log_summary("| controller | max error |\n|---|---|\n| smc-ft | 2.99 um |")

    reader = RrdReader(directory / "run.rrd")
    (store,) = reader.recordings()
    assert (store.application_id, store.recording_id) == ("stagerig", directory.name)
    data = read_rrd(directory / "run.rrd")

    for signal in ("position", "profile", "error", "tracking_error", "voltage"):
        table = data[f"/telemetry/smc-ft/X/{signal}", False]
        assert table.num_rows == 1000
        np.testing.assert_array_equal(stage_time_ns(table), ticks * TS_NS)
        assert data[f"/telemetry/pid/Y/{signal}", False].num_rows == 100
    # a stepwise signal: only the ends of its runs (here one run per batch)
    np.testing.assert_array_equal(stage_time_ns(data["/telemetry/smc-ft/X/target", False]), ticks[[0, -1]] * TS_NS)
    np.testing.assert_allclose(scalars(data["/telemetry/smc-ft/X/position", False]), signals["position_m"] * 1e3)
    np.testing.assert_allclose(scalars(data["/telemetry/smc-ft/X/target", False]), 1.0)
    # One convention: measured - target (here the position lags the profile by 0.5 um).
    np.testing.assert_allclose(scalars(data["/telemetry/smc-ft/X/error", False]),
                               (signals["position_m"] - 1e-3) * 1e6, atol=1e-6)
    np.testing.assert_allclose(scalars(data["/telemetry/smc-ft/X/tracking_error", False]), -0.5, rtol=1e-6)
    np.testing.assert_allclose(scalars(data["/telemetry/smc-ft/X/voltage", False]), signals["voltage_v"])
    names = data["/telemetry/smc-ft/X/position", True].column("SeriesLines:names").to_pylist()
    assert names == [["smc-ft X position (mm)"]]
    names = data["/telemetry/smc-ft/X/error", True].column("SeriesLines:names").to_pylist()
    assert names == [["smc-ft X error = position - target (um)"]]
    # The +-2 um band spans the telemetry logged.
    for side, value in (("upper", 2.0), ("lower", -2.0)):
        band = data[f"/tolerance/stage_time/{side}", False]
        np.testing.assert_allclose(scalars(band), value)
        assert stage_time_ns(band).min() == 7 * TS_NS and stage_time_ns(band).max() == 1006 * TS_NS

    targets = data["/targets/smc-ft/X/error", False].sort_by("target_index")
    assert targets.num_rows == 300
    np.testing.assert_array_equal(targets.column("target_index").to_numpy(), np.arange(300))
    np.testing.assert_array_equal(stage_time_ns(targets), np.arange(300) * 1000 * TS_NS)
    np.testing.assert_allclose(scalars(targets), 0.01 * np.arange(300))
    target_mm = scalars(data["/targets/smc-ft/X/target", False].sort_by("target_index"))
    np.testing.assert_allclose(target_mm, 0.1 * np.arange(300))

    histogram = data["/histogram/smc-ft/X", True]
    # One row holding one tensor: [{"shape": [n], "buffer": [...], ...}]
    (counts,) = histogram.column("BarChart:values").to_pylist()[0]
    (centers,) = histogram.column("BarChart:abscissa").to_pylist()[0]
    counts, centers = np.array(counts["buffer"]), np.array(centers["buffer"])
    assert len(counts) == len(centers) == 40 + 2  # 0.25 um bins over -5..5, one overflow bin each side
    assert counts.sum() == len(errors)
    assert (counts[0], counts[-1]) == (2, 2)  # below: -9, -5.1; above: 5.0 (inner bins are [-5, 5)), 30
    assert centers[0] == pytest.approx(-5.125) and centers[-1] == pytest.approx(5.125)

    summary = data["/summary", True]
    assert summary.column("TextDocument:media_type").to_pylist() == [["text/markdown"]]
    assert "| smc-ft | 2.99 um |" in summary.column("TextDocument:text").to_pylist()[0][0]


def test_blueprint_lays_out_every_controller_and_axis_seen(tmp_path):
    ticks, signals = telemetry(10)
    with RunRecording("save", tmp_path / "run", plan="p") as recording:
        recording.log_telemetry("X", ticks, **signals, controller="pid")
        recording.log_telemetry("Y", ticks, **signals, controller="smc")
        recording.log_target(controller="pid", axis="X", index=0, target_m=1e-3, error_um=0.5, tick=3)
        recording.log_target(controller="smc", axis="Y", index=0, target_m=1e-3, error_um=-0.5, tick=3)
        recording.log_histogram("pid", "X", np.zeros(3))
        recording.log_histogram("smc", "Y", np.zeros(3))

    reader = RrdReader(tmp_path / "run" / "run.rrd")
    # One blueprint per layout change; the viewer activates them in the order sent.
    blueprints = []
    for entry in reader.blueprints():
        assert entry.application_id == "stagerig"
        values = defaultdict(list)
        for chunk in reader.store(store=entry).stream():
            for name, column in chunk.to_record_batch().to_pydict().items():
                values[name] += column
        blueprints.append(values)
    assert len(blueprints) == 7  # on creation, then on each first telemetry, target and histogram
    values = max(blueprints, key=lambda v: max(v["log_time"]))
    queries = {q for rows in values["ViewContents:query"] for q in rows}
    assert {"telemetry/pid/X/position", "telemetry/pid/X/profile", "telemetry/smc/Y/voltage"} <= queries
    assert {"targets/pid/X/error", "targets/smc/Y/error"} <= queries
    assert values["TimePanelBlueprint:timeline"] == [["stage_time"]]
    kinds = [k for rows in values["ViewBlueprint:class_identifier"] for k in rows]
    assert kinds.count("TimeSeries") == 2 * 5 + 1  # five per axis tab, the per-target error
    assert kinds.count("TextLog") == 2  # the events of each axis
    assert kinds.count("Dataframe") == 1  # the per-target rows on the target_index timeline
    assert kinds.count("BarChart") == 2
    assert kinds.count("TextDocument") == 1
    assert ["target_index"] in values["DataframeQuery:timeline"]


def test_the_band_follows_the_runs_tolerance(tmp_path):
    ticks, signals = telemetry(10)
    with RunRecording("save", tmp_path / "run", plan="p", tolerance_um=0.5) as recording:
        recording.log_telemetry("X", ticks, **signals, controller="pid")
        recording.log_target(controller="pid", axis="X", index=0, target_m=1e-3, error_um=0.25, tick=3)
    data = read_rrd(tmp_path / "run" / "run.rrd")
    for timeline in ("stage_time", "target_index"):
        for side, value in (("upper", 0.5), ("lower", -0.5)):
            np.testing.assert_allclose(scalars(data[f"/tolerance/{timeline}/{side}", False]), value)
            names = data[f"/tolerance/{timeline}/{side}", True].column("SeriesLines:names").to_pylist()
            assert names == [[f"{value:+g} um"]]
    values = last_blueprint(tmp_path / "run" / "run.rrd")
    titles = [n for rows in values["ViewBlueprint:display_name"] if rows for n in rows]
    assert "X error = position - target (um), +-0.5 um band" in titles
    assert any(t.startswith("per-target error") and "+-0.5 um band" in t for t in titles)
    assert not any("2 um" in t for t in titles)
    assert [-1.5, 1.5] in [r for rows in values["ScalarAxis:range"] if rows for r in rows]  # 3x the band


def test_off_mode_writes_nothing(tmp_path):
    ticks, signals = telemetry(100)
    with RunRecording("off", tmp_path / "run", plan="p") as recording:
        recording.log_telemetry("X", ticks, **signals, controller="pid")
        recording.log_target(controller="pid", axis="X", index=0, target_m=1e-3, error_um=1.0, tick=5)
        recording.log_histogram("pid", "X", np.zeros(3))
        recording.log_summary("nothing")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(FileNotFoundError, match="run.rrd"):
        view(tmp_path / "run")


def test_two_recordings_in_one_process_stay_separate(tmp_path):
    ticks, signals = telemetry(50)
    first = RunRecording("save", tmp_path / "a", plan="p")
    second = RunRecording("save", tmp_path / "b", plan="p")
    first.log_telemetry("X", ticks, **signals, controller="pid")
    second.log_telemetry("Y", ticks[:20], **{k: v[:20] for k, v in signals.items()}, controller="smc")
    second.close()
    first.close()

    a, b = read_rrd(tmp_path / "a" / "run.rrd"), read_rrd(tmp_path / "b" / "run.rrd")
    signals = ("position", "target", "profile", "error", "tracking_error", "voltage", "encoder", "state")
    assert {path for path, _ in a if path.startswith("/telemetry")} == {f"/telemetry/pid/X/{s}" for s in signals}
    assert {path for path, _ in b if path.startswith("/telemetry")} == {f"/telemetry/smc/Y/{s}" for s in signals}
    assert b["/telemetry/smc/Y/position", False].num_rows == 20
    assert [r.recording_id for r in RrdReader(tmp_path / "b" / "run.rrd").recordings()] == ["b"]


def test_close_is_idempotent_and_later_calls_are_ignored(tmp_path):
    recording = RunRecording("save", tmp_path / "run", plan="p")
    recording.log_target(controller="pid", axis="X", index=0, target_m=1e-3, error_um=1.0, tick=5)
    recording.close()
    size = (tmp_path / "run" / "run.rrd").stat().st_size
    recording.close()
    recording.log_summary("too late")
    recording.close()
    assert (tmp_path / "run" / "run.rrd").stat().st_size == size
    data = read_rrd(tmp_path / "run" / "run.rrd")
    assert data["/targets/pid/X/error", False].num_rows == 1
    assert ("/summary", True) not in data


def test_a_large_batch_is_sent_whole(tmp_path):
    n = 100_000
    ticks, signals = telemetry(n, start_tick=2**31)  # past a 32-bit tick counter
    with RunRecording("save", tmp_path / "run", plan="p") as recording:
        recording.log_telemetry("X", ticks, **signals, controller="smc-ft")
    data = read_rrd(tmp_path / "run" / "run.rrd")
    for signal in ("position", "profile", "error", "voltage"):
        table = data[f"/telemetry/smc-ft/X/{signal}", False]
        assert table.num_rows == n
    assert data["/telemetry/smc-ft/X/target", False].num_rows == 2  # stepwise: one run
    times = np.sort(stage_time_ns(data["/telemetry/smc-ft/X/error", False]))
    assert times[0] == 2**31 * TS_NS and times[-1] == (2**31 + n - 1) * TS_NS


def test_mismatched_lengths_raise(tmp_path):
    ticks, signals = telemetry(10)
    signals["voltage_v"] = signals["voltage_v"][:9]
    with RunRecording("save", tmp_path / "run", plan="p") as recording:
        with pytest.raises(ValueError, match="same length"):
            recording.log_telemetry("X", ticks, **signals, controller="pid")
    # Nothing of the bad batch was sent.
    assert not any(path.startswith("/telemetry") for path, _ in read_rrd(tmp_path / "run" / "run.rrd"))


def test_unknown_mode_is_refused(tmp_path):
    with pytest.raises(ValueError, match="save, spawn, serve, connect, off"):
        RunRecording("record", tmp_path / "run", plan="p")
    assert list(tmp_path.iterdir()) == []


def frames(states: list[int], profile_um: list[float], start_tick: int = 100) -> dict:
    """Decoded telemetry frames (drivers.protocol.telemetry) for X moving through `states`; Y idle."""
    n = len(states)
    cols = {"tick": np.arange(start_tick, start_tick + n, dtype=np.uint64)}
    for axis, state, profile in (("X", states, profile_um), ("Y", [AxisState.IDLE] * n, [0.0] * n)):
        cols[f"{axis}.state"] = np.array(state, dtype=np.uint8)
        cols[f"{axis}.profile"] = np.array(profile) * 1e-6
        cols[f"{axis}.target"] = np.full(n, 10e-6 if axis == "X" else 0.0)
        cols[f"{axis}.reference"] = np.array(profile) * 1e-6 - 1e-6
        cols[f"{axis}.encoder"] = np.round(cols[f"{axis}.reference"] / 0.2e-6).astype(np.int64)
        cols[f"{axis}.voltage"] = np.zeros(n, dtype=np.float32)
    return cols


def events(data) -> list[tuple[int, str]]:
    table = data["/events/smc-ft/X", False]
    ticks = stage_time_ns(table) // TS_NS
    return sorted(zip(ticks.tolist(), [t[0] for t in table.column("TextLog:text").to_pylist()]))


def test_events_come_from_the_frames_across_batches(tmp_path):
    I_, M, S, P, F = AxisState.IDLE, AxisState.MOVING, AxisState.SETTLING, AxisState.MANUAL, AxisState.FAULT
    states = [I_, I_, M, M, S, S, S, S, I_, P, P, I_, F]
    profile = [0, 0, 5, 10, 10, 10, 12.5, 12.5, 12.5, 12.5, 12.5, 12.5, 12.5]  # a +2.5 um fine-tuning shift at 106
    cols = frames(states, profile)
    with RunRecording("save", tmp_path / "run", plan="p") as recording:
        for part in (slice(0, 5), slice(5, 7), slice(7, None)):  # a shift and a change at batch edges
            recording.log_frames("smc-ft", {k: v[part] for k, v in cols.items()})
    data = read_rrd(tmp_path / "run" / "run.rrd")
    assert events(data) == [
        (102, "move start to 0.0100 mm"),
        (104, "profile ended: settling"),
        (106, "fine-tuning shift +2.50 um (error +1.50 um)"),
        (108, "done: error +1.50 um"),
        (109, "pushed by hand: drive off"),
        (111, "pushed: held where left"),
        (112, "FAULT: drive off"),
    ]
    levels = [level[0] for level in data["/events/smc-ft/X", False].column("TextLog:level").to_pylist()]
    assert "ERROR" in levels and "WARN" in levels
    ticks = cols["tick"].astype(np.int64)
    np.testing.assert_array_equal(held(data["/telemetry/smc-ft/X/state", False], ticks), states)
    encoder = data["/telemetry/smc-ft/X/encoder", False]
    np.testing.assert_allclose(held(encoder, ticks), cols["X.encoder"] * 0.2e-3)  # counts of 0.2 um, in mm
    assert encoder.num_rows < len(ticks)  # 12.5 um from tick 106 on: the ends of that run only


def held(table, ticks: np.ndarray) -> np.ndarray:
    """A stepwise signal at every tick, each logged value held until the next: what the viewer draws."""
    table = table.sort_by("stage_time")
    logged = stage_time_ns(table) // TS_NS
    return scalars(table)[np.searchsorted(logged, ticks, side="right") - 1]


def test_an_axis_that_never_moves_gets_no_views(tmp_path):
    cols = frames([AxisState.IDLE, AxisState.MOVING, AxisState.IDLE], [0, 1, 2])
    with RunRecording("save", tmp_path / "run", plan="profile") as recording:
        recording.log_frames("smc-ft", cols)
    data = read_rrd(tmp_path / "run" / "run.rrd")
    assert not any(path.startswith(("/telemetry/smc-ft/Y", "/events/smc-ft/Y")) for path, _ in data)
    values = last_blueprint(tmp_path / "run" / "run.rrd")
    names = [n for key in ("ContainerBlueprint:display_name", "ViewBlueprint:display_name")
             for rows in values[key] if rows for n in rows]
    assert "X" in names and "Y" not in names and "targets" not in names  # no Y tab, no empty targets tab
    assert not any(n.startswith("Y ") for n in names)


def test_a_second_session_keeps_the_first_recording(tmp_path):
    directory = tmp_path / "run"
    for session in (1, 2, 3):
        with RunRecording("save", directory, plan="p") as recording:
            recording.log_target(controller="pid", axis="X", index=session, target_m=1e-3, error_um=1.0, tick=5)
    assert sorted(p.name for p in directory.iterdir()) == ["run-1.rrd", "run-2.rrd", "run.rrd"]
    for name, index, recording_id in (("run-1.rrd", 1, "run"), ("run-2.rrd", 2, "run-session2"),
                                      ("run.rrd", 3, "run-session3")):
        (store,) = RrdReader(directory / name).recordings()
        assert store.recording_id == recording_id
        targets = read_rrd(directory / name)["/targets/pid/X/error", False]
        assert targets.column("target_index").to_pylist() == [index]


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_serve_listens_on_localhost_unless_told(tmp_path, capsys):
    port = free_port()
    with RunRecording("serve", tmp_path / "run", plan="p", url=f"127.0.0.1:{port}") as recording:
        assert recording.url == f"rerun+http://127.0.0.1:{port}/proxy"
    assert recording.url in capsys.readouterr().err  # the URL is printed


def test_the_viewer_is_found_beside_the_python_that_runs_rig(monkeypatch, tmp_path):
    bin_dir = tmp_path / "venv" / "bin"
    bin_dir.mkdir(parents=True)
    (bin_dir / "rerun").write_text("#!/bin/sh\n")
    monkeypatch.setattr(recording_module.sys, "executable", str(bin_dir / "python"))
    assert rerun_executable() == str(bin_dir / "rerun")


def test_view_without_a_display_says_so(tmp_path, monkeypatch):
    with RunRecording("save", tmp_path / "run", plan="p"):
        pass
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(NoDisplay, match="--web"):
        view(tmp_path / "run")


def test_a_target_row_does_not_wait_behind_a_telemetry_send_and_every_row_lands(tmp_path, monkeypatch):
    import threading

    ticks, signals = telemetry(100)
    sending, release = threading.Event(), threading.Event()
    with RunRecording("save", tmp_path / "run", plan="p") as recording:
        recording.log_target(controller="pid", axis="X", index=0, target_m=0.0, error_um=0.0, tick=0)  # its series named
        real_log = recording.log_telemetry.__wrapped__

        def slow_log_telemetry(self, *args, **kwargs):  # a long telemetry batch, holding the recording
            sending.set()
            release.wait(10)
            return real_log(self, *args, **kwargs)

        monkeypatch.setattr(RunRecording, "log_telemetry", recording_module._one_at_a_time(slow_log_telemetry))
        sink = threading.Thread(target=recording.log_telemetry, args=("X",), daemon=True,
                                kwargs=dict(ticks=ticks, **signals, controller="pid"))
        sink.start()
        assert sending.wait(10)
        for i in range(1, recording_module.TARGET_FLUSH - 1):  # below a flush: none waits for the send
            recording.log_target(controller="pid", axis="X", index=i, target_m=i * 1e-4, error_um=0.5, tick=10 * i)
        assert sink.is_alive() and not release.is_set()  # they all went while the send still held the recording
        release.set()
        sink.join(10)
        for i in range(recording_module.TARGET_FLUSH - 1, 600):  # past flushes, from two threads at once
            other = threading.Thread(target=recording.log_target, kwargs=dict(
                controller="pid", axis="Y", index=i, target_m=0.0, error_um=-0.5, tick=10 * i))
            other.start()
            recording.log_target(controller="pid", axis="X", index=i, target_m=i * 1e-4, error_um=0.5, tick=10 * i)
            other.join()
    data = read_rrd(tmp_path / "run" / "run.rrd")
    x = data["/targets/pid/X/error", False]
    assert sorted(x.column("target_index").to_pylist()) == list(range(600))
    assert sorted(data["/targets/pid/Y/error", False].column("target_index").to_pylist()) == \
        list(range(recording_module.TARGET_FLUSH - 1, 600))
    assert data["/telemetry/pid/X/position", False].num_rows == 100

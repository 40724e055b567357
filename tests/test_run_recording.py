"""What a real run leaves for debugging: run.rrd read back with the SDK against results.csv,
full-rate landings, telemetry.parquet, the candump trace through `cantools decode`, the
traces and recording of a run whose stage died and was resumed, and `rig view`."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys

import can
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from drivers import protocol
from drivers.protocol import AxisState
from rig.testing import ENV, ROOT, recorded_plant_sim_pid, run_rig, start_rig, wait_for, wait_for_rows
from tests.test_recording import read_rrd, scalars, stage_time_ns

pytestmark = pytest.mark.e2e  # every test here starts a simulator process or runs the rig



@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "random"
    done = run_rig("run", "random", "-o", "count=8", "--controller", "pid,smc-ft", "-o", "landing_trace=4",
               "-o", "telemetry_file=1", "--out", str(out))
    assert done.returncode == 0, done.stderr
    return out, read_rrd(out / "run.rrd"), pd.read_csv(out / "results.csv")


def test_run_rrd_holds_every_row_of_results_csv(run):
    out, data, rows = run
    for (controller, axis), mine in rows.groupby(["controller", "axis"]):
        table = data[f"/targets/{controller}/{axis}/error", False].sort_by("target_index")
        assert table.num_rows == len(mine)
        mine = mine.sort_values("index")
        assert table.column("target_index").to_pylist() == mine["index"].tolist()
        np.testing.assert_allclose(scalars(table), mine["error_um"], atol=1e-5)  # reference - target
        np.testing.assert_array_equal(stage_time_ns(table), mine["tick"].to_numpy() * 102_000)
    # random moves X only: no Y telemetry, events or views
    assert not any("/Y" in path for path, _ in data if path.startswith(("/telemetry", "/events")))
    texts = [t[0] for t in data["/events/smc-ft/X", False].column("TextLog:text").to_pylist()]
    assert sum(t.startswith("move start") for t in texts) >= 1 and sum(t.startswith("done") for t in texts) >= 8


def test_every_fourth_landing_is_recorded_at_every_tick(run):
    """From the end of the profile to MOVE_DONE at every tick (the firmware times it), else 20 Hz."""
    out, data, rows = run
    recorded = np.sort(stage_time_ns(data["/telemetry/smc-ft/X/position", False]) // 102_000)
    frames = pq.read_table(out / "telemetry-smc-ft.parquet", columns=["seq", "tick", "X.state"])
    seq, ticks, state = (frames.column(name).to_numpy().astype(np.int64) for name in ("seq", "tick", "X.state"))
    assert np.all(np.diff(seq) == 1)  # no frame lost: the simulator waits for the reader
    mine = rows.query("controller == 'smc-ft'").sort_values("index")
    for index, done, settle_s in zip(mine["index"], mine["tick"], mine["settle_time_s"]):
        move = (ticks > done - round(settle_s / protocol.TICK_S)) & (ticks <= done)  # from the MOVE command to its done
        if index % 4 == 0:
            landing = move & (ticks >= ticks[move & (state == AxisState.SETTLING)][0])
            np.testing.assert_array_equal(ticks[landing], np.arange(ticks[landing][0], done + 1))
            assert landing.sum() > 50 and state[ticks == done] == AxisState.IDLE
            assert np.all(np.diff(ticks[move & ~landing]) > 1)  # the profile at the overview rate
            in_window = recorded[(recorded >= ticks[landing][0]) & (recorded <= done)]
            np.testing.assert_array_equal(in_window, ticks[landing])  # all of them in run.rrd
        else:
            assert np.all(np.diff(ticks[move]) >= 490) and move.sum() <= settle_s / protocol.TICK_S / 490 + 1


def test_landing_traces_change_no_result(run, tmp_path):
    """The overview frames the rig waits for and scores by come at the same ticks either way."""
    _, _, rows = run
    plain = tmp_path / "plain"
    done = run_rig("run", "random", "-o", "count=8", "--controller", "smc-ft", "-o", "landing_trace=0", "--out", str(plain))
    assert done.returncode in (0, 1), done.stderr
    pd.testing.assert_frame_equal(pd.read_csv(plain / "results.csv"),
                                  rows.query("controller == 'smc-ft'").reset_index(drop=True))


def test_the_recording_marks_the_runs_tolerance(tmp_path):
    out = tmp_path / "tight"
    done = run_rig("run", "random", "-o", "count=2", "--controller", "smc-ft", "-o", "tolerance_um=0.5", "--out", str(out))
    assert done.returncode in (0, 1), done.stderr
    data = read_rrd(out / "run.rrd")
    for timeline in ("stage_time", "target_index"):
        np.testing.assert_allclose(scalars(data[f"/tolerance/{timeline}/upper", False]), 0.5)
        np.testing.assert_allclose(scalars(data[f"/tolerance/{timeline}/lower", False]), -0.5)


def test_telemetry_parquet_holds_every_frame_received(run):
    out, data, _ = run
    for controller in ("pid", "smc-ft"):
        table = pq.read_table(out / f"telemetry-{controller}.parquet")  # a folder of parts
        assert {"seq", "tick", "X.reference", "X.encoder", "X.state", "Y.voltage"} <= set(table.column_names)
        ticks = table.column("tick").to_numpy()
        assert np.all(np.diff(ticks.astype(np.int64)) > 0)
        recorded = stage_time_ns(data[f"/telemetry/{controller}/X/position", False]) // 102_000
        assert set(recorded.tolist()) <= set(ticks.tolist())  # the recording's frames are among them
        assert np.sum(np.diff(ticks) == 1) > 100  # full-rate landings too
    counted = json.loads((out / "summary.json").read_text())["telemetry"]
    assert set(counted) == {"pid", "smc-ft"} and all(c["frames"] > 100 for c in counted.values())


def test_cantools_decode_reads_the_candump_trace(run):
    out, _, rows = run
    decoded = subprocess.run([sys.executable, "-m", "cantools", "decode", str(ROOT / "drivers/protocol/stage.dbc")],
                             stdin=(out / "can-smc-ft.log").open(), capture_output=True, text=True, check=True).stdout
    assert decoded.count("\nMOVE(") == decoded.count(" T ::\nMOVE(") >= 8  # sent by the rig
    assert "ACK(\n    command: MOVE," in decoded and "MOVE_DONE(" in decoded
    frames = list(can.LogReader(str(out / "can-smc-ft.log")))  # python-can reads it back too
    sent = [f for f in frames if f.arbitration_id == protocol.message("MOVE").frame_id]
    sent = [f for i, f in enumerate(sent) if i == 0 or f.data != sent[i - 1].data]  # a resend is the same frame
    moves = [protocol.decode(f, scaling=True)[1] for f in sent]
    targets = rows.query("controller == 'smc-ft'").sort_values("index")["target_mm"]
    assert [round(m["target"] * 1e3, 4) for m in moves] == [round(t, 4) for t in targets]


def test_a_resume_after_a_dead_stage_keeps_every_trace_and_records_every_row(tmp_path):
    out = tmp_path / "cut"
    proc = start_rig("run", "random", "-o", "count=24", "--controller", "smc-ft", "--seed", "3", "--out", str(out))
    wait_for_rows(proc, out, 8)
    os.kill(recorded_plant_sim_pid(out), signal.SIGKILL)  # the plant-sim this rig started
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 3 and "died" in err
    first = {name: (out / name).read_bytes() for name in ("can-smc-ft.asc", "can-smc-ft.log", "run.rrd")}
    kept = pd.read_csv(out / "results.csv")
    moves_before = [f for f in can.LogReader(str(out / "can-smc-ft.log"))
                    if f.arbitration_id == protocol.message("MOVE").frame_id]
    assert len(moves_before) > len(kept)  # the frames up to the stage's death, past the last scored target

    done = run_rig("resume", str(out))
    assert done.returncode == 0, done.stderr
    for name in ("can-smc-ft.asc", "can-smc-ft.log"):  # the first session's traces, untouched
        assert (out / name).read_bytes() == first[name]
    assert (out / "run-1.rrd").read_bytes() == first["run.rrd"]
    second = [f for f in can.LogReader(str(out / "can-smc-ft-2.log")) if f.arbitration_id == protocol.message("MOVE").frame_id]
    assert len(second) >= 24 - len(kept)
    rows = pd.read_csv(out / "results.csv")
    assert len(rows) == 24
    table = read_rrd(out / "run.rrd")["/targets/smc-ft/X/error", False].sort_by("target_index")
    assert table.column("target_index").to_pylist() == sorted(rows["index"].tolist())
    np.testing.assert_allclose(scalars(table), rows.sort_values("index")["error_um"], atol=1e-5)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_rig_view_without_a_display_says_so_in_one_line(run):
    out, _, _ = run
    env = {k: v for k, v in ENV.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    done = subprocess.run([sys.executable, "-m", "rig.cli", "view", str(out)], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "--web" in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_rig_view_web_serves_on_localhost_until_ctrl_c(run):
    import urllib.request

    out, _, _ = run
    port, grpc_port = _free_port(), _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "view", str(out), "--web", "--port", str(port),
                             "--grpc-port", str(grpc_port)], env=ENV, cwd=ROOT, text=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        line = proc.stderr.readline()
        assert f"http://127.0.0.1:{port}/?url=" in line
        def page_status() -> int | None:
            assert proc.poll() is None, "rig view ended"
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5) as page:
                    return page.status
            except OSError:
                return None

        assert wait_for(page_status, 60, "the viewer's page", poll_s=0.2) == 200
        listening = subprocess.run(["ss", "-ltnH"], capture_output=True, text=True).stdout
        for p in (port, grpc_port):
            assert f"127.0.0.1:{p} " in listening and f"0.0.0.0:{p} " not in listening and f"*:{p} " not in listening
    finally:
        proc.send_signal(signal.SIGINT)  # to rig alone, not its process group
        proc.wait(30)
    assert proc.returncode == 0
    listening = subprocess.run(["ss", "-ltnH"], capture_output=True, text=True).stdout
    assert f":{port} " not in listening and f":{grpc_port} " not in listening  # the viewer went with it

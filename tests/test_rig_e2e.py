"""The rig end to end: `rig` against a plant-sim process over slcan on a pty, through the
real drivers; interruption, a dead stage, resume; the plans' figures; the pytest plugin."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import can
import pandas as pd
import pytest

from drivers import protocol
from test_plans import find_plan
from rig.testing import recorded_plant_sim_pid, run_rig, same_results, start_rig, wait_for_rows

pytestmark = pytest.mark.e2e  # every test here starts a simulator process or runs the rig


@pytest.fixture(scope="module")
def random_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "random"
    done = run_rig("run", "random", "-o", "count=12", "--controller", "pid,smc-ft", "--out", str(out))
    return out, done


def test_rig_run_writes_every_file_of_the_run(random_run):
    out, done = random_run
    assert done.returncode == 0, done.stderr
    rows = pd.read_csv(out / "results.csv")
    assert len(rows) == 24 and set(rows["controller"]) == {"pid", "smc-ft"}
    assert list(rows.columns[:4]) == ["plan", "controller", "axis", "index"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["plan"] == "random" and summary["verdict"] in ("pass", "fail")
    assert summary["controllers"]["smc-ft"]["X"]["n"] == 12
    assert summary["controllers"]["smc-ft"]["X"]["failures"] == []
    assert summary["stage_time_s"] > 12 * 0.5 and summary["wall_time_s"] > 0
    assert "Table III" in (out / "report.md").read_text()
    assert (out / "run.rrd").stat().st_size > 1000


def test_the_can_trace_is_a_standard_log_of_the_real_traffic(random_run):
    out, _ = random_run
    frames = list(can.LogReader(str(out / "can-smc-ft.asc")))
    moves = [protocol.decode(f, scaling=True)[1] for f in frames if f.arbitration_id == protocol.message("MOVE").frame_id]
    targets = pd.read_csv(out / "results.csv").query("controller == 'smc-ft'")["target_mm"]
    assert [round(m["target"] * 1e3, 4) for m in moves] == [round(t, 4) for t in targets]
    assert any(f.arbitration_id == protocol.message("MOVE_DONE").frame_id for f in frames)


def test_report_rebuilds_the_same_summary(random_run):
    out, _ = random_run
    before = json.loads((out / "summary.json").read_text())
    done = run_rig("report", str(out))
    after = json.loads((out / "summary.json").read_text())
    assert done.returncode == 0 and "Table III" in done.stdout
    assert before["controllers"] == after["controllers"]


def test_run_refuses_an_existing_run_directory(random_run):
    out, _ = random_run
    done = run_rig("run", "random", "-o", "count=3", "--out", str(out))
    assert done.returncode == 2 and "rig resume" in done.stderr


def test_bad_usage_is_reported_clearly(tmp_path):
    done = run_rig("run", "random", "--controller", "lqr", "--out", str(tmp_path / "x"))
    assert done.returncode == 2 and "lqr" in done.stderr
    done = run_rig("run", "fig11", "-o", "count=3", "--out", str(tmp_path / "y"))
    assert done.returncode == 2 and "no option count" in done.stderr


def _start_and_wait_for_rows(out: Path, n: int, *args) -> subprocess.Popen:
    proc = start_rig("run", *args, "--out", str(out), "--rerun", "off")
    try:
        wait_for_rows(proc, out, n)
    except TimeoutError:
        proc.kill()
        raise
    return proc


COUNT = 100  # targets of the runs that are cut


def _whole_run_and_one_under_way(tmp_path: Path, seed: int, rows: int) -> tuple[Path, Path, subprocess.Popen]:
    """A random plan run whole, and the same plan started again and at least `rows` rows
    into its results: (the whole run's folder, the second's, the second's process)."""
    # long enough that the rest cannot finish before the test's signal lands, on a fast stage too
    plan = ("random", "-o", f"count={COUNT}", "--controller", "smc-ft", "--seed", str(seed))
    whole = tmp_path / "whole"
    assert run_rig("run", *plan, "--out", str(whole), "--rerun", "off").returncode == 0
    cut = tmp_path / "cut"
    return whole, cut, _start_and_wait_for_rows(cut, rows, *plan)


def test_ctrl_c_keeps_what_is_done_and_resume_finishes_like_an_uninterrupted_run(tmp_path):
    whole, cut, proc = _whole_run_and_one_under_way(tmp_path, seed=4, rows=8)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and "rig resume" in err
    kept = pd.read_csv(cut / "results.csv")
    assert 8 <= len(kept) < COUNT
    done = run_rig("resume", str(cut), "--rerun", "off")
    assert done.returncode == 0, done.stderr
    resumed = pd.read_csv(cut / "results.csv")
    assert resumed.iloc[: len(kept)].equals(kept)  # nothing finished was lost or rewritten
    same_results(resumed, pd.read_csv(whole / "results.csv"))


def test_a_dead_stage_stops_the_run_within_5s_and_resume_completes_it(tmp_path):
    whole, cut, proc = _whole_run_and_one_under_way(tmp_path, seed=5, rows=10)
    sim = recorded_plant_sim_pid(cut)  # the plant-sim of this run, none of another's
    assert sim is not None
    killed = time.monotonic()
    os.kill(sim, signal.SIGKILL)
    _, err = proc.communicate(timeout=30)
    assert time.monotonic() - killed < 5.0
    assert proc.returncode == 3 and "died" in err and "SIGKILL" in err
    kept = pd.read_csv(cut / "results.csv")
    assert len(kept) >= 10
    assert run_rig("resume", str(cut), "--rerun", "off").returncode == 0
    same_results(pd.read_csv(cut / "results.csv"), pd.read_csv(whole / "results.csv"))


def test_profile_plan_smc_follows_better_than_pid(tmp_path):
    out = tmp_path / "profile"
    done = run_rig("run", "profile", "--controller", "pid,smc-ft", "--out", str(out), "--rerun", "off")
    summary = json.loads((out / "summary.json").read_text())
    pid, smc = summary["controllers"]["pid"], summary["controllers"]["smc-ft"]
    assert pid["samples"] > 5000 and smc["samples"] > 5000  # traced at every sample of the move
    assert smc["peak_tracking_error_um"] < pid["peak_tracking_error_um"]
    assert summary["verdicts"] == {"pid": "fail", "smc-ft": "pass"} and done.returncode == 1


def test_impulse_plan_reproduces_fig9(tmp_path):
    out = tmp_path / "impulse"
    done = run_rig("run", "impulse", "-o", "places=9", "--out", str(out), "--rerun", "off")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frictionless_final_um"] == pytest.approx(152.0, abs=0.5)
    assert summary["friction_final_um"] == pytest.approx(6, abs=1.5)
    assert summary["friction_peak_um"] == pytest.approx(12, abs=2)
    assert done.returncode == 0, done.stderr


def test_an_impulse_record_too_short_for_the_stage_to_come_to_rest_is_refused_not_scored(tmp_path):
    out = tmp_path / "short"
    done = run_rig("run", "impulse", "-o", "places=1", "-o", "span_mm=0", "-o", "record_s=0.02", "--out", str(out),
                   "--rerun", "off")
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and "record_s" in lines[0] and "still moved" in lines[0], done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "aborted" and "record_s" in summary["aborted"] and "friction_final_um" not in summary


def test_tile_scan_case_one_smc_ft_is_a_third_faster_than_pid(tmp_path):
    out = tmp_path / "tiles"
    run_rig("run", "tile-scan", "-o", "cases=I", "--controller", "pid,smc-ft", "--out", str(out), "--rerun", "off")
    summary = json.loads((out / "summary.json").read_text())
    (case,) = summary["cases"]
    assert case["case"] == "I"
    assert case["time_s"]["smc-ft"] <= 0.67 * case["time_s"]["pid"]
    # every row's target is the one the plan sets there (a tile an axis moves to); one moved is another run's
    rows = pd.read_csv(out / "results.csv")
    expected = find_plan("tile-scan").target_of({"cases": "I"}, 0)
    for controller in ("pid", "smc-ft"):
        mine = rows[rows["controller"] == controller]
        assert {(a, int(i)): round(t, 6) for a, i, t in zip(mine["axis"], mine["index"], mine["target_mm"])} == \
            {key: round(t * 1e3, 6) for key, t in expected.items()}
    for controller in ("pid", "smc-ft"):  # a row per tile move, or the run is no pass
        (scored,) = [m for m in summary["measurements"][controller] if m["name"] == "tile moves scored"]
        assert scored["value"] == len(expected) and scored["passed"]
    rows.loc[5, ["target_mm", "encoder_mm", "reference_mm"]] += 1.0
    rows.to_csv(out / "results.csv", index=False)
    done = run_rig("report", str(out))
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and "the rows are another run's" in lines[0], done.stderr


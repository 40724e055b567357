"""Controllers side by side (rig run --jobs N, by default one per core): each on a plant-sim
of its own, and the run directory as one controller after the other leaves it: results.csv
byte for byte, a trace per controller, a kill of either stage or a Ctrl-C stopping both, and
`rig resume` finishing both."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from rig import runner
from rig.results import COLUMNS, ResultsFile, put_in_controller_order, read_results
from rig.simulator import ENDPOINTS_PREFIX
from rig.station import Station
from rig.testing import ENV, ROOT, run_rig, wait_for
from tests.test_cli_inputs import rig_in_process

PLAN = ("random", "-o", "count=16", "--controller", "pid,smc-ft", "--seed", "3", "--rerun", "off")
LONG = ("random", "-o", "count=300", "--controller", "pid,smc-ft", "--seed", "5", "--rerun", "off")  # cannot finish before a signal lands


def simulator_pids(run_dir: Path) -> list[int]:
    """The pids of the plant-sims the run started, in the order they reported (controller order)."""
    lines = (run_dir / "plant-sim.log").read_text().splitlines()
    return [json.loads(line[len(ENDPOINTS_PREFIX):])["pid"] for line in lines if line.startswith(ENDPOINTS_PREFIX)]


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def start(out: Path, *plan: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "rig.cli", "run", *plan, "--out", str(out)], env=ENV, cwd=ROOT,
                            text=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def both_under_way(proc: subprocess.Popen, out: Path, n: int) -> None:
    """Until each controller has written n rows (both stages are running)."""
    wait_for(lambda: proc.poll() is not None or min(_rows_per_controller(out, ("pid", "smc-ft"))) >= n, 120,
             f"{n} rows of each controller", poll_s=0.05)
    assert proc.poll() is None, proc.communicate()[1]


def _rows_per_controller(out: Path, controllers) -> list[int]:
    try:
        rows = read_results(out)
    except Exception:
        return [0]
    return [int((rows["controller"] == c).sum()) for c in controllers]


# ---- results.csv in controller order --------------------------------------------

def _row(controller: str, i: int) -> dict:
    return {"plan": "random", "controller": controller, "axis": "X", "index": i, "target_mm": float(i),
            "encoder_mm": float(i), "reference_mm": float(i), "error_um": 0.0, "settle_time_s": 0.1,
            "fine_tune_loops": 0, "pass": True, "tick": i}


def test_interleaved_rows_are_put_in_controller_order_byte_for_byte(tmp_path):
    one_after_the_other, side_by_side = tmp_path / "a.csv", tmp_path / "b.csv"
    with ResultsFile(one_after_the_other) as results:
        for controller in ("pid", "smc-ft"):
            for i in range(5):
                results.append(_row(controller, i))
    with ResultsFile(side_by_side) as results:
        for i in range(5):  # smc-ft a step ahead of pid
            results.append(_row("smc-ft", i))
            results.append(_row("pid", i))
    assert side_by_side.read_bytes() != one_after_the_other.read_bytes()
    put_in_controller_order(side_by_side, ["pid", "smc-ft"])
    assert side_by_side.read_bytes() == one_after_the_other.read_bytes()  # csv's \r\n line ends kept too


def test_a_file_in_order_already_is_not_rewritten(tmp_path):
    path = tmp_path / "results.csv"
    with ResultsFile(path) as results:
        results.append(_row("pid", 0))
        results.append(_row("smc-ft", 0))
    before = path.stat().st_ino
    put_in_controller_order(path, ["pid", "smc-ft"])
    assert path.stat().st_ino == before and path.read_text().startswith(",".join(COLUMNS))


def test_only_the_rigs_own_simulated_stages_run_side_by_side(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1})
    assert runner.side_by_side(Station(), 2) == 2
    assert runner.side_by_side(Station(), 3) == 2  # one per core
    assert runner.side_by_side(Station(), 3, jobs=3) == 3
    assert runner.side_by_side(Station(), 1) == 1
    assert runner.side_by_side(Station(), 2, jobs=1) == 1
    one_stage = Station(name="bench", simulated=False, can={"interface": "virtual", "channel": "x"})
    assert runner.side_by_side(one_stage, 2, jobs=2) == 1  # a station has one stage: one controller at a time


# ---- the rig ---------------------------------------------------------------------

@pytest.mark.e2e
def test_side_by_side_gives_the_bytes_of_one_after_the_other(tmp_path):
    sequential, parallel = tmp_path / "sequential", tmp_path / "parallel"
    done = run_rig("run", *PLAN, "--out", str(sequential), "--jobs", "1")
    assert done.returncode == 0, done.stderr
    done = run_rig("run", *PLAN, "--out", str(parallel), "--jobs", "2", "--rerun", "save")
    assert done.returncode == 0, done.stderr
    assert subprocess.run(["cmp", sequential / "results.csv", parallel / "results.csv"]).returncode == 0
    assert len(simulator_pids(parallel)) == 2  # a stage each
    for controller in ("pid", "smc-ft"):
        assert (parallel / f"can-{controller}.log").stat().st_size > 0
    summary = json.loads((parallel / "summary.json").read_text())
    assert summary["targets_recorded"] == {"pid": 16, "smc-ft": 16} and summary["complete"]
    assert (parallel / "run.rrd").stat().st_size > 0


@pytest.mark.e2e
def test_the_first_controllers_stage_dying_stops_both_and_resume_finishes_both(tmp_path):
    cut, whole = tmp_path / "cut", tmp_path / "whole"
    proc = start(cut, *LONG)
    both_under_way(proc, cut, 3)
    first, second = simulator_pids(cut)
    os.kill(first, signal.SIGKILL)  # pid's stage; smc-ft's runs on
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 3, err
    assert "the stage died" in err and "Traceback" not in err
    assert len([line for line in err.splitlines() if "the stage died" in line]) == 1
    assert not alive(second)  # the other controller's stage was stopped with it
    rows = _rows_per_controller(cut, ("pid", "smc-ft"))
    assert all(3 <= n < 300 for n in rows), rows  # neither finished, both kept what they measured
    done = run_rig("resume", str(cut))
    assert done.returncode in (0, 1), done.stderr
    assert run_rig("run", *LONG, "--out", str(whole), "--jobs", "1").returncode in (0, 1)
    assert subprocess.run(["cmp", whole / "results.csv", cut / "results.csv"]).returncode == 0


@pytest.mark.e2e
def test_ctrl_c_stops_every_controller_and_resume_finishes_them(tmp_path):
    cut = tmp_path / "cut"
    proc = start(cut, *LONG)
    both_under_way(proc, cut, 3)
    pids = simulator_pids(cut)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and f"rig resume {cut}" in err and "Traceback" not in err, err
    assert not any(alive(pid) for pid in pids)
    kept = read_results(cut)
    summary = json.loads((cut / "summary.json").read_text())
    assert summary["outcome"] == "aborted" and summary["aborted"] == "interrupted"
    done = run_rig("resume", str(cut))
    assert done.returncode in (0, 1), done.stderr
    resumed = read_results(cut)
    assert len(resumed) == 2 * 300
    for controller in ("pid", "smc-ft"):  # nothing finished was lost or changed
        before = kept[kept["controller"] == controller].reset_index(drop=True)
        after = resumed[resumed["controller"] == controller].reset_index(drop=True)
        pd.testing.assert_frame_equal(after.iloc[: len(before)], before)


def test_jobs_below_one_is_bad_usage(capsys, tmp_path):
    code, lines = rig_in_process(capsys, "run", *PLAN, "--jobs", "0", "--out", tmp_path / "x")
    assert code == 2 and len(lines) == 1 and "--jobs" in lines[0]
    assert not (tmp_path / "x").exists()

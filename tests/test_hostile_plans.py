"""Plugin plans that misbehave (benchmarks/repro/hostile_plans, installed here into a folder of
its own as tests/test_plan_plugins.py installs a plan): each is one line naming the plan and what
it did, exit 2 (the plan is broken), never a traceback or a verdict; what it finished is kept,
and the folder can still be resumed. A plan that cannot be used is refused when it is loaded."""

from __future__ import annotations

import json
import sys
import tomllib
from pathlib import Path

import pandas as pd
import pytest

from rig.results import row_problem
from rig.runner import check_run_directory
from test_plans import Limit, Measurement, PlanError, checked_measurements, find_plan
from tests.test_cli_inputs import rig_in_process
from tests.test_plan_plugins import install, rig_with

ROOT = Path(__file__).resolve().parents[1]
HOSTILE = ROOT / "benchmarks" / "repro" / "hostile_plans"


@pytest.fixture(scope="module")
def hostile_site(tmp_path_factory) -> Path:
    project = tomllib.loads((HOSTILE / "pyproject.toml").read_text())
    site = tmp_path_factory.mktemp("site")
    install(site, project["project"]["name"], project["project"]["entry-points"]["stagerig.plans"],
            HOSTILE / "hostile_plans")
    return site


@pytest.fixture
def hostile_plans(hostile_site, monkeypatch):
    """The hostile plans found by find_plan in this process (their site first on sys.path)."""
    monkeypatch.syspath_prepend(str(hostile_site))
    find_plan.cache_clear()
    yield
    find_plan.cache_clear()


@pytest.mark.parametrize("name, why", [
    ("hostile-clash-option", "its option telemetry_divider has the name of an option every plan takes"),
    ("hostile-bad-option", "its option count has a default it refuses itself (option count must be an integer "
                           "in 1..100, not 500)"),
])
def test_a_plan_whose_options_cannot_be_used_is_refused_when_loaded(hostile_plans, name, why):
    with pytest.raises(PlanError, match=rf"^plan {name} \(hostile_plans:\w+\): .*") as refused:
        find_plan(name)
    assert why in str(refused.value)
    find_plan("hostile-raises")  # the others load


def test_a_plan_refused_when_loaded_is_one_line_and_exit_2_before_a_folder_is_made(hostile_plans, capsys, tmp_path):
    code, lines = rig_in_process(capsys, "run", "hostile-bad-option", "--rerun", "off", "--out", tmp_path / "run")
    assert code == 2 and len(lines) == 1 and "has a default it refuses itself" in lines[0]
    assert not (tmp_path / "run").exists()


GOOD_ROW = {"plan": "p", "controller": "smc-ft", "axis": "X", "index": 0, "target_mm": 1.0, "encoder_mm": 0.9998,
            "reference_mm": 1.0002, "error_um": 0.2, "settle_time_s": 0.25, "fine_tune_loops": 1, "pass": True,
            "tick": 2535}


@pytest.mark.parametrize("change, why", [
    ({"plan": None, "controller": None}, "no plan, controller"),
    ({"plan": "other"}, "plan 'other' and controller 'smc-ft', not p and smc-ft"),
    ({"controller": "smc"}, "not p and smc-ft"),
    ({"axis": "Q"}, "axis 'Q' is not one of X, Y"),
    ({"index": -1}, "index -1 is not a whole number >= 0"),
    ({"index": 1.5}, "index 1.5 is not"),
    ({"tick": "now"}, "tick 'now' is not"),
    ({"error_um": float("nan")}, "error_um is nan"),
    ({"target_mm": float("inf")}, "target_mm is inf"),
    ({"settle_time_s": "fast"}, "settle_time_s 'fast' is not a number"),
    ({"pass": "yes"}, "pass 'yes' is not true or false"),
    ({"error_um": 0.0}, "error_um 0.0 is not what its reference_mm and target_mm give (0.200000 um)"),
    ({"index": 3}, "X target 3 is recorded already"),
])
def test_a_row_the_rig_could_not_read_back_is_refused_before_it_is_written(change, why):
    row = {k: v for k, v in (GOOD_ROW | change).items() if v is not None}
    assert row_problem(GOOD_ROW, "p", "smc-ft", ("X", "Y"), {("X", 3)}) is None
    assert why in (row_problem(row, "p", "smc-ft", ("X", "Y"), {("X", 3)}) or "")


def test_a_measurement_that_is_not_a_number_is_refused():
    plan = find_plan("random")
    good = [Measurement("n", 3, "", Limit(3, 3)), Measurement("spread", float("nan"), "um", Limit(0.0, 2.0))]
    assert checked_measurements(plan, good) == good
    for found, why in (([Measurement("spread", "twelve", "um", Limit(0.0, 2.0))], "'spread' is 'twelve', not a number"),
                       ([None], "hold None, which is not a Measurement"),
                       ((), "are a tuple, not a list"),
                       ([Measurement("spread", 1.0, "um", "0..2")], "'spread' has a limit or kind")):  # type: ignore[arg-type]
        with pytest.raises(PlanError, match="^plan random: its measurement") as refused:
            checked_measurements(plan, found)  # type: ignore[arg-type]
        assert why in str(refused.value)


@pytest.mark.e2e  # runs the rig as a process
@pytest.mark.parametrize("name, why, rows", [
    ("hostile-exit", "plan hostile-exit: its run called sys.exit(0), which would end the rig", 2),
    ("hostile-raises", "plan hostile-raises: its run failed (ZeroDivisionError: the plan's own bug)", 2),
    ("hostile-garbage", "plan hostile-garbage: its measurement 'spread' is 'twelve', not a number", 2),
    ("hostile-bad-row", "plan hostile-bad-row: it recorded a row the rig cannot keep (it has no plan, controller, "
                        "target_mm, reference_mm, pass, tick); the row was not written", 1),
])
def test_a_plan_that_misbehaves_is_one_line_and_exit_2_and_keeps_its_rows(hostile_site, tmp_path, name, why, rows):
    out = tmp_path / "run"
    done = rig_with(hostile_site, "run", name, "--rerun", "off", "--out", str(out))
    lines = [line for line in done.stderr.splitlines() if line.strip() and "━" not in line]
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert lines == [f"rig: {why}"]
    assert len(pd.read_csv(out / "results.csv")) == rows  # what it finished is kept
    sys.path.insert(0, str(hostile_site))
    try:
        find_plan.cache_clear()
        if name == "hostile-garbage":  # its run finished: scoring it (rig report, rig resume) is refused the same way
            with pytest.raises(PlanError, match="'spread' is 'twelve'"):
                check_run_directory(out)
            return
        summary = json.loads((out / "summary.json").read_text())
        assert summary["outcome"] == "aborted" and summary["aborted"] == f"PlanError: {why}"
        check_run_directory(out)  # the folder can be resumed: no row in it that the rig cannot read
    finally:
        sys.path.remove(str(hostile_site))
        find_plan.cache_clear()


@pytest.mark.e2e  # runs the rig as a process
def test_a_plan_that_counts_no_stage_ticks_is_not_said_to_take_no_stage_time(hostile_site, tmp_path):
    out = tmp_path / "run"
    done = rig_with(hostile_site, "run", "hostile-nan", "--rerun", "off", "--out", str(out))
    assert done.returncode == 1, done.stderr  # its NaN measurement holds no limit: a fail, not a pass
    assert "hostile-nan: spec fail (smc-ft fail); paper not compared; stage time not reported by the plan" in done.stderr
    assert json.loads((out / "summary.json").read_text())["stage_time_s"] is None
    assert "stage time not reported by the plan" in (out / "report.md").read_text()


SWALLOWS = '''from hostile_plans import _OneTarget


class Swallows(_OneTarget):
    """Records a row the rig refuses, catches the refusal and goes on."""

    name = "swallows"

    def run(self, ctx):
        try:
            ctx.record_target({"axis": "X", "index": 0})
        except Exception:
            pass
        return super().run(ctx)
'''


@pytest.mark.e2e  # runs the rig as a process
def test_a_plan_that_catches_the_refusal_of_its_row_still_ends_in_one_line_and_exit_2(hostile_site, tmp_path):
    site = tmp_path / "site"
    install(site, "swallows", {"swallows": "swallows:Swallows"})
    (site / "swallows.py").write_text(SWALLOWS)
    out = tmp_path / "run"
    done = rig_with(f"{site}:{hostile_site}", "run", "swallows", "--rerun", "off", "--out", str(out))
    lines = [line for line in done.stderr.splitlines() if line.strip() and "━" not in line]
    assert done.returncode == 2, done.stderr
    assert lines == ["rig: plan swallows: it recorded a row the rig cannot keep (it has no plan, controller, target_mm, "
                     "reference_mm, error_um, pass, tick); the row was not written"]
    assert len(pd.read_csv(out / "results.csv")) == 2  # the rows it recorded well are kept

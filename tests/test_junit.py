"""JUnit XML: one test case per measurement (classname plan.controller), failures with value
and limit, counts that agree, a file that parses."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from rig.compare import compare_errors
from rig.junit import compare_junit, run_junit, write_junit

SUMMARY = {"plan": "fig11", "verdict": "fail", "measurements": {
    "smc": [{"name": "X within +-2 um", "value": 80.0, "unit": "%", "limit": "100..100", "passed": False, "kind": "spec"},
            {"name": "X std like Table II", "value": 1.65, "unit": "um", "limit": "1.2..2.2", "passed": True, "kind": "paper"}],
    "smc-ft": [{"name": "X within +-2 um", "value": 100.0, "unit": "%", "limit": "100..100", "passed": True, "kind": "spec"},
               {"name": "case I scan time", "value": 50.2, "unit": "s", "passed": True, "kind": "spec"}]}}


def test_one_case_per_measurement_in_a_suite_per_kind(tmp_path):
    path = write_junit(run_junit(SUMMARY), tmp_path / "run.xml")
    root = ET.parse(path).getroot()
    assert root.tag == "testsuites" and root.get("tests") == "4" and root.get("failures") == "1"
    suites = {s.get("name"): s for s in root.findall("testsuite")}
    assert set(suites) == {"fig11 spec", "fig11 paper"}
    assert suites["fig11 spec"].get("tests") == "3" and suites["fig11 spec"].get("failures") == "1"
    cases = [(c.get("classname"), c.get("name")) for c in root.iter("testcase")]
    assert cases == [("fig11.smc", "X within +-2 um [spec]"), ("fig11.smc-ft", "X within +-2 um [spec]"),
                     ("fig11.smc-ft", "case I scan time [spec]"), ("fig11.smc", "X std like Table II [paper]")]


def test_a_failure_carries_value_and_limit(tmp_path):
    root = run_junit(SUMMARY).getroot()
    (failure,) = root.iter("failure")
    assert failure.get("message") == "80 % outside limit 100..100" and failure.get("type") == "spec"
    passed = [c for c in root.iter("testcase") if c.find("failure") is None]
    assert [c.find("system-out").text for c in passed] == ["100 %, limit 100..100", "50.2 s", "1.65 um, limit 1.2..2.2"]


def test_a_controller_without_results_is_a_failed_case():
    root = run_junit(SUMMARY, expected_controllers=["smc", "smc-ft", "pid"]).getroot()
    missing = [c for c in root.iter("testcase") if c.get("classname") == "fig11.pid"]
    assert len(missing) == 1 and "incomplete" in missing[0].find("failure").get("message")
    assert root.get("failures") == "2"


def test_compare_junit_fails_regressions_only(tmp_path):
    rng = np.random.default_rng(0)
    base = {"plan": "fig11", "run_a": "a", "run_b": "b", "controller": "smc-ft", "axis": "X"}
    worse = base | compare_errors(rng.normal(0, 1.0, 2000), rng.normal(0, 1.7, 2000))
    same = base | {"axis": "Y"} | compare_errors(rng.normal(0, 1.0, 2000), rng.normal(0, 1.0, 2000))
    root = ET.parse(write_junit(compare_junit([worse, same]), tmp_path / "c.xml")).getroot()
    cases = list(root.iter("testcase"))
    assert [c.get("name") for c in cases] == ["X a -> b", "Y a -> b"]
    assert cases[0].find("failure").get("message").startswith("regressed: pct_within")
    assert cases[1].find("failure") is None and root.get("failures") == "1"


def test_a_run_that_stopped_early_is_an_error_per_controller(tmp_path):
    from rig.junit import stopped_junit

    root = ET.parse(write_junit(stopped_junit("fig11", ["smc", "smc-ft"], 3, tmp_path), tmp_path / "s.xml")).getroot()
    errors = list(root.iter("error"))
    assert len(errors) == 2 and root.get("errors") == "2" and root.get("tests") == "2"
    assert "exit code 3" in errors[0].get("message") and f"rig resume {tmp_path}" in errors[0].get("message")


@pytest.mark.e2e
def test_rig_run_writes_junit_when_the_stage_dies(tmp_path):
    """A 1 mOhm motor drives the simulation to NaN: the stage dies mid-run (exit 3), and the JUnit file says so.
    (An argument plant-sim would refuse is bad usage, exit 2, before anything starts: no JUnit file.)"""
    from rig.testing import run_rig

    junit = tmp_path / "dead.xml"
    done = run_rig("run", "random", "-o", "count=2", "--out", str(tmp_path / "dead"), "--rerun", "off",
                   '--plant-sim-arg=--params-json={"motor.R": 1e-3}', "--junit", str(junit))
    assert done.returncode == 3, done.stderr
    (error,) = ET.parse(junit).getroot().iter("error")
    assert "exit code 3" in error.get("message")


# ---- --junit never takes a file the rig keeps --------------------------------------------------
def _finished_runs(tmp_path):
    from tests.test_run_dirs import random_run_dir

    return (random_run_dir(tmp_path / "a", errors=[0.1, -0.4, 1.9]),
            random_run_dir(tmp_path / "b", errors=[0.3, 1.2, -1.0]))


@pytest.mark.parametrize("command", ["resume", "compare", "run"])
@pytest.mark.parametrize("name", ["results.csv", "run.json", "run.sha256", "extras.json", "summary.json", "report.md",
                                  "can-smc-ft.log", "run.rrd", "figures/random-histograms.png", "rig.lock"])
def test_junit_over_a_file_the_rig_keeps_is_refused_before_anything_runs(capsys, tmp_path, command, name):
    from tests.test_cli_inputs import rig_in_process

    a, b = _finished_runs(tmp_path)
    before = {p.name: p.read_bytes() for p in a.iterdir() if p.is_file()}
    (a / "figures").mkdir()
    args = {"resume": ["resume", a], "compare": ["compare", b, a],
            "run": ["run", "random", "-o", "count=3", "--rerun", "off", "--out", a]}[command]
    code, lines = rig_in_process(capsys, *args, "--junit", a / name)
    assert code == 2 and len(lines) == 1, lines
    assert f"--junit {a / name} is a file the rig keeps in the run folder {a}" in lines[0]
    assert {p.name: p.read_bytes() for p in a.iterdir() if p.is_file()} == before  # not a byte written


def test_junit_through_a_link_to_a_run_file_or_over_a_file_of_another_kind_is_refused(capsys, tmp_path):
    from tests.test_cli_inputs import rig_in_process

    a, b = _finished_runs(tmp_path)
    link = tmp_path / "link.xml"
    link.symlink_to(a / "results.csv")
    code, lines = rig_in_process(capsys, "compare", a, b, "--junit", link)
    assert code == 2 and len(lines) == 1 and f"keeps in the run folder {a}" in lines[0], lines
    notes = tmp_path / "notes.txt"
    notes.write_text("mine\n")
    code, lines = rig_in_process(capsys, "compare", a, b, "--junit", notes)
    assert code == 2 and len(lines) == 1 and "is not a JUnit report of the rig" in lines[0], lines
    assert notes.read_text() == "mine\n"
    out = tmp_path / "cmp"
    out.mkdir()
    code, lines = rig_in_process(capsys, "compare", a, b, "--out", out, "--junit", out / "compare.md")
    assert code == 2 and len(lines) == 1 and "a file this command writes itself" in lines[0], lines


def test_junit_the_rig_wrote_before_or_a_new_name_in_the_run_folder_is_written(capsys, tmp_path):
    from tests.test_cli_inputs import rig_in_process

    a, b = _finished_runs(tmp_path)
    for junit in (tmp_path / "ci.xml", tmp_path / "ci.xml", a / "junit.xml"):  # the second time over its own report
        code, lines = rig_in_process(capsys, "compare", a, b, "--junit", junit)
        assert code == 0, lines
        assert ET.parse(junit).getroot().get("name") == "rig compare"

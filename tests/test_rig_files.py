"""The run directory's files, the station file and plan options: no stage needed."""

from __future__ import annotations

import json

import pytest

from drivers import StageError
from rig import runner
from rig.report import render
from rig.results import COLUMNS, ResultsFile, RunDirectoryError, put_in_controller_order, read_results, row_problem, write_json
from rig.station import Station, StationError
from test_plans import find_plan
from test_plans.base import Limit, Measurement, PlanContext
from test_plans.options import OptionError
from test_plans.tile_scan import tiles


def row(i, error=0.5, controller="smc-ft", axis="X"):
    return {"plan": "fig11", "controller": controller, "axis": axis, "index": i, "target_mm": 0.08 * i,
            "encoder_mm": 0.08 * i, "reference_mm": 0.08 * i + error * 1e-3, "error_um": error,
            "settle_time_s": 0.1, "fine_tune_loops": 0, "pass": abs(error) <= 2, "tick": 100 * i}


def test_results_are_on_disk_as_soon_as_appended(tmp_path):
    results = ResultsFile(tmp_path / "results.csv")
    for i in range(3):
        results.append(row(i, error=0.1 * i))
        assert len(read_results(tmp_path)) == i + 1  # readable before close: nothing buffered
    results.close()
    rows = read_results(tmp_path)
    assert list(rows.columns) == list(COLUMNS)
    assert rows["error_um"].tolist() == pytest.approx([0.0, 0.1, 0.2])
    assert rows["pass"].all()


def test_a_torn_last_line_is_dropped_and_appending_continues(tmp_path):
    with ResultsFile(tmp_path / "results.csv") as results:
        results.append(row(0))
        results.append(row(1))
    with open(tmp_path / "results.csv", "a") as f:
        f.write("fig11,smc-ft,X,2,,0.16")  # a crash in the middle of a row
    assert read_results(tmp_path)["index"].tolist() == [0, 1]


def test_write_json_replaces_atomically(tmp_path):
    write_json(tmp_path / "summary.json", {"a": 1})
    write_json(tmp_path / "summary.json", {"a": 2})
    assert json.loads((tmp_path / "summary.json").read_text()) == {"a": 2}
    assert not list(tmp_path.glob("*.tmp"))


def test_station_file(tmp_path):
    path = tmp_path / "bench.toml"
    path.write_text('[can]\ninterface = "pcan"\nchannel = "PCAN_USBBUS1"\nbitrate = 1000000\n'
                    '[telemetry]\nport = "/dev/ttyUSB0"\n')
    station = Station.load(path)
    assert not station.simulated
    assert station.can == {"interface": "pcan", "channel": "PCAN_USBBUS1", "bitrate": 1000000}
    assert station.telemetry_port == "/dev/ttyUSB0" and station.reference == "telemetry"
    path.write_text('[can]\ninterface = "pcan"\n')
    with pytest.raises(StationError, match="telemetry"):
        Station.load(path)
    with pytest.raises(StationError, match="does not exist"):
        Station.load(tmp_path / "missing.toml")
    path.write_text("[can\n")
    with pytest.raises(StationError):
        Station.load(path)


def test_the_example_station_file_loads():
    assert Station.load("docs/station.example.toml").can["interface"] == "slcan"


def test_plan_options_are_checked():
    assert runner.plan_options("fig11", {"max_multiple": 3})["max_multiple"] == 3
    with pytest.raises(OptionError, match="no option"):
        runner.plan_options("fig11", {"count": 3})


def test_every_plan_counts_its_steps():
    assert find_plan("fig11").total_steps(find_plan("fig11").defaults) == 5684
    assert find_plan("random").total_steps(find_plan("random").defaults) == 1000
    assert find_plan("tile-scan").total_steps(find_plan("tile-scan").defaults) == 300


def test_tile_scans_cover_their_area_in_a_serpentine():
    scan = tiles("I")
    assert len(scan) == 100
    xs = sorted({round(x * 1e3, 6) for x, _ in scan})
    assert xs[0] == pytest.approx(-4.5) and xs[-1] == pytest.approx(4.5)
    assert scan[9][0] == scan[10][0]  # the second row starts where the first ended


def test_limits_and_measurements():
    assert Limit(0, 2).holds(2) and not Limit(0, 2).holds(2.01) and not Limit(0, 2).holds(float("nan"))
    assert Measurement("x", 1.0, "um", Limit(high=0.5)).passed is False
    assert Measurement("x", 1.0, "um").passed


def test_a_plan_asking_for_the_telemetry_of_a_run_without_any_is_told_so():
    ctx = PlanContext(client=None, reference=None, controller="smc-ft", seed=0, options={}, record_target=print)
    with pytest.raises(StageError, match="this run has none"):
        ctx.telemetry(0, 100)


def test_report_lays_out_table2_with_the_papers_numbers():
    summary = {"plan": "fig11", "verdict": "fail", "stage_time_s": 1.0, "wall_time_s": 1.0, "seed": 0,
               "station": {"name": "simulated"},
               "controllers": {"smc": {a: {"n": 4, "mean_um": 0.1, "std_um": 1.6, "within_tol": 3, "pct_within_tol": 75.0}
                                       for a in "XY"}},
               "measurements": {"smc": [{"name": "X within", "value": 75.0, "unit": "%", "limit": "100..100", "passed": False}]}}
    text = render(summary)
    assert "Table II" in text and "81.02" in text and "| X | SMC | 4 |" in text and "FAIL" in text


def test_numpy_scalars_are_written_as_plain_numbers(tmp_path):
    import numpy as np

    with ResultsFile(tmp_path / "results.csv") as results:
        results.append({"plan": "random", "controller": "pid", "axis": "X", "index": np.int64(3),
                        "target_mm": np.float64(1.25), "reference_mm": np.float64(1.2505), "error_um": np.float32(0.5), "pass": np.bool_(True),
                        "tick": np.int64(7)})
    line = (tmp_path / "results.csv").read_text().splitlines()[1]
    assert "np." not in line
    rows = read_results(tmp_path)
    assert rows["target_mm"].iloc[0] == 1.25 and rows["index"].iloc[0] == 3 and bool(rows["pass"].iloc[0])


def test_rows_whose_case_holds_a_line_break_survive_the_reorder(tmp_path):
    path = tmp_path / "results.csv"
    with ResultsFile(path) as results:
        for i, controller in enumerate(["smc-ft", "pid", "smc-ft", "pid"]):
            results.append({"plan": "tile-scan", "controller": controller, "axis": "X", "index": i // 2,
                            "case": "lot 7\nrod B\u2028", "target_mm": 1.0, "reference_mm": 1.0, "error_um": 0.0,
                            "pass": True, "tick": i})
    put_in_controller_order(path, ["pid", "smc-ft"])
    rows = read_results(tmp_path)
    assert rows["controller"].tolist() == ["pid", "pid", "smc-ft", "smc-ft"] and rows["tick"].tolist() == [1, 3, 0, 2]
    assert set(rows["case"]) == {"lot 7\nrod B\u2028"}


@pytest.mark.parametrize("change, why", [
    ({"settle_time_s": float("nan")}, "settle_time_s is nan"), ({"settle_time_s": -0.1}, "settle_time_s -0.1 is below 0"),
    ({"fine_tune_loops": 1.5}, "fine_tune_loops 1.5 is not a whole number"), ({"case": 7}, "case 7 is not text")])
def test_a_row_a_resume_could_not_use_is_not_written(change, why):
    row = {"plan": "random", "controller": "pid", "axis": "X", "index": 0, "target_mm": 1.0, "reference_mm": 1.0,
           "error_um": 0.0, "settle_time_s": 0.2, "fine_tune_loops": 0, "pass": True, "tick": 5}
    assert row_problem(row, "random", "pid", ("X",), set()) is None
    assert why in row_problem(row | change, "random", "pid", ("X",), set())


@pytest.mark.parametrize("column, value", [("index", "1.5"), ("tick", ""), ("settle_time_s", "-1"), ("fine_tune_loops", "0.5")])
def test_a_results_file_a_resume_could_not_use_is_refused(tmp_path, column, value):
    with ResultsFile(tmp_path / "results.csv") as results:
        results.append({"plan": "random", "controller": "pid", "axis": "X", "index": 0, "target_mm": 1.0,
                        "reference_mm": 1.0, "error_um": 0.0, "settle_time_s": 0.2, "fine_tune_loops": 0, "pass": True,
                        "tick": 5} | {column: value})
    with pytest.raises(RunDirectoryError, match=f"line 2: {column} .* is not a"):
        read_results(tmp_path)

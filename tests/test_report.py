"""report.md / report.html and the spec and paper verdicts: from synthetic run directories
(summarised by the runner, as `rig report` does) and from one tiny real fig11 run."""

from __future__ import annotations

import base64
import json
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from plant_sim.model.params import PARAMS_VERSION
from rig import runner
from rig.paper import paper_verdict, spec_verdict
from rig.results import ResultsFile, read_results, rows_digests, write_json
from rig.testing import run_rig
from test_plans import PAPER, Limit, Measurement, find_plan
from test_plans.targets import fig11_targets


def fig11_run(directory, max_multiple: int, spreads: dict[str, tuple[float, float]], seed: int = 0,
              tolerance_um: float = 2.0) -> runner.RunSpec:
    """A finished fig11 run directory whose errors are normal, per controller (std, clipped at +-largest)."""
    directory.mkdir(parents=True, exist_ok=True)
    spec = runner.RunSpec(plan="fig11", controllers=list(spreads), seed=seed,
                          options=runner.plan_options("fig11", {"max_multiple": max_multiple, "tolerance_um": tolerance_um}),
                          station={"name": "simulated", "simulated": True, "simulator_args": []},
                          created="2026-12-15T10:00:00+00:00")
    spec.save(directory)
    rng = np.random.default_rng(seed)
    targets = fig11_targets(max_multiple)
    with ResultsFile(directory / "results.csv") as results:
        for controller, (std, largest) in spreads.items():
            for index, target in enumerate(targets):
                for axis in ("X", "Y"):
                    error = float(np.clip(rng.normal(0.0, std), -largest, largest))
                    results.append({"plan": "fig11", "controller": controller, "axis": axis, "index": index,
                                    "target_mm": float(target) * 1e3, "encoder_mm": float(target) * 1e3,
                                    "reference_mm": float(target) * 1e3 + error * 1e-3, "error_um": error,
                                    "settle_time_s": 0.1, "fine_tune_loops": 0, "pass": abs(error) <= tolerance_um,
                                    "tick": index})
    runner.write_extras(directory, spec, {c: {"stage_ticks": 1000 * len(targets)} for c in spreads}
                        | {"_wall_time_s": 3.0, "_params_version": PARAMS_VERSION,  # as a simulated run records it
                           "_rows_sha256": rows_digests(directory)})
    return spec


@pytest.fixture(scope="module")
def short_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "short"
    spec = fig11_run(out, 3, {"smc": (1.6, 9.0), "smc-ft": (0.9, 1.9)})
    return out, runner.summarize(out, spec)


def test_the_report_says_when_with_what_and_where(short_sweep):
    out, _ = short_sweep
    text = (out / "report.md").read_text()
    assert "run started: 2026-12-15T10:00:00+00:00" in text
    assert re.search(r"report written \d{4}-\d\d-\d\dT", text)
    assert re.search(r"stagerig \d+\.\d+", text) and "simulated-stage parameters 2026." in text
    assert "station: simulated" in text and "seed 0" in text and "max_multiple=3" in text
    assert "SMC + fine tuning: p1 1, p2 0.0077 s" in text  # the controllers and their gains
    assert "stage time 373.7 s, wall time 3.0 s" in text and "the stage's own clock" in text


def test_a_short_sweep_is_not_compared_with_the_papers_n(short_sweep):
    out, summary = short_sweep
    assert summary["paper_verdict"] == "not compared" and "k = 1..3 only" in summary["paper_note"]
    text = (out / "report.md").read_text()
    assert "paper (n = 5684, k = 1..250) mean" in text and "not compared" in text
    assert "| X | SMC | " in text and "81.02" in text  # shown for reference


def test_spec_verdict_is_separate_from_the_paper_verdict(short_sweep):
    _, summary = short_sweep
    assert summary["verdicts"] == {"smc": "fail", "smc-ft": "pass"} and summary["verdict"] == "fail"
    kinds = {m["kind"] for ms in summary["measurements"].values() for m in ms}
    assert kinds == {"spec"}  # the paper's limits need the paper's sweep


def test_the_whole_sweep_is_judged_against_table2(tmp_path):
    spec = fig11_run(tmp_path / "whole", 250, {"smc": (1.6, 9.0), "smc-ft": (1.0, 1.9)})  # SMC alone: ~79 % within
    summary = runner.summarize(tmp_path / "whole", spec)
    assert summary["verdicts"] == {"smc": "fail", "smc-ft": "pass"} and summary["verdict"] == "fail"
    assert summary["paper_verdicts"] == {"smc": "reproduced", "smc-ft": "reproduced"}
    assert summary["paper_verdict"] == "reproduced" and summary["paper_note"] is None
    paper = [m for m in summary["measurements"]["smc"] if m["kind"] == "paper"]
    assert [m["name"] for m in paper] == ["X % within +-2 um like Table II", "X std like Table II",
                                          "Y % within +-2 um like Table II", "Y std like Table II"]
    text = (tmp_path / "whole" / "report.md").read_text()
    assert "| SMC | fail | reproduced |" in text and "| smc | paper | X std like Table II |" in text


def test_an_aborted_run_has_no_paper_verdict_from_the_controllers_that_finished(tmp_path):
    from rig.report import verdict_line

    out = tmp_path / "aborted"
    spec = fig11_run(out, 250, {"smc": (1.6, 9.0), "smc-ft": (1.0, 1.9)})
    runner.write_extras(out, spec, {"smc": {"stage_ticks": 1000}, "_rows": {"smc": 2 * 5684}, "_wall_time_s": 3.0,
                                    "_rows_sha256": {"smc": rows_digests(out)["smc"]},
                                    "_aborted": {"reason": "StageDied: gone", "at": "2026-12-15T11:00:00+00:00"}})
    summary = runner.summarize(out, spec)
    assert summary["outcome"] == "aborted" and summary["paper_verdicts"] == {"smc": "reproduced"}
    assert summary["paper_verdict"] == "not compared"
    assert json.loads((out / "summary.json").read_text())["paper_verdict"] == "not compared"
    assert verdict_line(summary).endswith("paper not compared")
    assert (out / "report.md").read_text().startswith("# fig11: ABORTED (no verdict)")


def test_an_smc_that_never_misses_does_not_reproduce_the_paper():
    perfect = {a: {"n": 5684, "mean_um": 0.0, "std_um": 0.5, "within_tol": 5684, "pct_within_tol": 100.0} for a in "XY"}
    found = find_plan("fig11").paper_measurements("smc", perfect, {"max_multiple": 250})
    assert paper_verdict(found) == "not reproduced" and spec_verdict(found) == "fail"  # only paper limits here
    assert [m.passed for m in found] == [False, False, False, False]


def test_a_plan_with_only_paper_limits_is_judged_on_them():
    fig9 = [Measurement("final", 6.0, "um", Limit(4.5, 7.5), PAPER), Measurement("peak", 20.0, "um", Limit(10, 14), PAPER)]
    assert spec_verdict(fig9) == "fail" and paper_verdict(fig9) == "not reproduced"
    assert spec_verdict(fig9[:1]) == "pass" and paper_verdict([Measurement("n", 3, "", Limit(3, 3))]) == "not compared"


def test_the_html_report_is_self_contained_with_its_figures(short_sweep):
    out, _ = short_sweep
    page = (out / "report.html").read_text()
    assert "<table>" in page and "<h1>fig11: FAIL (spec, +-2 um); paper not compared</h1>" in page
    sources = re.findall(r'src="([^"]+)"', page)
    assert len(sources) == 2 and all(s.startswith("data:image/png;base64,") for s in sources)
    for source in sources:
        assert base64.b64decode(source.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    assert not re.search(r'(href|src)="(?!data:)', page)  # nothing fetched from elsewhere
    assert sorted(p.name for p in (out / "figures").iterdir()) == ["fig11-errors.png", "fig11-histograms.png"]
    assert "](figures/fig11-errors.png)" in (out / "report.md").read_text()


def test_the_figures_mark_the_runs_tolerance(tmp_path):
    out = tmp_path / "tight"
    spec = fig11_run(out, 1, {"smc": (1.6, 9.0), "smc-ft": (0.9, 1.9)}, tolerance_um=0.5)
    summary = runner.summarize(out, spec)
    rows = read_results(out)
    drawn = {f.name: f for f in find_plan("fig11").figures(rows, summary, {})}
    assert "+-0.5 um" in drawn["fig11-errors"].caption and "+-0.5 um" in drawn["fig11-histograms"].caption
    for name, horizontal in (("fig11-errors", True), ("fig11-histograms", False)):
        for ax in drawn[name].figure.axes:
            dashed = [line for line in ax.lines if line.get_linestyle() == "--"]
            assert sorted(float((line.get_ydata() if horizontal else line.get_xdata())[0]) for line in dashed) == [-0.5, 0.5]
    x = rows.query("controller == 'smc' and axis == 'X'")["error_um"]
    assert f"{100 * np.mean(np.abs(x) <= 0.5):.1f} % within" in drawn["fig11-errors"].figure.axes[0].get_title()
    assert "within +-0.5 um" in (out / "report.md").read_text()


def test_profile_and_tile_scan_figures(tmp_path):
    from rig.figures import draw_figures

    t = np.linspace(0, 1, 200)
    trace = {"t_s": t.tolist(), "profile_mm": (20 * t).tolist(), "reference_mm": (20 * t - 0.005).tolist()}
    write_json(tmp_path / "extras.json", {"smc-ft": {"trace": trace}})
    drawn = draw_figures(tmp_path, {"plan": "profile", "controllers": {"smc-ft": {}}}, find_plan("profile"))
    assert list(drawn) == ["fig13-tracking"] and (tmp_path / "figures" / "fig13-tracking.png").exists()
    tiles = {"plan": "tile-scan", "controllers": {"pid": {}, "smc-ft": {}},
             "cases": [{"case": "I", "time_s": {"pid": 90.0, "smc-ft": 50.0}}]}
    assert list(draw_figures(tmp_path, tiles, find_plan("tile-scan"))) == ["table4-bars"]


@pytest.mark.e2e
def test_a_tiny_real_run_ends_with_both_verdicts_and_junit(tmp_path):
    out, junit = tmp_path / "tiny", tmp_path / "tiny.xml"
    done = run_rig("run", "random", "-o", "count=6", "--controller", "smc,smc-ft", "--out", str(out),
               "--rerun", "off", "--junit", str(junit))
    summary = json.loads((out / "summary.json").read_text())
    # seed 0: smc without fine tuning misses one of the six, fine tuning brings it in
    assert summary["verdicts"] == {"smc": "fail", "smc-ft": "pass"}
    assert done.returncode == 1, done.stderr
    assert summary["params_version"] == PARAMS_VERSION  # as the simulator's endpoints line said
    assert f"random: spec {summary['verdict']}" in done.stderr and "paper not compared" in done.stderr
    assert "report.html" in done.stderr and (out / "report.html").stat().st_size > 10_000
    assert "Table III" in (out / "report.md").read_text() and (out / "figures" / "random-histograms.png").exists()
    cases = list(ET.parse(junit).getroot().iter("testcase"))
    assert {c.get("classname") for c in cases} == {"random.smc", "random.smc-ft"}
    failed = {c.get("classname") for c in cases if c.find("failure") is not None}
    assert failed == {f"random.{c}" for c, v in summary["verdicts"].items() if v == "fail"}


def test_a_real_station_is_named_with_its_adapter_and_ports():
    from rig.report import render

    station = {"name": "bench", "simulated": False, "can": {"interface": "pcan", "channel": "PCAN_USBBUS1"},
               "telemetry_port": "/dev/ttyUSB0", "reference": "telemetry"}
    summary = {"plan": "random", "verdict": "pass", "verdicts": {"smc-ft": "pass"}, "station": station,
               "controllers": {"smc-ft": {"X": {"n": 2, "failures": []}}}, "measurements": {"smc-ft": []}}
    text = render(summary, {"created": "2026-12-15T10:00:00+00:00", "version": "0.2.0", "git_revision": "abc1234"})
    assert "station: bench: CAN interface pcan, channel PCAN_USBBUS1; telemetry port /dev/ttyUSB0" in text
    assert "software: stagerig 0.2.0 (git abc1234)" in text and "the stage's own gains" in text


def test_a_hand_started_plant_sim_and_a_resume_under_other_software_are_said():
    from rig.report import render

    station = {"name": "bench sim", "simulated": False, "plant_sim": True, "can": {"interface": "slcan"},
               "telemetry_port": "/dev/pts/3", "reference": "telemetry"}
    summary = {"plan": "random", "verdict": "pass", "verdicts": {"smc-ft": "pass"}, "station": station,
               "controllers": {"smc-ft": {"X": {"n": 2, "failures": []}}}, "measurements": {"smc-ft": []},
               "resumed": [{"started": "2026-12-16T09:00:00+00:00", "version": "0.3.0", "git_revision": "def5678"}]}
    text = render(summary, {"created": "2026-12-15T10:00:00+00:00", "version": "0.2.0", "git_revision": "abc1234"})
    assert "a plant-sim started by hand, with this run's seed" in text
    assert "software: stagerig 0.2.0 (git abc1234); resumed 2026-12-16T09:00:00+00:00 by stagerig 0.3.0 (git def5678)" in text


def test_a_random_run_over_another_span_is_not_compared_with_table3():
    from test_plans import find_plan

    plan = find_plan("random")
    paper = runner.plan_options("random", {})
    assert plan.paper_note(paper) is None  # the paper's 1000 targets in +-38 mm: compared
    note = plan.paper_note(runner.plan_options("random", {"span_mm": 0.01}))
    assert note is not None and "+-0.01 mm" in note and "not compared" in note

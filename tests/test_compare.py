"""rig compare: its statistical verdicts on synthetic errors with known differences, the
pairing of controllers, and the command's exit codes (1 regression, 2 bad input, else 0)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from rig.compare import (
    IMPROVED,
    NO_CHANGE,
    REGRESSED,
    CompareError,
    compare_errors,
    compare_runs,
    parse_pairs,
    proportion_test,
)
from rig import runner
from rig.results import ResultsFile, read_json, write_json
from rig.testing import run_rig


def errors(std: float, n: int = 3000, mean: float = 0.0, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(mean, std, n)


def test_proportion_test_matches_a_hand_computed_z_test():
    # 80/100 vs 90/100: pooled 0.85, se 0.0505, z 1.98
    assert proportion_test(80, 100, 90, 100) == pytest.approx(0.0477, abs=5e-4)
    assert proportion_test(100, 100, 100, 100) == 1.0


def test_a_wider_spread_is_a_regression_and_the_reverse_an_improvement():
    tight, loose = errors(1.0, seed=1), errors(1.6, seed=2)
    worse = compare_errors(tight, loose)
    assert worse["verdict"] == REGRESSED
    assert worse["metrics"]["std_um"]["verdict"] == REGRESSED and worse["metrics"]["pct_within"]["verdict"] == REGRESSED
    assert worse["metrics"]["mean_um"]["verdict"] == NO_CHANGE
    assert worse["failures_b"] > worse["failures_a"]
    assert compare_errors(loose, tight)["verdict"] == IMPROVED


def test_two_samples_of_the_same_stage_are_no_change():
    result = compare_errors(errors(1.05, seed=3), errors(1.05, seed=4))
    assert result["verdict"] == NO_CHANGE
    assert all(m["verdict"] == NO_CHANGE for m in result["metrics"].values())
    low, high = result["metrics"]["std_um"]["low"], result["metrics"]["std_um"]["high"]
    assert low < 0 < high


def test_a_bias_away_from_zero_is_a_regression_and_towards_zero_an_improvement():
    centred, biased = errors(1.0, seed=5), errors(1.0, mean=0.4, seed=6)
    assert compare_errors(centred, biased)["metrics"]["mean_um"]["verdict"] == REGRESSED
    assert compare_errors(biased, centred)["metrics"]["mean_um"]["verdict"] == IMPROVED


def test_a_significant_change_smaller_than_its_margin_is_no_change():
    # 20,000 targets make a 0.05 um wider spread significant, but it is under half an encoder count
    # (all of them within +-2 um, so only the std differs)
    a = np.random.default_rng(7).uniform(-1.5, 1.5, 20_000)
    b = np.random.default_rng(8).uniform(-1.58, 1.58, 20_000)
    result = compare_errors(a, b)
    assert result["metrics"]["std_um"]["low"] > 0  # significant
    assert result["metrics"]["std_um"]["verdict"] == NO_CHANGE and result["verdict"] == NO_CHANGE


def test_too_few_targets_is_bad_input():
    with pytest.raises(CompareError):
        compare_errors(np.array([0.1]), errors(1.0))


def write_run(directory, controllers: dict[str, np.ndarray], plan: str = "random") -> None:
    """A run directory with these errors (X axis) per controller."""
    directory.mkdir(parents=True)
    runner.RunSpec(plan, list(controllers), 0, runner.plan_options(plan, {"tolerance_um": 2.0})).stamped().save(directory)
    with ResultsFile(directory / "results.csv") as results:
        for controller, errs in controllers.items():
            for i, e in enumerate(errs):
                results.append({"plan": plan, "controller": controller, "axis": "X", "index": i, "target_mm": 1.0,
                                "encoder_mm": 1.0, "reference_mm": 1.0 + float(e) * 1e-3, "error_um": float(e), "settle_time_s": 0.1,
                                "fine_tune_loops": 0, "pass": abs(e) <= 2, "tick": i})


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("compare")
    write_run(root / "base", {"smc": errors(1.6, 800, seed=10), "smc-ft": errors(1.0, 800, seed=11)})
    write_run(root / "same", {"smc": errors(1.6, 800, seed=12), "smc-ft": errors(1.0, 800, seed=13)})
    write_run(root / "worse", {"smc-ft": errors(1.6, 800, seed=14)})
    write_run(root / "only-ft", {"smc-ft": errors(1.0, 800, seed=15)})
    write_run(root / "pid-only", {"pid": errors(1.6, 800, seed=17)})
    write_run(root / "other-plan", {"smc": errors(1.0, 800, seed=16)}, plan="fig11")
    return root


def test_controllers_pair_by_name_by_position_or_as_asked(runs):
    same = compare_runs([runs / "base", runs / "same"])
    assert [(c["controller_a"], c["controller_b"]) for c in same] == [("smc", "smc"), ("smc-ft", "smc-ft")]
    asked = compare_runs([runs / "base", runs / "only-ft"], parse_pairs(["smc=smc-ft"]))
    assert [(c["controller"], c["verdict"]) for c in asked] == [("smc->smc-ft", IMPROVED)]
    by_name = compare_runs([runs / "only-ft", runs / "other-plan", runs / "worse"])  # the fig11 run has no partner
    assert [(c["run_b"], c["controller"], c["verdict"]) for c in by_name] == [("worse", "smc-ft", REGRESSED)]
    by_position = compare_runs([runs / "pid-only", runs / "only-ft"])  # one controller each
    assert [(c["controller"], c["verdict"]) for c in by_position] == [("pid->smc-ft", IMPROVED)]
    with pytest.raises(CompareError, match="no controller in common.*--pair smc=pid"):
        compare_runs([runs / "base", runs / "pid-only"])


@pytest.mark.e2e
def test_compare_exit_codes_files_and_junit(runs, tmp_path):
    done = run_rig("compare", str(runs / "base"), str(runs / "same"))
    assert done.returncode == 0 and "no change" in done.stdout and "regressed" not in done.stdout
    junit = tmp_path / "compare.xml"
    done = run_rig("compare", str(runs / "base"), str(runs / "worse"), "--out", str(tmp_path / "report"), "--junit", str(junit))
    assert done.returncode == 1 and "regressed" in done.stdout
    assert {p.name for p in (tmp_path / "report").iterdir()} == {"compare.md", "compare.html", "compare.png"}
    assert "| random | base -> worse | smc-ft | X |" in (tmp_path / "report" / "compare.md").read_text()
    root = ET.parse(junit).getroot()
    (case,) = root.iter("testcase")
    assert case.get("classname") == "random.smc-ft" and case.find("failure") is not None
    assert root.get("failures") == "1"


@pytest.mark.parametrize("args, says", [
    (["compare", "/nonexistent/run"], "not a run directory"),
    (["compare", "{base}"], "at least two runs"),
    (["compare", "{base}", "{other-plan}"], "at least two runs"),
    (["compare", "{worse}", "{base}", "--pair", "pid=smc"], "has no results for pid"),
    (["compare", "{base}", "{same}", "--pair", "smc"], "--pair takes"),
])
@pytest.mark.e2e
def test_bad_input_is_one_line_and_exit_2(runs, args, says):
    done = run_rig(*[a.format(**{p.name: p for p in runs.iterdir()}) for a in args])
    assert done.returncode == 2 and says in done.stderr and "Traceback" not in done.stderr


def tampered(runs, tmp_path, name: str):
    """A copy of the base run, damaged one way."""
    import shutil

    copy = tmp_path / name
    shutil.copytree(runs / "base", copy)
    if name == "run.json edited":
        spec = read_json(copy / "run.json")
        write_json(copy / "run.json", spec | {"seed": 7})
    elif name == "row of a controller run.json does not name":
        text = (copy / "results.csv").read_text().splitlines(keepends=True)
        text[1] = text[1].replace(",smc,", ",pid,", 1)
        (copy / "results.csv").write_text("".join(text))
    elif name == "error that contradicts its row":
        text = (copy / "results.csv").read_text().splitlines(keepends=True)
        fields = text[1].split(",")
        fields[text[0].split(",").index("error_um")] = "9.0"  # not reference - target
        text[1] = ",".join(fields)
        (copy / "results.csv").write_text("".join(text))
    return copy


@pytest.mark.parametrize("name, says", [
    ("run.json edited", "run.json was changed"),
    ("row of a controller run.json does not name", "pid"),
    ("error that contradicts its row", "results.csv"),
])
def test_a_run_folder_that_cannot_be_trusted_is_refused(runs, tmp_path, name, says):
    with pytest.raises(CompareError, match="cannot be trusted|does not name") as refused:
        compare_runs([runs / "base", tampered(runs, tmp_path, name)])
    assert says in str(refused.value)


@pytest.mark.e2e
def test_a_tampered_run_is_one_line_and_exit_2_not_a_regression(runs, tmp_path):
    done = run_rig("compare", str(runs / "base"), str(tampered(runs, tmp_path, "error that contradicts its row")))
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert len([line for line in done.stderr.splitlines() if line.strip()]) == 1, done.stderr

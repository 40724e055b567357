"""rig compare: its statistical verdicts on synthetic errors with known differences, the
pairing of controllers, and the command's exit codes (1 regression, 2 bad input, else 0)."""

from __future__ import annotations

import json
import shutil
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
    unproven_worsening,
)
from rig import runner
from rig.results import ResultsFile, read_json, rows_digests, write_json
from rig.testing import run_rig
from test_plans import find_plan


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


def write_run(directory, controllers: dict[str, np.ndarray], plan: str = "random", tolerance: float = 2.0,
              finished: bool = True, seed: int = 0, options: dict | None = None) -> None:
    """A run directory with these errors (X axis) per controller."""
    directory.mkdir(parents=True)
    options = runner.plan_options(plan, {"tolerance_um": tolerance} | (options or {}))
    spec = runner.RunSpec(plan, list(controllers), seed, options).stamped()
    spec.save(directory)
    targets = find_plan(plan).target_of(options, seed)  # the plan's own: rows of other targets are another run's
    with ResultsFile(directory / "results.csv") as results:
        for controller, errs in controllers.items():
            for i, e in enumerate(errs):
                t = targets["X", i] * 1e3
                results.append({"plan": plan, "controller": controller, "axis": "X", "index": i, "target_mm": t,
                                "encoder_mm": t, "reference_mm": t + float(e) * 1e-3, "error_um": float(e), "settle_time_s": 0.1,
                                "fine_tune_loops": 0, "pass": abs(e) <= tolerance, "tick": i})
    if finished:  # as the runner leaves it: every controller's entry and row count, sealed
        runner.write_extras(directory, spec, {c: {"stage_ticks": 1000} for c in controllers}
                            | {"_rows": {c: len(e) for c, e in controllers.items()}, "_wall_time_s": 1.0,
                               "_rows_sha256": rows_digests(directory)})


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("compare")
    write_run(root / "base", {"smc": errors(1.6, 800, seed=10), "smc-ft": errors(1.0, 800, seed=11)})
    write_run(root / "same", {"smc": errors(1.6, 800, seed=12), "smc-ft": errors(1.0, 800, seed=13)})
    write_run(root / "worse", {"smc-ft": errors(1.6, 800, seed=14)})
    write_run(root / "only-ft", {"smc-ft": errors(1.0, 800, seed=15)})
    write_run(root / "pid-only", {"pid": errors(1.6, 800, seed=17)})
    write_run(root / "other-plan", {"smc": errors(1.0, 800, seed=16)}, plan="fig11")
    write_run(root / "other-plan-too", {"smc": errors(1.0, 800, seed=18)}, plan="fig11")
    return root


def test_controllers_pair_by_name_by_position_or_as_asked(runs):
    same = compare_runs([runs / "base", runs / "same"])
    assert [(c["controller_a"], c["controller_b"]) for c in same] == [("smc", "smc"), ("smc-ft", "smc-ft")]
    asked = compare_runs([runs / "base", runs / "only-ft"], parse_pairs(["smc=smc-ft"]))
    assert [(c["controller"], c["verdict"]) for c in asked] == [("smc->smc-ft", IMPROVED)]
    assert parse_pairs(["smc=smc-ft", " smc = smc-ft"]) == {"smc": "smc-ft"}  # said twice, the same pair
    with pytest.raises(CompareError, match="--pair smc=smc and --pair smc=smc-ft: one pair per controller"):
        parse_pairs(["smc=smc", "smc=smc-ft"])  # the later would drop the earlier, and its verdict with it
    by_name = compare_runs([runs / "only-ft", runs / "other-plan", runs / "other-plan-too", runs / "worse"])
    assert [(c["run_b"], c["controller"], c["verdict"]) for c in by_name] == [
        ("other-plan-too", "smc", NO_CHANGE), ("worse", "smc-ft", REGRESSED)]
    with pytest.raises(CompareError, match="other-plan: no other run of its plan to compare with"):
        compare_runs([runs / "only-ft", runs / "other-plan", runs / "worse"])  # left out, a CI would never see it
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


def test_the_same_run_folder_twice_is_refused_however_it_is_named(runs, tmp_path, capsys):
    from tests.test_cli_inputs import rig_in_process

    link = tmp_path / "base-link"
    link.symlink_to(runs / "base")
    for again in (runs / "base", runs / ".." / runs.name / "base", link):
        with pytest.raises(CompareError, match="are the same run folder"):
            compare_runs([runs / "base", again])
    code, lines = rig_in_process(capsys, "compare", runs / "base", runs / "same", link)
    assert code == 2 and len(lines) == 1 and f"{runs / 'base'} and {link} are the same run folder" in lines[0], lines


def test_runs_of_another_stage_station_or_software_are_compared_with_a_caution(runs, tmp_path):
    stepper = tmp_path / "stepper"
    write_run(stepper, {"stepper": errors(1.0, 800, seed=20)})
    spec = runner.RunSpec.load(stepper)
    spec.station = {"name": "simulated VHX-6000 stepper stage", "simulated": True, "simulator_args": ["--stage", "stepper"]}
    spec.version = "0.0.9"
    extras = json.loads((stepper / "extras.json").read_text())
    spec.save(stepper)
    runner.write_extras(stepper, spec, extras | {"_params_version": "2026.12-stepper-2"})  # sealed to the new run.json
    dc = tmp_path / "only-ft"
    shutil.copytree(runs / "only-ft", dc)
    same = runner.RunSpec.load(dc)
    runner.write_extras(dc, same, runner.read_extras(dc, same) | {"_params_version": "2026.12-4"})
    (found,) = compare_runs([dc, stepper])
    assert found["controller"] == "smc-ft->stepper"
    notes = " | ".join(found["notes"])
    assert "only-ft was measured on a dc stage and stepper on a stepper stage" in notes
    assert "different stations: name not set vs simulated VHX-6000 stepper stage" in notes
    assert "simulator_args [] vs ['--stage', 'stepper']" in notes
    assert "different stagerig versions" in notes and "vs 0.0.9" in notes
    assert "different simulated-stage parameters versions: 2026.12-4 vs 2026.12-stepper-2" in notes
    alike = {n for c in compare_runs([runs / "base", runs / "same"]) for n in c["notes"]}
    assert {n for n in alike if "not significant at alpha" not in n} == set()  # alike (but for chance)


def test_a_worsening_too_few_targets_can_show_is_no_change_with_a_caution(capsys, tmp_path):
    """Every target failing in B, all in in A: with 2 targets each that is not significant at 0.01.
    'no change' (exit 0) would pass a CI gate on no evidence: the rig says so."""
    write_run(tmp_path / "a", {"smc": np.array([0.1, -0.2])})
    write_run(tmp_path / "b", {"smc": np.array([3.0, -4.0])})
    (found,) = compare_runs([tmp_path / "a", tmp_path / "b"])
    assert found["verdict"] == NO_CHANGE and found["failures_b"] == 2
    (note,) = found["notes"]
    assert "random a -> b smc X: % within and |mean| and std worse by at least the margin but not significant" in note
    assert "with 2 / 2 targets" in note
    from tests.test_cli_inputs import rig_in_process

    code, lines = rig_in_process(capsys, "compare", tmp_path / "a", tmp_path / "b", "--out", tmp_path / "cmp")
    told = (tmp_path / "cmp" / "compare.md").read_text()
    assert code == 0 and "Take care:" in told and "with 2 / 2 targets" in told, lines
    same = compare_errors(np.array([0.1, -0.2, 0.3]), np.array([0.2, -0.1, 0.3]))
    assert same["verdict"] == NO_CHANGE and unproven_worsening(same, 0.01) == []  # no worse by the margins: nothing to say


def test_compare_files_name_the_tolerance_the_runs_were_scored_at(tmp_path):
    from rig.compare import write_files

    write_run(tmp_path / "a", {"smc": errors(3.0, 400, seed=1)}, tolerance=5.0)
    write_run(tmp_path / "b", {"smc": errors(3.0, 400, seed=2)}, tolerance=5.0)
    write_files(compare_runs([tmp_path / "a", tmp_path / "b"]), tmp_path / "out")
    md = (tmp_path / "out" / "compare.md").read_text()
    assert "| % within +-5 um A -> B (p) |" in md and "dashed: +-5 um" in md
    assert "2 um" not in md
    assert "dashed: +-5 um" in (tmp_path / "out" / "compare.html").read_text()


def test_a_copy_of_a_run_is_compared_with_a_caution_that_it_is_one(runs, tmp_path):
    copy = tmp_path / "base-copy"
    shutil.copytree(runs / "base", copy)
    begun = runner.RunSpec.load(runs / "base").created
    for found in compare_runs([runs / "base", copy]):
        assert found["verdict"] == NO_CHANGE
        assert f"base and base-copy are copies of one run (begun {begun})" in " | ".join(found["notes"])
    assert not any("copies" in n for c in compare_runs([runs / "base", runs / "same"]) for n in c["notes"])


def test_a_run_whose_results_were_cut_is_refused_not_compared(runs, tmp_path):
    """Rows deleted from a finished controller (its failures, say) would make it look better."""
    cut = tmp_path / "cut"
    shutil.copytree(runs / "base", cut)
    compare_runs([runs / "only-ft", cut])  # all rows there: compared
    lines = (cut / "results.csv").read_text().splitlines(keepends=True)
    (cut / "results.csv").write_text("".join(lines[:701] + lines[801:]))  # the header and 700 of smc's 800 rows
    with pytest.raises(CompareError, match="smc finished with 800 rows and results.csv holds 700: the file was cut"):
        compare_runs([runs / "only-ft", cut])


def test_a_run_that_did_not_finish_is_refused_unless_partial(runs, tmp_path):
    """A candidate whose stage died after a few targets is no evidence of no change: refused, unless asked."""
    died = tmp_path / "died"
    write_run(died, {"smc": errors(1.6, 17, seed=30), "smc-ft": errors(1.0, 17, seed=31)}, finished=False)
    with pytest.raises(CompareError, match="died is not a finished run .*rig resume .*--partial"):
        compare_runs([runs / "base", died])
    found = compare_runs([runs / "base", died], partial=True)
    assert all("died is not a finished run: it compares what it holds" in c["notes"] for c in found)


def test_runs_of_another_seed_are_compared_with_a_caution(runs, tmp_path):
    write_run(tmp_path / "seed3", {"smc": errors(1.6, 800, seed=40), "smc-ft": errors(1.0, 800, seed=41)}, seed=3)
    for found in compare_runs([runs / "base", tmp_path / "seed3"]):
        assert "base and seed3 were measured with different seeds (0 vs 3): other targets on another simulated stage" \
            in found["notes"]


def test_a_folder_name_with_control_characters_is_shown_escaped(runs, tmp_path):
    forged = tmp_path / "B\x1b[31mRED\nrig: no regression"
    shutil.copytree(runs / "worse", forged)
    (found,) = compare_runs([runs / "only-ft", forged])
    assert found["run_b"] == "B\\x1b[31mRED\\nrig: no regression"
    assert not any(c in note for note in found["notes"] for c in "\x1b\n")


def test_a_controller_or_axis_no_comparison_covers_is_said(tmp_path):
    """A baseline's controller without a counterpart in the candidate, or one a --pair leaves out, is
    not in the verdict (a regression there would go unseen): each comparison says so."""
    write_run(tmp_path / "a", {"smc": errors(1.6, 400, seed=1), "smc-ft": errors(1.0, 400, seed=2)})
    write_run(tmp_path / "b", {"smc": errors(1.6, 400, seed=3)})
    (found,) = compare_runs([tmp_path / "a", tmp_path / "b"])
    assert "smc-ft of a: not compared (the other run has none of that name)" in " | ".join(found["notes"])
    write_run(tmp_path / "c", {"smc": errors(3.0, 400, seed=4), "smc-ft": errors(1.0, 400, seed=5)})
    (found,) = compare_runs([tmp_path / "a", tmp_path / "c"], {"smc-ft": "smc-ft"})
    notes = " | ".join(found["notes"])
    assert "smc of a: not compared (no --pair names it)" in notes and "smc of c: not compared" in notes
    assert not any("not compared" in n for c in compare_runs([tmp_path / "a", tmp_path / "c"]) for n in c["notes"])


def test_runs_read_at_another_telemetry_rate_are_compared_with_a_caution(runs, tmp_path):
    """The reference is read from the telemetry frames: another rate reads it at other ticks."""
    write_run(tmp_path / "rate", {"smc": errors(1.6, 800, seed=12), "smc-ft": errors(1.0, 800, seed=13)},
              options={"telemetry_divider": 7})
    for found in compare_runs([runs / "base", tmp_path / "rate"]):
        assert "differ in plan options: telemetry_divider 490 vs 7" in " | ".join(found["notes"])


def test_more_failures_in_b_than_the_margin_can_show_are_said(tmp_path):
    """One target out of tolerance among 300 is under the 1-point margin: 'no change', but B's own
    run fails its limits (smc-ft: every target within) where A's passed: the comparison says so."""
    a = np.random.default_rng(1).normal(0, 0.6, 300).clip(-1.9, 1.9)
    b = a.copy()
    b[7] = 5.0
    write_run(tmp_path / "a", {"smc-ft": a}, options={"count": 300})  # every target scored: a passes
    write_run(tmp_path / "b", {"smc-ft": b}, options={"count": 300})
    (found,) = compare_runs([tmp_path / "a", tmp_path / "b"])
    assert found["verdict"] == NO_CHANGE and (found["failures_a"], found["failures_b"]) == (0, 1)
    assert "smc-ft of b fails its spec limits where smc-ft of a passed them (0 -> 1 targets out of tolerance)" \
        in " | ".join(found["notes"])


def test_rows_a_real_stage_resume_scored_unchecked_are_said(tmp_path):
    write_run(tmp_path / "a", {"smc": errors(1.6, 400, seed=1)})
    write_run(tmp_path / "b", {"smc": errors(1.6, 400, seed=2)})
    extras = json.loads((tmp_path / "b" / "extras.json").read_text())
    runner.write_extras(tmp_path / "b", runner.RunSpec.load(tmp_path / "b"), extras | {"_unchecked": {"smc": 41}})
    (found,) = compare_runs([tmp_path / "a", tmp_path / "b"])
    assert "b was resumed on a real stage: 41 of smc rows measured before the interruption" in " | ".join(found["notes"])

"""Run directories: outcomes, one tolerance everywhere, untrustworthy files refused, unique
default folders, run.json stamped; and (with the simulated stage) SIGTERM acting like Ctrl-C
and controller gains set from the command line."""

from __future__ import annotations

import datetime as dt
import json
import shutil
import os
import signal
import subprocess
import threading
from pathlib import Path
from importlib import metadata

import can
import pandas as pd
import pytest

from drivers import protocol
from rig import runner
from rig.report import verdict_line
from rig.results import ResultsFile, RunDirectoryError, RunFolderLock, read_results, rows_digests, write_json
from rig.testing import ROOT, run_rig, start_rig, wait_for_rows
from test_plans import find_plan
from test_plans.scoring import error_stats
from tests.test_cli_inputs import rig_in_process

ERRORS = [0.1, -0.4, 0.9, 1.5, -2.5]  # um: 1 outside 2 um, 3 outside 0.3 um


def random_run_dir(path, errors=ERRORS, tolerance=2.0, controllers=("smc-ft",), finished=("smc-ft",), station=None):
    """A run folder of the random plan as the runner leaves it, without a stage."""
    options = runner.plan_options("random", {"count": len(errors), "tolerance_um": tolerance})
    spec = runner.RunSpec("random", list(controllers), 0, options, station or {}).stamped()
    path.mkdir(exist_ok=True)
    spec.save(path)
    targets = find_plan("random").target_of(options, 0)  # the plan's own: rows of other targets are another run's
    with ResultsFile(path / "results.csv") as results:
        for controller in controllers:
            for i, e in enumerate(errors):
                t = targets["X", i] * 1e3
                results.append({"plan": "random", "controller": controller, "axis": "X", "index": i,
                                "target_mm": t, "encoder_mm": t, "reference_mm": t + e * 1e-3,
                                "error_um": e, "settle_time_s": 0.1, "fine_tune_loops": 0,
                                "pass": abs(e) <= tolerance, "tick": 100 * i})
    digests = rows_digests(path)
    runner.write_extras(path, spec, {c: {"stage_ticks": 1000} for c in finished}
                        | {"_rows": {c: len(errors) for c in finished}, "_wall_time_s": 1.0,
                           "_rows_sha256": {c: digests[c] for c in finished}})
    return path


def rewrite_extras(path: Path, extras: dict) -> None:
    """extras.json replaced by `extras`, sealed as the rig seals it."""
    runner.write_extras(path, runner.RunSpec.load(path), extras)


def report(capsys, path) -> tuple[int, dict]:
    code, _ = rig_in_process(capsys, "report", path)
    return code, json.loads((path / "summary.json").read_text())


# outcomes

def test_a_complete_run_passes_or_fails_by_its_limits(capsys, tmp_path):
    code, summary = report(capsys, random_run_dir(tmp_path / "a", errors=[0.1, -0.4, 1.9]))
    assert (code, summary["outcome"], summary["verdict"]) == (0, "pass", "pass")
    code, summary = report(capsys, random_run_dir(tmp_path / "b"))
    assert (code, summary["outcome"]) == (1, "fail")


def test_a_half_written_run_is_incomplete_not_failed(capsys, tmp_path):
    path = random_run_dir(tmp_path / "a", controllers=("pid", "smc-ft"), finished=("pid",))
    code, summary = report(capsys, path)
    assert (code, summary["outcome"], summary["complete"]) == (4, "incomplete", False)
    assert summary["targets_recorded"] == {"pid": 5, "smc-ft": 5}
    assert (path / "report.md").read_text().startswith("# random: INCOMPLETE")


def test_an_aborted_run_says_so_and_why(capsys, tmp_path):
    path = random_run_dir(tmp_path / "a", finished=())
    rewrite_extras(path, {"_aborted": {"reason": "StageDied: plant-sim was killed", "at": "now"}})
    code, summary = report(capsys, path)
    assert (code, summary["outcome"], summary["aborted"]) == (4, "aborted", "StageDied: plant-sim was killed")
    assert capsys.readouterr().out == ""  # (the report went to stdout in rig_in_process's capture already)


def test_a_plan_that_scored_nothing_never_passes(capsys, tmp_path):
    path = random_run_dir(tmp_path / "a", errors=[0.1])
    (path / "results.csv").unlink()  # finished, but no target was recorded
    rewrite_extras(path, {"smc-ft": {"stage_ticks": 1000}, "_rows": {"smc-ft": 0}, "_rows_sha256": {"smc-ft": ""}})
    code, summary = report(capsys, path)
    assert (code, summary["outcome"]) == (1, "fail")


# one tolerance for the rows, the statistics and the verdict

def test_the_tolerance_option_scores_rows_statistics_and_verdict_alike(capsys, tmp_path):
    path = random_run_dir(tmp_path / "a", tolerance=0.3)
    code, summary = report(capsys, path)
    rows = read_results(path)
    failed_rows = int((~rows["pass"]).sum())
    assert failed_rows == 4
    assert len(summary["controllers"]["smc-ft"]["X"]["failures"]) == failed_rows
    assert summary["controllers"]["smc-ft"]["X"]["tolerance_um"] == 0.3
    assert (code, summary["outcome"]) == (1, "fail")
    assert error_stats(ERRORS, 0.3)["within_tol"] == 1 and error_stats(ERRORS)["within_tol"] == 4
    report_md = (path / "report.md").read_text()
    assert report_md.startswith("# random: FAIL (spec, +-0.3 um)") and "| spec (+-0.3 um) |" in report_md
    assert "+-2 um of the reference" not in report_md  # the paper's band is named as the paper's only
    assert verdict_line(summary).startswith("random: spec fail at +-0.3 um (")


def test_telemetry_the_run_lost_is_said_in_the_summary_and_the_report(capsys, tmp_path):
    path = random_run_dir(tmp_path / "a")
    extras = json.loads((path / "extras.json").read_text())
    counters = {"frames": 90_000, "crc_errors": 0, "bytes_discarded": 0, "frames_lost": 7574, "ticks_rejected": 0}
    rewrite_extras(path, extras | {"_telemetry": {"smc-ft": counters}})
    code, summary = report(capsys, path)
    assert summary["telemetry"] == {"smc-ft": counters}
    assert "**telemetry incomplete (smc-ft: 7574 frames lost in sequence gaps, 0 damaged, 0 out of order, of 97574 " \
           "sent)" in (path / "report.md").read_text()
    clean = random_run_dir(tmp_path / "b")
    extras = json.loads((clean / "extras.json").read_text())
    rewrite_extras(clean, extras | {"_telemetry": {"smc-ft": counters | {"frames_lost": 0}}})
    clean_code, clean_summary = report(capsys, clean)
    assert "telemetry incomplete" not in (clean / "report.md").read_text()
    assert (code, summary["verdict"]) == (clean_code, clean_summary["verdict"])  # scored from the frames that came


def test_a_resume_on_another_station_is_refused(capsys, tmp_path):
    from rig.station import Station

    def station(name: str) -> Path:
        path = tmp_path / f"{name}.toml"
        path.write_text(f'name = "{name}"\n[can]\ninterface = "slcan"\nchannel = "/dev/rig-no-such-adapter"\n'
                        '[telemetry]\nport = "/dev/rig-no-such-port"\n')
        return path

    run = random_run_dir(tmp_path / "run", finished=(), station=Station.load(station("bench-A")).describe())
    code, lines = rig_in_process(capsys, "resume", run, "--station", station("bench-B"), "--rerun", "off")
    assert code == 2 and len(lines) == 1 and "was measured on station 'bench-A'" in lines[0], lines
    code, lines = rig_in_process(capsys, "resume", run, "--rerun", "off")  # the simulated stage is another station too
    assert code == 2 and len(lines) == 1 and "--station" in lines[0], lines


# files that cannot be trusted

CORRUPT = {
    "run.json not JSON": ("run.json", '{"plan": "random", '),
    "run.json not an object": ("run.json", "[1, 2]"),
    "run.json unknown plan": ("run.json", '{"plan": "x", "controllers": ["pid"], "seed": 0, "options": {}, "station": {}}'),
    "run.json bad option": ("run.json", '{"plan": "random", "controllers": ["pid"], "seed": 0, "options": {"count": -1}, "station": {}}'),
    "run.json bad seed": ("run.json", '{"plan": "random", "controllers": ["pid"], "seed": "zero", "options": {}, "station": {}}'),
    "results.csv garbage": ("results.csv", "\x00\x01 not a csv\n"),
    "results.csv bad middle row": ("results.csv", None),
    "extras.json not JSON": ("extras.json", "{"),
    "extras.json wrong shape": ("extras.json", '{"smc-ft": 3}'),
    "extras.json unscorable": ("extras.json", '{"smc-ft": {"stage_ticks": "many"}}'),
}


@pytest.mark.parametrize("command", ["report", "resume"])
@pytest.mark.parametrize("name, text", CORRUPT.values(), ids=CORRUPT)
def test_corrupt_run_files_are_one_line_and_exit_2(capsys, tmp_path, command, name, text):
    path = random_run_dir(tmp_path / "a")
    if text is None:  # a row in the middle whose index is not a number
        lines = (path / "results.csv").read_text().splitlines(keepends=True)
        lines[2] = lines[2].replace(",0.1,", ",zz,", 1).replace("random,smc-ft,X,1,", "random,smc-ft,X,zz,", 1)
        text = "".join(lines)
    (path / name).write_text(text)
    before = {p.name: p.read_bytes() for p in path.iterdir()}
    code, lines = rig_in_process(capsys, command, path, *(["--rerun", "off"] if command == "resume" else []))
    assert code == 2 and len(lines) == 1 and name in lines[0], lines
    assert {p.name: p.read_bytes() for p in path.iterdir() if p.name in before} == before  # nothing overwritten


def test_a_torn_last_row_is_cut_before_appending(tmp_path):
    random_run_dir(tmp_path, errors=[0.1, 0.2])
    with open(tmp_path / "results.csv", "a") as f:
        f.write("random,smc-ft,X,2,,0.16")  # the crash in the middle of a row
    with ResultsFile(tmp_path / "results.csv") as results:
        results.append({"plan": "random", "controller": "smc-ft", "axis": "X", "index": 2, "target_mm": 2.0, "reference_mm": 2.0003, "error_um": 0.3, "pass": True,
                        "tick": 3})
    assert read_results(tmp_path)["index"].tolist() == [0, 1, 2]


def test_a_results_file_of_something_else_is_refused(tmp_path):
    (tmp_path / "results.csv").write_text("a,b\n1,2\n")
    with pytest.raises(RunDirectoryError, match="not a results file"):
        read_results(tmp_path)


# folders tampered with, cut short or shared

def test_a_hand_edited_error_is_refused_naming_its_row(capsys, tmp_path):
    path = random_run_dir(tmp_path / "a", errors=[0.1, -0.06, 0.2])
    lines = (path / "results.csv").read_text().splitlines(keepends=True)
    lines[2] = lines[2].replace(",-0.06,", ",50.0,")  # target 1 mm, reference 0.99994 mm: -0.06 um, not 50
    (path / "results.csv").write_text("".join(lines))
    code, err = rig_in_process(capsys, "report", path)
    assert code == 2 and len(err) == 1 and "line 3" in err[0] and "error_um 50.0" in err[0], err


def test_errors_written_rounded_are_not_taken_for_edits(tmp_path):
    with ResultsFile(tmp_path / "results.csv") as results:  # what the plans write: error from the unrounded mm
        for i, (target_m, reference_m) in enumerate([(0.0123456789, 0.0123456781), (0.0999999994, 0.1000000005)]):
            results.append({"plan": "random", "controller": "pid", "axis": "X", "index": i, "target_mm": target_m * 1e3,
                            "reference_mm": reference_m * 1e3, "error_um": (reference_m - target_m) * 1e6, "pass": True, "tick": i})
    assert len(read_results(tmp_path)) == 2


def test_a_duplicated_row_is_refused(capsys, tmp_path):
    path = random_run_dir(tmp_path / "a")
    lines = (path / "results.csv").read_text().splitlines(keepends=True)
    (path / "results.csv").write_text("".join(lines[:3] + lines[2:]))
    code, err = rig_in_process(capsys, "report", path)
    assert code == 2 and len(err) == 1 and "smc-ft X target 1 is recorded twice" in err[0], err


def test_a_finished_controller_whose_rows_were_cut_is_not_finished(capsys, tmp_path):
    path = random_run_dir(tmp_path / "a", errors=[0.1, -0.4, 1.9])
    text = (path / "results.csv").read_text()
    (path / "results.csv").write_text(text[:-15])  # the last row torn off
    code, summary = report(capsys, path)
    assert (code, summary["outcome"], summary["targets_recorded"]) == (4, "incomplete", {"smc-ft": 2})
    # and resume measures the cut target again: test_resume_measures_again_the_row_cut_off_a_finished_run


def test_run_json_edited_after_the_run_began_is_refused(capsys, tmp_path):
    path = random_run_dir(tmp_path / "a")
    run = json.loads((path / "run.json").read_text())
    write_json(path / "run.json", run | {"seed": 2})
    for command in (["report"], ["resume", "--rerun", "off"]):
        code, err = rig_in_process(capsys, *command, path)
        assert code == 2 and len(err) == 1 and "run.json was changed after the run began" in err[0], err
    (path / "run.sha256").unlink()
    code, err = rig_in_process(capsys, "report", path)
    assert code == 2 and len(err) == 1 and "run.sha256" in err[0], err


@pytest.mark.parametrize("command", [["report"], ["resume", "--rerun", "off"], ["run", "random", "-o", "count=5", "--out"]])
def test_a_folder_another_rig_works_in_is_refused(capsys, tmp_path, command):

    path = random_run_dir(tmp_path / "a", finished=())
    before = {p.name: p.read_bytes() for p in path.iterdir()}
    with RunFolderLock(path):
        code, err = rig_in_process(capsys, *command, path, *(["--rerun", "off"] if command[0] == "run" else []))
    assert code == 2 and len(err) == 1 and f"{path} is in use by another rig (pid {os.getpid()})" in err[0], err
    assert {p.name: p.read_bytes() for p in path.iterdir() if p.name in before} == before  # nothing written
    with RunFolderLock(path):  # and let go of once the other rig is done
        pass


def test_a_folder_no_rig_works_in_keeps_no_lock_file(capsys, tmp_path):
    path = random_run_dir(tmp_path / "a", errors=[0.1, -0.4, 1.9])
    code, _ = rig_in_process(capsys, "report", path)
    assert code == 0 and not (path / "rig.lock").exists()
    (path / "rig.lock").write_text("12345\n")  # left by a rig killed hard: no flock on it any more
    with RunFolderLock(path):
        assert (path / "rig.lock").read_text() == f"{os.getpid()}\n"
    assert not (path / "rig.lock").exists()


def test_a_rig_that_opened_the_lock_file_as_its_holder_removed_it_locks_the_new_one(tmp_path, monkeypatch):
    import fcntl

    from rig import results

    first = RunFolderLock(tmp_path).__enter__()
    real_flock, waited = fcntl.flock, []

    def flock_after_the_holder_is_done(fd, how):  # the holder finishes between our open and our flock
        if not waited:
            waited.append(True)
            first.__exit__(None, None, None)
        return real_flock(fd, how)

    monkeypatch.setattr(results.fcntl, "flock", flock_after_the_holder_is_done)
    with RunFolderLock(tmp_path):
        assert (tmp_path / "rig.lock").exists()  # the one at the path is held, not an unlinked one
        monkeypatch.setattr(results.fcntl, "flock", real_flock)
        with pytest.raises(RunDirectoryError, match="in use by another rig"):
            RunFolderLock(tmp_path).__enter__()


# folders

def test_default_folders_started_in_the_same_second_are_distinct(tmp_path):
    made, start = [], threading.Barrier(8)

    def claim():
        start.wait()
        made.append(runner.new_run_directory(tmp_path, "random"))

    threads = [threading.Thread(target=claim) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(set(made)) == 8 and all(p.is_dir() and not any(p.iterdir()) for p in made)


def test_run_json_says_when_and_with_what_it_was_run(tmp_path):
    spec = runner.RunSpec("random", ["pid"], 3, runner.plan_options("random", {"count": 2}))
    directory, _, fresh = runner.claim_run_directory(tmp_path / "new", spec)
    saved = json.loads((directory / "run.json").read_text())
    assert fresh and saved["seed"] == 3
    assert abs(dt.datetime.fromisoformat(saved["created"]) - dt.datetime.now().astimezone()) < dt.timedelta(minutes=1)
    assert saved["version"] == metadata.version("stagerig")
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    assert saved["git_revision"].split("+")[0] == head
    assert runner.RunSpec.load(directory).created == saved["created"]


def test_the_same_run_in_its_folder_is_continued_not_refused(tmp_path):
    spec = runner.RunSpec("random", ["pid"], 3, runner.plan_options("random", {"count": 2}))
    directory, first, _ = runner.claim_run_directory(tmp_path / "r", spec)
    again, held, fresh = runner.claim_run_directory(tmp_path / "r", spec)
    assert again == directory and not fresh and held.created == first.created


# with the simulated stage

@pytest.mark.e2e
def test_sigterm_stops_like_ctrl_c_and_the_run_is_aborted_then_resumed(capsys, tmp_path):
    out = tmp_path / "cut"
    proc = start_rig("run", "random", "-o", "count=25", "--controller", "smc-ft", "--seed", "7", "--out", str(out),
                     "--rerun", "off")
    wait_for_rows(proc, out, 3)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and "SIGTERM" in err and "the stage was stopped" in err and f"rig resume {out}" in err
    assert "Traceback" not in err
    kept = pd.read_csv(out / "results.csv")
    assert 3 <= len(kept) < 25
    code, summary = report(capsys, out)
    assert (code, summary["outcome"], summary["aborted"]) == (4, "aborted", "terminated (SIGTERM)")
    assert summary["resumed"] == []
    done = run_rig("resume", str(out), "--rerun", "off")
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] in ("pass", "fail") and summary["aborted"] is None
    assert [s["version"] for s in summary["resumed"]] == [metadata.version("stagerig")]  # what measured the rest
    assert pd.read_csv(out / "results.csv").iloc[: len(kept)].equals(kept)


@pytest.mark.e2e
def test_gains_and_profile_from_the_command_line_reach_the_stage_and_the_summary(tmp_path):
    out = tmp_path / "gains"
    gains = ["-o", "smc.p1=1.0", "-o", "smc.p2=0.0077", "-o", "smc.mu=1.1", "-o", "smc.d=2e-5",
             "-o", "profile.accel=0.3", "-o", "profile.vmax=0.02"]
    done = run_rig("run", "random", "-o", "count=3", "--controller", "smc-ft", *gains, "-o", "tolerance_um=0.01",
               "--rerun", "off", "--out", str(out))
    assert done.returncode == 1, done.stderr  # nothing lands within 10 nm: the verdict follows the tolerance
    summary = json.loads((out / "summary.json").read_text())
    assert summary["gains"] == {"smc": {"p1": 1.0, "p2": 0.0077, "mu": 1.1, "d": 2e-5}, "profile": {"accel": 0.3, "vmax": 0.02}}
    assert json.loads((out / "run.json").read_text())["options"]["smc.mu"] == 1.1
    rows = pd.read_csv(out / "results.csv")
    assert len(summary["controllers"]["smc-ft"]["X"]["failures"]) == int((~rows["pass"]).sum()) == 3
    sent = [protocol.decode(f, scaling=True) for f in can.LogReader(str(out / "can-smc-ft.asc")) if not f.is_rx]
    smc = {(protocol.AXES[s["axis"]], protocol.SMC_PARAMS[s["param"]]): s["value"] for m, s in sent if m.name == "SMC_PARAM"}
    profiles = {protocol.AXES[s["axis"]]: (s["accel"], s["vmax"]) for m, s in sent if m.name == "PROFILE"}
    assert smc[("X", "mu")] == pytest.approx(1.1) and smc[("Y", "d")] == pytest.approx(2e-5)  # float32 on the wire
    assert profiles == {"X": pytest.approx((0.3, 0.02)), "Y": pytest.approx((0.3, 0.02))}


@pytest.mark.e2e
def test_resume_measures_again_the_row_cut_off_a_finished_run(tmp_path):
    out = tmp_path / "cut"
    done = run_rig("run", "random", "-o", "count=3", "--controller", "smc-ft", "--seed", "2", "--rerun", "off", "--out", str(out))
    assert done.returncode == 0, done.stderr
    kept = pd.read_csv(out / "results.csv")
    (out / "results.csv").write_text((out / "results.csv").read_text()[:-15])
    done = run_rig("resume", str(out), "--rerun", "off")
    assert done.returncode == 0, done.stderr
    again = pd.read_csv(out / "results.csv")
    assert again["index"].tolist() == [0, 1, 2] and again.iloc[:2].equals(kept.iloc[:2])  # target 2 measured again
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and summary["targets_recorded"] == {"smc-ft": 3}


# a resume adds rows only to rows of its own stage

def _run_random(out: Path, seed: int, *extra: str) -> Path:
    done = run_rig("run", "random", "-o", "count=3", "--controller", "smc-ft", "--seed", str(seed), "--rerun", "off",
                   "--out", str(out), *extra)
    assert done.returncode == 0, done.stderr
    return out


def _unfinished(path: Path, rows: list[str], **extras) -> Path:
    """The folder with these results.csv rows and its controller not finished (as an interrupted run leaves it)."""
    header = (path / "results.csv").read_text().splitlines(keepends=True)[0]
    (path / "results.csv").write_text(header + "".join(rows))
    rewrite_extras(path, {k: v for k, v in json.loads((path / "extras.json").read_text()).items()
                          if k not in ("smc-ft", "_rows", "_rows_sha256")} | extras)
    return path


@pytest.mark.e2e
def test_a_resume_refuses_rows_another_stage_measured(tmp_path):
    """The same targets (seed, plan, options), measured on a stage of other friction: only a replay can tell."""
    mine = _run_random(tmp_path / "mine", 2)
    other = _run_random(tmp_path / "rougher", 2, '--plant-sim-arg=--params-json={"friction.Fc": 1.6}')
    lines = (other / "results.csv").read_text().splitlines(keepends=True)
    mixed = _unfinished(mine, lines[1:3])  # folders mixed up: the rougher stage's first rows in this run
    done = run_rig("resume", str(mixed), "--rerun", "off")
    err = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(err) == 1 and "smc-ft X target 0 replayed gives encoder_mm" in err[0], done.stderr
    assert "measured on another stage" in err[0]
    assert (mixed / "results.csv").read_text().splitlines(keepends=True) == lines[:3]  # nothing added


@pytest.mark.e2e
def test_a_finished_runs_rows_replaced_by_another_runs_are_refused(tmp_path):
    """The same targets (seed, plan, options), rows consistent in themselves, measured on a stage of
    other friction: a results.csv copied in from that run is seen by the digest extras.json keeps."""
    mine = _run_random(tmp_path / "mine", 2)
    other = _run_random(tmp_path / "rougher", 2, '--plant-sim-arg=--params-json={"friction.Fc": 1.6}')
    assert (mine / "results.csv").read_bytes() != (other / "results.csv").read_bytes()
    shutil.copy(other / "results.csv", mine / "results.csv")
    for command in ("report", "resume"):
        done = run_rig(command, str(mine), "--rerun", "off") if command == "resume" else run_rig(command, str(mine))
        err = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(err) == 1, done.stderr
        assert "the smc-ft rows are not the ones it finished with" in err[0], done.stderr


@pytest.mark.e2e
def test_a_resume_refuses_rows_of_another_seed_before_it_starts(tmp_path):
    mine, other = _run_random(tmp_path / "seed2", 2), _run_random(tmp_path / "seed3", 3)
    lines = (other / "results.csv").read_text().splitlines(keepends=True)
    mixed = _unfinished(mine, lines[1:3])  # folders mixed up: seed 3's first rows in a seed 2 run
    done = run_rig("resume", str(mixed), "--rerun", "off")
    err = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(err) == 1 and "X target 0 is" in err[0] and "another run's" in err[0], done.stderr
    assert (mixed / "results.csv").read_text().splitlines(keepends=True) == lines[:3]  # nothing added


@pytest.mark.e2e
def test_a_resume_on_another_model_version_is_refused(tmp_path):
    out = _run_random(tmp_path / "old", 2)
    lines = (out / "results.csv").read_text().splitlines(keepends=True)
    _unfinished(out, lines[1:3], _params_version="2025.01-1")  # a folder from an older stagerig
    done = run_rig("resume", str(out), "--rerun", "off")
    assert done.returncode == 2 and "measured on simulated-stage parameters 2025.01-1" in done.stderr, done.stderr
    assert (out / "results.csv").read_text().splitlines(keepends=True) == lines[:3]


def test_a_resume_with_nothing_left_is_no_session(capsys, tmp_path):
    path = random_run_dir(tmp_path / "done")
    code, err = rig_in_process(capsys, "resume", path, "--rerun", "off")
    assert code in (0, 1), err
    assert "_sessions" not in json.loads((path / "extras.json").read_text())


def test_a_resume_session_is_in_extras_json_before_it_measures(capsys, tmp_path, monkeypatch):
    """A session killed hard (SIGKILL, the power) leaves the rows it measured in results.csv: the
    session that measured them is on disk from its start, not only once a controller finishes."""
    path = random_run_dir(tmp_path / "run", finished=())
    on_disk = []

    def measuring(spec, station, directory, *args):
        on_disk.append(json.loads((Path(directory) / "extras.json").read_text()).get("_sessions"))
        raise KeyboardInterrupt  # (then it measured nothing: the session is taken out again)

    monkeypatch.setattr(runner, "_run", measuring)
    rig_in_process(capsys, "resume", path, "--rerun", "off")
    assert [[s["version"] for s in sessions] for sessions in on_disk] == [[metadata.version("stagerig")]]
    assert "_sessions" not in json.loads((path / "extras.json").read_text())


@pytest.mark.e2e
def test_a_resume_of_a_run_killed_before_its_first_row_is_a_session(tmp_path):
    """Killed before a row (results.csv holds its header only, no extras.json): every row is the resume's,
    measured by its software, not by the one run.json names."""
    path = random_run_dir(tmp_path / "run", errors=[0.1, -0.2, 0.3])
    (path / "results.csv").write_text((path / "results.csv").read_text().splitlines(keepends=True)[0])
    (path / "extras.json").unlink()
    done = run_rig("resume", str(path), "--rerun", "off")
    assert done.returncode in (0, 1), done.stderr
    summary = json.loads((path / "summary.json").read_text())
    assert summary["complete"] and [s["version"] for s in summary["resumed"]] == [metadata.version("stagerig")]


def test_a_resume_on_a_simulated_station_of_other_arguments_is_refused(capsys, tmp_path):
    """The simulated stage's arguments make the stage (its parameters, a --unit's, its faults): a
    resume given a station file without them would measure the rest on another stage."""
    args = ["--params-json", '{"firmware.fine_tune_max_loops":0}']
    path = random_run_dir(tmp_path / "run", finished=(), station={"name": "simulated", "simulated": True,
                                                                  "simulator_args": args})
    dc = tmp_path / "dc.toml"
    dc.write_text('name = "simulated"\n[simulator]\nstage = "dc"\n')
    code, lines = rig_in_process(capsys, "resume", path, "--station", dc, "--rerun", "off")
    assert code == 2 and len(lines) == 1 and "measured with plant-sim arguments" in lines[0], lines
    assert "finish the run on the station it began on" in lines[0]
    assert "_sessions" not in json.loads((path / "extras.json").read_text())  # nothing ran


def test_a_finished_folder_of_another_model_version_is_not_reported_as_todays(capsys, tmp_path):
    """A CI job with a fixed --out, after the stage model changed: last week's rows are not today's verdict."""
    path = random_run_dir(tmp_path / "old")
    extras = json.loads((path / "extras.json").read_text())
    rewrite_extras(path, extras | {"_params_version": "2025.01-1"})
    code, lines = rig_in_process(capsys, "resume", path, "--rerun", "off")  # (rig run --out continues it the same way)
    assert code == 2 and len(lines) == 1 and "measured on simulated-stage parameters 2025.01-1" in lines[0], lines
    assert not (path / "summary.json").exists()  # no verdict of it


def _sealed(path: Path) -> Path:
    """The folder's extras.json as the rig writes it: bound to its run and to its content."""
    spec = runner.RunSpec.load(path)
    runner.write_extras(path, spec, runner.read_extras(path, spec))
    return path


def test_a_hand_edited_measurement_in_extras_json_is_refused(capsys, tmp_path):
    path = _sealed(random_run_dir(tmp_path / "run", errors=[0.1, -0.2]))
    assert report(capsys, path)[0] == 0  # sealed, and read as it was written: a pass
    extras = json.loads((path / "extras.json").read_text())
    extras["smc-ft"]["stage_ticks"] = 1001
    write_json(path / "extras.json", extras)
    code, lines = rig_in_process(capsys, "report", path)
    assert code == 2 and len(lines) == 1 and "extras.json was changed after the rig wrote it" in lines[0], lines


def test_extras_json_stripped_of_its_seal_or_of_a_rows_digest_is_refused(capsys, tmp_path):
    path = random_run_dir(tmp_path / "run", errors=[0.1, -0.2])
    extras = json.loads((path / "extras.json").read_text())
    write_json(path / "extras.json", {k: v for k, v in extras.items() if k not in runner.SEAL})
    code, lines = rig_in_process(capsys, "report", path)
    assert code == 2 and len(lines) == 1 and "extras.json has lost its seal" in lines[0], lines
    rewrite_extras(path, {k: v for k, v in extras.items() if k != "_rows_sha256"})  # sealed again, without it
    code, lines = rig_in_process(capsys, "report", path)
    assert code == 2 and len(lines) == 1 and "the digest of the rows it finished with is not there" in lines[0], lines
    assert not (path / "summary.json").exists()


def test_a_run_sha256_cut_to_its_first_digest_is_refused(capsys, tmp_path):
    """One line is what a rig from before the seal wrote; cut to it, it would excuse an unsealed extras.json."""
    path = random_run_dir(tmp_path / "run", errors=[0.1, -0.2])
    (path / "run.sha256").write_text((path / "run.sha256").read_text().splitlines()[0] + "\n")
    for command in ("report", "resume"):
        code, lines = rig_in_process(capsys, command, path, *(["--rerun", "off"] if command == "resume" else []))
        assert code == 2 and len(lines) == 1 and "run.sha256 holds one digest where the rig writes two" in lines[0], lines


def test_extras_json_of_another_run_is_refused(capsys, tmp_path):
    mine = _sealed(random_run_dir(tmp_path / "mine", errors=[0.1, -0.2]))
    theirs = _sealed(random_run_dir(tmp_path / "theirs", errors=[0.1, -0.2], tolerance=3.0))
    (mine / "extras.json").write_bytes((theirs / "extras.json").read_bytes())
    code, lines = rig_in_process(capsys, "report", mine)
    assert code == 2 and len(lines) == 1 and "extras.json is another run's" in lines[0], lines


def test_rows_of_another_seed_in_results_csv_are_refused(capsys, tmp_path):
    """The rows' own arithmetic holds, but their targets are not the plan's with this run's seed."""
    path = random_run_dir(tmp_path / "run", errors=[0.1, -0.2, 0.3])
    spec = runner.RunSpec.load(path)
    seed1 = find_plan("random").target_of(spec.options, 1)
    rows = pd.read_csv(path / "results.csv")
    rows["target_mm"] = [seed1["X", i] * 1e3 for i in rows["index"]]
    rows["encoder_mm"] = rows["target_mm"]
    rows["reference_mm"] = rows["target_mm"] + rows["error_um"] * 1e-3
    rows.to_csv(path / "results.csv", index=False)
    code, lines = rig_in_process(capsys, "report", path)
    assert code == 2 and len(lines) == 1 and "X target 0 is" in lines[0], lines
    assert "plan random with seed 0 and the run's options has" in lines[0] and "the rows are another run's" in lines[0]


@pytest.mark.parametrize("error, said", [(2.5, "True"), (0.1, "False")])
def test_a_pass_its_error_and_tolerance_do_not_give_is_refused(capsys, tmp_path, error, said):
    """The verdict is scored from error_um; a results.csv whose pass says otherwise is not handed on."""
    path = random_run_dir(tmp_path / "run", errors=[0.1, -0.2, error])
    text = (path / "results.csv").read_text().splitlines(keepends=True)
    row = text[3].split(",")
    column = text[0].strip().split(",").index("pass")
    assert row[column] != said
    row[column] = said
    text[3] = ",".join(row)
    (path / "results.csv").write_text("".join(text))
    code, lines = rig_in_process(capsys, "report", path)
    assert code == 2 and len(lines) == 1 and "line 4: pass is" in lines[0] and "the row was changed" in lines[0], lines


def test_a_simulated_station_run_with_added_arguments_resumes_with_or_without_its_station(capsys, tmp_path):
    """A station file's simulated stage, and what the run added to it (--plant-sim-arg, a --unit): run.json
    has all of it, so `rig resume DIR` needs nothing more, and the station file given again is the same station."""
    args = ["--stage", "dc", "--params-json", '{"friction.Fc":1.3}']
    path = random_run_dir(tmp_path / "run", errors=[0.1, -0.2],
                          station={"name": "sim dc bench", "simulated": True, "simulator_args": args})
    station = tmp_path / "simdc.toml"
    station.write_text('name = "sim dc bench"\n[simulator]\nstage = "dc"\n')
    for given in ([], ["--station", station]):
        code, lines = rig_in_process(capsys, "resume", path, *given, "--rerun", "off")
        assert code == 0, (given, lines)
    station.write_text('name = "sim dc bench"\n[simulator]\nstage = "stepper"\n')
    code, lines = rig_in_process(capsys, "resume", path, "--station", station, "--rerun", "off")
    assert code == 2 and len(lines) == 1 and "measured with plant-sim arguments" in lines[0], lines


def test_the_report_of_a_run_that_finished_nothing_names_its_controllers(capsys, tmp_path):
    path = random_run_dir(tmp_path / "killed", errors=[0.1], controllers=("smc", "smc-ft"), finished=())
    code, _ = rig_in_process(capsys, "report", path)
    assert code == 4  # no verdict
    about = (path / "report.md").read_text()
    line = next(x for x in about.splitlines() if "controllers:" in x)
    assert line.count("(the simulated firmware's defaults)") == 2, line
    assert "simulated-stage parameters not recorded" in about


def test_a_rows_pass_is_judged_on_its_error_as_written(capsys, tmp_path):
    """error_um is written to 1e-6 um and the verdict is scored from it: a row's pass says the same, to the
    last digit (an error that rounds up past the tolerance fails), and a pass that it does not give is refused."""
    from types import SimpleNamespace

    from test_plans.base import target_row

    tolerance = 1.7477349999
    ctx = SimpleNamespace(client=SimpleNamespace(check_move=lambda axis: None), controller="smc-ft",
                          options={"tolerance_um": tolerance})
    result = SimpleNamespace(position_m=0.0, settle_time_s=0.1, fine_tune_loops=0, tick=1)
    row = target_row(ctx, "random", "X", 0, 0.0, result, 1.74773499985e-6)  # within, but 1.747735 um as written
    assert round(row["error_um"], 6) == 1.747735 and row["pass"] is False
    path = random_run_dir(tmp_path / "run", errors=[0.1, 1.747735], tolerance=tolerance)
    code, summary = report(capsys, path)
    assert code == 1 and summary["verdict"] == "fail"
    text = (path / "results.csv").read_text().replace(",False,", ",True,")  # the edge row said to pass
    (path / "results.csv").write_text(text)
    code, lines = rig_in_process(capsys, "report", path)
    assert code == 2 and "line 3: pass is True for error_um 1.747735" in lines[0] and "the row was changed" in lines[0]


def test_measurements_of_another_run_of_the_same_plan_seed_and_options_are_refused(capsys, tmp_path):
    """Two runs of one spec (a bench run twice) are two runs: extras.json and results.csv copied from one
    into the other's folder are refused, as is an edit of when (or with what) a run began."""
    a, b = random_run_dir(tmp_path / "a", errors=[0.1, -0.4, 1.9]), random_run_dir(tmp_path / "b", errors=[0.1, -0.4, 2.5])
    for path in (a, b):  # sealed, as the rig writes it
        runner.write_extras(path, runner.RunSpec.load(path), json.loads((path / "extras.json").read_text()))
    assert report(capsys, a)[0] == 0 and report(capsys, b)[0] == 1  # a passes, b fails
    shutil.copy(b / "extras.json", a / "extras.json")
    shutil.copy(b / "results.csv", a / "results.csv")
    code, lines = rig_in_process(capsys, "report", a)
    assert code == 2 and len(lines) == 1 and "is another run's (one begun" in lines[0], lines
    held = json.loads((b / "run.json").read_text())
    (b / "run.json").write_text(json.dumps(held | {"created": "2026-01-01T00:00:00.000000+00:00"}))
    code, lines = rig_in_process(capsys, "report", b)
    assert code == 2 and len(lines) == 1 and "created, version or git_revision was changed" in lines[0], lines

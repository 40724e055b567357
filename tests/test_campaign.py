"""rig campaign: units reproducible from (seed, n), the same results on an embedded
cluster, on a real `dask scheduler` + `dask worker`s, with a worker killed mid-task, and
when replayed over the bus."""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from distributed import Client

from rig import campaign
from rig.campaign import CampaignError, CampaignSpec
from rig.results import read_results
from rig.testing import ENV, ROOT, run_rig, wait_for
from tests.test_cli_inputs import rig_in_process

SPEC = """
seed = 11
units = 2
controllers = ["smc-ft"]
[plans.fig11]
max_multiple = 2
[vary]
"friction.Fc" = { dist = "normal", mean = 1.34, std = 0.1, low = 1.0 }
"motor.R" = { dist = "tolerance", pct = 5 }
"firmware.fine_tune_threshold_counts" = [9]
"""
PHYSICS = ["target_mm", "encoder_mm", "settle_time_s", "fine_tune_loops", "pass"]
TIMING = ["reference_mm", "error_um", "tick"]  # keyed to absolute stage time (see the bus test)
NOT_RESULTS = ["wall_time_s", "cpu_time_s", "worker"]  # where and how fast, not what was measured


def write_spec(tmp: Path, text: str = SPEC, name: str = "tiny.toml") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


# ---- the spec and its units -------------------------------------------------------------
def test_a_unit_is_reproducible_from_the_campaign_seed_and_its_index(tmp_path):
    spec = CampaignSpec.load(write_spec(tmp_path))
    spec = CampaignSpec.load(write_spec(tmp_path, SPEC.replace("units = 2", "units = 3"), "three.toml"))
    again = CampaignSpec.load(write_spec(tmp_path, SPEC.replace("units = 2", "units = 50"), "more.toml"))
    assert [spec.unit(n) for n in range(3)] == [again.unit(n) for n in range(3)]  # the count does not matter
    units = [spec.unit(n) for n in range(3)]
    assert len({u["seed"] for u in units}) == 3 and len({u["friction.Fc"] for u in units}) == 3
    assert all(abs(u["motor.R"] - 11.0) <= 0.55 and u["friction.Fc"] >= 1.0 for u in units)
    other = CampaignSpec.load(write_spec(tmp_path, SPEC.replace("seed = 11", "seed = 12"), "other.toml"))
    assert other.unit(0) != spec.unit(0)


def test_grids_multiply_the_units_and_cycle(tmp_path):
    spec = CampaignSpec.load(write_spec(tmp_path, SPEC.replace("= [9]", "= [7, 9]") + '"smc.d" = [10e-6, 20e-6, 40e-6]\n'))
    assert spec.n_units == 2 * 6
    points = [(spec.unit(n)["firmware.fine_tune_threshold_counts"], spec.unit(n)["smc.d"]) for n in range(6)]
    assert len(set(points)) == 6 and spec.unit(6)["smc.d"] == spec.unit(0)["smc.d"]
    with pytest.raises(CampaignError, match="units 0..11"):
        spec.unit(12)


@pytest.mark.parametrize("bad, message", [
    ('[vary]\n"friction.nope" = [1]', "not a stage parameter"),
    ('[vary]\n"motor.R" = { dist = "gauss" }', "dist must be one of"),
    ('[vary]\n"motor.R" = { dist = "uniform", low = 2.0, high = 1.0 }', "low <= high"),
    ('[plans.fig11]\nmax_multipl = 2', "has no option max_multipl"),
    ('controllers = ["lqr"]', "is not one of"),
    ('units = 0', "1 <= units <= 100000"),
    ('units = ', "campaign spec"),
])
def test_a_bad_spec_is_one_clear_line(tmp_path, bad, message):
    with pytest.raises(CampaignError, match=message):
        CampaignSpec.load(write_spec(tmp_path, bad))


@pytest.mark.e2e
def test_rig_campaign_refuses_a_bad_spec_with_exit_code_2(tmp_path):
    done = run_rig("campaign", str(write_spec(tmp_path, 'controllers = ["lqr"]')), "--out", str(tmp_path / "c"))
    assert done.returncode == 2, done.stderr
    assert "is not one of" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.parametrize("bad, message", [
    ('units = 1000000000000', "1 <= units <= 100000"),
    ('units = 1001\n[vary]\n"smc.d" = [1e-5, 2e-5, 3e-5, 4e-5]\n"motor.R" = [' + ", ".join(map(str, range(10, 35))) + ']',
     "1001 units x 100 grid points is 100100 units; a campaign has at most 100000"),
    ('[vary]\n"motor.J" = [0.0]', "motor.J must be > 0"),
    ('[vary]\n"motor.J" = { dist = "tolerance", nominal = 0, pct = 10 }', "motor.J must be > 0"),
    ('[vary]\n"friction.Fc" = { dist = "uniform", low = -0.5, high = 1.5 }', "friction.Fc must be >= 0"),
    ('[vary]\n"friction.Fc" = { dist = "normal", mean = -1, std = 0.1 }', "friction.Fc must be >= 0"),
    ('[vary]\n"friction.Fc" = { dist = "normal", mean = 1, std = 0.1, low = -1 }', "friction.Fc must be >= 0"),
    ('[vary]\n"firmware.fine_tune_threshold_counts" = [9, -3]', "fine_tune_threshold_counts must be >= 0"),
    ('[vary]\n"friction.map_step" = [0.5e-6, 0.0]', "friction.map_step must be > 0"),
    ('[vary]\n"substeps" = [0]', "substeps must be >= 1"),
    ('[vary]\n"seed" = [-1]', "a seed is an integer"),
    ('[vary]\n"seed" = [1.5]', "a seed is an integer"),
    ('[vary]\n"motor.R" = [inf]', "must be a finite number"),
    ('[vary]\n"motor.R" = [1e-300]', "times off the stage's"),
    ('[vary]\n"firmware.fine_tune_threshold_counts" = [1e30]', "times off the stage's"),
    ('[vary]\n"motor.R" = {dist = "normal", mean = 10, std = inf}', "motor.R"),
    ('[vary]\n"friction.Fc" = [1e7]', "friction.Fc 1e+07 is more than 1e+06 times off"),
    ('[vary]\n"friction.Fc" = { dist = "uniform", low = 0.9, high = 1e7 }', "friction.Fc 1e+07 is more than"),
    ('[vary]\n"friction.Fc" = { dist = "uniform", low = 0.9, high = 1e308 }', "friction.Fc 1e+308 is more than"),
    ('[vary]\n"friction.Fc" = { dist = "tolerance", nominal = 1e7, pct = 10 }', "friction.Fc 9e+06 is more than"),
    ('[vary]\n"friction.Fc" = { dist = "tolerance", nominal = 1e308, pct = 90 }', "a unit could take 1e+307"),
    ('[vary]\n"friction.Fc" = { dist = "normal", mean = 1.34, std = 1e7, low = 0.9, high = 1e7 }',
     "friction.Fc 1e+07 is more than"),
    ('[vary]\n"friction.Fc" = { dist = "normal", mean = 1e7, std = 0.1, low = 0.9 }', "friction.Fc 1e+07 is more than"),
    ('retries = 1000000000', "retries <= 100"),
    ('vary = 3', "[vary] must be a table"),
])
def test_parameters_and_counts_out_of_range_are_refused_at_once(tmp_path, bad, message):
    with pytest.raises(CampaignError, match=re.escape(message)):
        CampaignSpec.load(write_spec(tmp_path, bad))


def test_a_normal_that_could_draw_out_of_range_is_refused_naming_the_unit(tmp_path):
    spec = CampaignSpec.load(write_spec(tmp_path, 'units = 50\n[vary]\n"friction.Fc" = { dist = "normal", mean = 0.1, std = 0.5 }'))
    with pytest.raises(CampaignError, match=r"friction.Fc: unit \d+ draws -.*must be >= 0: clip"):
        spec.check_units()
    CampaignSpec.load(write_spec(tmp_path, 'units = 50\n[vary]\n"friction.Fc" = { dist = "normal", mean = 0.1, std = 0.5, low = 0 }')).check_units()
    CampaignSpec.load(write_spec(tmp_path, 'units = 50\n[vary]\n"friction.Fc" = { dist = "normal", mean = 1.3, std = 0.1 }')).check_units()


def test_grid_points_follow_the_product_of_the_grids(tmp_path):
    spec = CampaignSpec.load(write_spec(tmp_path, 'units = 1\n[vary]\n"smc.d" = [1e-5, 2e-5]\n"motor.R" = [10, 11, 12]'))
    points = [(spec.unit(n)["motor.R"], spec.unit(n)["smc.d"]) for n in range(spec.n_units)]
    assert points == list(itertools.product([10, 11, 12], [1e-5, 2e-5]))  # the names' order: motor.R, smc.d


@pytest.mark.parametrize("args, says", [
    (["--workers", "0"], "--workers"),
    (["--workers", "100000"], "for more, start a Dask cluster"),
    (["--scheduler", "nonsense"], "--scheduler takes a Dask scheduler's address"),
    (["--scheduler", "tcp://head"], "--scheduler takes"),
    (["--scheduler", "tcp://head:99999"], "--scheduler takes"),
    (["--scheduler", "http://head:8786"], "--scheduler takes"),
])
def test_bad_campaign_options_are_one_line_and_exit_2_before_anything_is_made(capsys, tmp_path, args, says):
    code, lines = rig_in_process(capsys, "campaign", write_spec(tmp_path), "--out", tmp_path / "c", *args)
    assert code == 2 and len(lines) == 1 and says in lines[0], lines
    assert not (tmp_path / "c").exists()


def test_a_spec_of_10_to_the_12_units_is_refused_at_once(capsys, tmp_path):
    started = time.monotonic()
    code, lines = rig_in_process(capsys, "campaign", write_spec(tmp_path, SPEC.replace("units = 2", "units = 1000000000000")),
                                 "--out", tmp_path / "c", "--workers", "1")
    assert code == 2 and len(lines) == 1 and "units <= 100000" in lines[0], lines
    assert time.monotonic() - started < 10 and not (tmp_path / "c").exists()


def test_a_spec_without_plans_or_controllers_runs_the_defaults_and_says_which(tmp_path):
    spec = CampaignSpec.load(write_spec(tmp_path, "units = 3"))
    assert list(spec.plans) == ["fig11"] and spec.controllers == ("smc-ft",)
    assert spec.describe() == "3 tasks (3 units x 1 controllers (smc-ft) x 1 plans (fig11))"


@pytest.mark.parametrize("normal, says", [
    ("mean = 0.1, std = 0.5", "must be >= 0"),
    ("mean = 0.1, std = 0.5, high = 2", "must be >= 0"),
    ("mean = 1.34, std = 1e308, low = 0.9", "friction.Fc"),  # 1.4e308 and inf (was: the campaign stopped, NaN)
    ("mean = 1.34, std = 1e7, low = 0.9", "is more than 1e+06 times off"),  # (was: units of no stage, failed)
])
def test_a_normal_drawing_out_of_range_is_refused_by_rig_campaign(capsys, tmp_path, normal, says):
    spec = write_spec(tmp_path, f'units = 50\n[vary]\n"friction.Fc" = {{ dist = "normal", {normal} }}')
    code, lines = rig_in_process(capsys, "campaign", spec, "--out", tmp_path / "c", "--workers", "1")
    assert code == 2 and len(lines) == 1 and "friction.Fc: unit" in lines[0] and says in lines[0], lines
    assert not (tmp_path / "c").exists()


# ---- a campaign directory whose files were damaged -------------------------------------------
def save_task_files(spec: CampaignSpec, directory: Path, task: campaign.Task, passed: bool = True) -> None:
    """A task's files as `execute` leaves them, without running it: every target of its unit, all within
    0.3 um (or all 3 um out, when it is to fail), and the summary row they give."""
    from test_plans import find_plan

    unit, plan, options = spec.unit(task.unit), find_plan(task.plan), spec.plans[task.plan]
    errors = (0.1, -0.2, 0.3, 0.0) if passed else (3.0,)
    rows = [{"plan": task.plan, "controller": task.controller, "axis": axis, "index": index, "target_mm": t * 1e3,
             "encoder_mm": t * 1e3, "reference_mm": t * 1e3 + e * 1e-3, "error_um": e, "settle_time_s": 0.1,
             "fine_tune_loops": 0, "pass": abs(e) <= 2.0, "tick": 100 * n}
            for n, ((axis, index), t) in enumerate(sorted(plan.target_of(options, unit["seed"]).items()))
            for e in [errors[n % len(errors)]]]
    targets = pd.DataFrame(rows)
    summary = campaign._summary_row(task, unit, options, plan, targets, {"stage_ticks": 1000}, "")
    assert summary["passed"] == passed
    campaign.save_result(directory, spec, task, targets.drop(columns=["plan", "controller"]).assign(unit=task.unit, **unit),
                         pd.DataFrame([summary]))


def fake_campaign(directory: Path, units: int = 3) -> CampaignSpec:
    """A campaign directory as `execute` leaves it, every task done (and passed), without running any."""
    spec = CampaignSpec.load(write_spec(directory.parent, SPEC.replace("units = 2", f"units = {units}")))
    campaign.prepare(spec, directory)
    for task in spec.tasks():
        save_task_files(spec, directory, task)
    return spec


@pytest.mark.parametrize("units", [6, 11, 100])  # n of n where the Wilson bound rounds past 100 %
def test_the_report_of_a_campaign_where_every_unit_passed(tmp_path, units):
    from rig.campaign_report import write_report

    directory = tmp_path / "c"
    spec = fake_campaign(directory, units)
    assert write_report(directory, spec, campaign.read_summary(directory)).exists()


DAMAGE = {
    "summary overwritten with random bytes": ("summary", lambda path: path.write_bytes(os.urandom(100)), "cannot be read"),
    "targets cut in half": ("targets", lambda path: path.write_bytes(path.read_bytes()[:path.stat().st_size // 2]),
                            "cannot be read"),
    "targets deleted": ("targets", lambda path: path.unlink(), "is missing"),
    "targets of another task": ("targets", lambda path: campaign._write_parquet(pd.DataFrame({"unit": [1]}), path),
                                "holds 1 rows, its summary 3000"),
    "summary empty": ("summary", lambda path: path.write_bytes(b""), "cannot be read"),
}


@pytest.mark.parametrize("part, damage, says", DAMAGE.values(), ids=DAMAGE)
def test_a_damaged_task_file_is_set_aside_and_its_task_run_again(tmp_path, part, damage, says):
    directory = tmp_path / "c"
    spec = fake_campaign(directory)
    assert campaign.prepare(spec, directory) == []
    task = campaign.Task("fig11", "smc-ft", 1)
    damage(directory / part / task.file)
    notes: list[str] = []
    assert campaign.prepare(spec, directory, notes.append) == [task]
    assert len(notes) == 1 and says in notes[0] and "running fig11 smc-ft unit 1 again" in notes[0], notes
    assert not (directory / "summary" / task.file).exists() and not (directory / "targets" / task.file).exists()
    assert (directory / part / task.file).with_name(".unit-00001.parquet.damaged").exists() or part == "targets"
    assert set(pd.read_parquet(directory / "targets")["unit"]) == {0, 2}  # the dataset reads, without the hole
    assert list(campaign.read_summary(directory)["unit"]) == [0, 2]
    assert campaign.prepare(spec, directory) == [task]  # still to run, nothing more to set aside


def test_the_example_spec_is_valid():
    spec = CampaignSpec.load(ROOT / "docs" / "campaign.example.toml")
    assert spec.n_units == 150 and len(spec.tasks()) == 150 * 2 * 2
    assert {spec.unit(n)["firmware.fine_tune_threshold_counts"] for n in range(3)} == {7, 9, 11}


def test_wilson_interval():
    for n in range(1, 201):
        for passed in (0, n // 2, n):
            low, high = campaign.wilson(passed, n)
            assert low <= passed / n <= high, (passed, n)
    assert campaign.wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert campaign.wilson(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    low, high = campaign.wilson(50, 100)
    assert low == pytest.approx(0.4038, abs=1e-4) and high == pytest.approx(0.5962, abs=1e-4)


# ---- the direct Stage API the tasks run on ----------------------------------------------------
def direct_stage_moving():
    from plant_sim.bench.direct import DirectStage
    from plant_sim.model.stage import Stage

    direct = DirectStage(Stage(seed=4))
    direct.client.set_telemetry_rate(7)
    direct.client.move("X", 1e-3)
    direct.client.move("Y", -0.3e-3)
    return direct


def test_direct_telemetry_carries_what_the_uart_frames_carry():
    from drivers.protocol.telemetry import TelemetryDecoder, encode_frames

    a, b = direct_stage_moving(), direct_stage_moving()
    a.run(3000)
    b.run(3000)
    frames = a.telemetry.read_batch()
    over_the_wire = TelemetryDecoder().feed(encode_frames(b.stage.take_trace(), 0))[:-1]  # the newest is held
    assert len(frames) == len(over_the_wire) > 400
    assert all(np.array_equal(frames[name], over_the_wire[name]) for name in frames.dtype.names)


def test_direct_client_answers_and_refuses_like_the_driver():
    from drivers import CommandRejected, ErrorCode, TargetOutOfRange

    direct = direct_stage_moving()
    with pytest.raises(CommandRejected) as refused:
        direct.client.move("X", 2e-3)  # still moving
    assert refused.value.code == ErrorCode.BUSY
    with pytest.raises(TargetOutOfRange):
        direct.client.move("Y", 0.1)
    y, x = direct.client.wait_done("Y"), direct.client.wait_done("X")  # Y ends first: its done is kept
    assert x.tick > y.tick and x.position_m == pytest.approx(1e-3, abs=2e-6)
    assert y.position_m == pytest.approx(-0.3e-3, abs=2e-6) and y.position_m == y.position_counts * 0.2e-6


# ---- the campaign on Dask ----------------------------------------------------------------
def comparable(directory: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    return campaign.read_targets(directory), campaign.read_summary(directory).drop(columns=NOT_RESULTS)


@pytest.fixture(scope="module")
def embedded(tmp_path_factory):
    """The tiny campaign on an embedded LocalCluster of 2 worker processes."""
    tmp = tmp_path_factory.mktemp("campaign")
    spec = CampaignSpec.load(write_spec(tmp))
    client = campaign.open_client(workers=2)
    try:
        seen = []
        summary = campaign.execute(spec, tmp / "out", client, lambda done, total: seen.append((done, total)))
    finally:
        campaign.close_client(client)
    return spec, tmp / "out", summary, seen


@pytest.mark.e2e
def test_a_small_campaign_on_the_embedded_cluster(embedded):
    spec, out, summary, seen = embedded
    assert seen[0] == (0, 2) and seen[-1] == (2, 2)
    targets = pd.read_parquet(out / "targets")  # the one line a notebook needs
    assert len(targets) == 2 * 2 * 1500 and set(targets["unit"]) == {0, 1}
    assert {"friction.Fc", "motor.R", "seed", "error_um", "plan", "controller"} <= set(targets.columns)
    assert list(summary["unit"]) == [0, 1] and (summary["targets"] == 3000).all()
    for row in summary.itertuples():  # each unit ran with its own parameters and rod
        assert row.seed == spec.unit(row.unit)["seed"]
        mine = targets[targets["unit"] == row.unit]
        assert row.worst_error_um == pytest.approx(mine["error_um"].abs().max())
        assert row.passed == bool(mine["pass"].all())
    assert not list(out.rglob(".*.tmp"))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def dask_cluster(workers: int = 2):
    """`dask scheduler` and `dask worker` processes on 127.0.0.1; yields (address, worker pids)."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [str(Path(sys.executable).with_name("dask"))]  # the venv's `dask` command
    procs = [subprocess.Popen([*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              env=ENV, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(workers):
            procs.append(subprocess.Popen([*dask, "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                                           "--no-nanny", "--no-dashboard"],
                                          env=ENV, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(workers, timeout=60)
        yield address, [p.pid for p in procs[1:]]
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


@pytest.fixture(scope="module")
def real_cluster():
    with dask_cluster(2) as (address, _):
        yield address


def execute_on(scheduler: str, spec, out) -> list[int]:
    """Run (or continue) the campaign in `out` on the cluster at `scheduler`; the progress counts seen."""
    client = campaign.open_client(scheduler)
    try:
        seen: list[int] = []
        campaign.execute(spec, out, client, lambda done, total: seen.append(done))
    finally:
        campaign.close_client(client)
    return seen


@pytest.mark.e2e
def test_a_real_scheduler_and_two_workers_give_identical_results(embedded, real_cluster, tmp_path):
    spec, out, _, _ = embedded
    execute_on(real_cluster, spec, tmp_path / "real")
    assert all(a.equals(b) for a, b in zip(comparable(out), comparable(tmp_path / "real")))


@pytest.mark.e2e
def test_the_campaign_resumes_without_running_finished_tasks(embedded, real_cluster, tmp_path):
    spec, out, _, _ = embedded
    copy = tmp_path / "copy"
    subprocess.run(["cp", "-r", str(out), str(copy)], check=True)
    (copy / "summary" / campaign.Task("fig11", "smc-ft", 1).file).unlink()  # as if stopped before its end
    seen = execute_on(real_cluster, spec, copy)
    assert seen == [1, 2]
    assert all(a.equals(b) for a, b in zip(comparable(out), comparable(copy)))


@pytest.mark.e2e
def test_a_task_whose_targets_file_was_cut_is_run_again_and_gives_the_same_rows(embedded, real_cluster, tmp_path):
    spec, out, _, _ = embedded
    copy = tmp_path / "copy"
    subprocess.run(["cp", "-r", str(out), str(copy)], check=True)
    cut = copy / "targets" / campaign.Task("fig11", "smc-ft", 1).file
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])
    seen = execute_on(real_cluster, spec, copy)
    assert seen == [1, 2]  # run again, not passed over
    assert all(a.equals(b) for a, b in zip(comparable(out), comparable(copy)))  # pd.read_parquet of both datasets


@pytest.mark.e2e
def test_a_task_that_raises_is_retried_then_reported_and_the_others_are_kept(real_cluster, tmp_path):
    # unit 1 has no friction map (a grid step of 0): building its stage raises, on every try (a spec
    # file is refused such a step: the grid is set past that check, as a bug in a task would raise)
    broken = dataclasses.replace(CampaignSpec.from_dict({"units": 1, "retries": 1, "plans": {"profile": {}}}),
                                 vary=(campaign.Vary("friction.map_step", grid=(0.5e-6, 0.0)),))
    client = campaign.open_client(real_cluster)
    try:
        with pytest.raises(campaign.TaskFailed, match="1 task.*unit=1.*ZeroDivisionError"):
            campaign.execute(broken, tmp_path / "broken", client)
    finally:
        campaign.close_client(client)
    kept = campaign.read_summary(tmp_path / "broken")
    assert list(kept["unit"]) == [0] and kept["passed"].all()


@pytest.mark.e2e
def test_a_worker_killed_mid_task_costs_only_that_task(embedded, tmp_path):
    spec, out, _, _ = embedded
    with dask_cluster(2) as (address, pids):
        killed = []

        def kill_one_mid_task():
            with Client(address, timeout="30s") as watcher:
                pid_of = watcher.run(os.getpid)

                def both_executing() -> list[str] | None:  # the workers, once both run a task
                    counts = watcher.run(lambda dask_worker: dask_worker.state.executing_count)
                    busy = [worker for worker, count in counts.items() if count]
                    return busy if len(busy) == 2 else None

                busy = wait_for(both_executing, 60, "both workers running a task")
                os.kill(pid_of[busy[0]], signal.SIGKILL)
                killed.append(pid_of[busy[0]])

        killer = threading.Thread(target=kill_one_mid_task)
        killer.start()
        client = campaign.open_client(address)
        try:
            campaign.execute(spec, tmp_path / "killed", client)
        finally:
            campaign.close_client(client)
            killer.join(60)
    assert killed and killed[0] in pids
    assert all(a.equals(b) for a, b in zip(comparable(out), comparable(tmp_path / "killed")))
    assert all(not w.endswith(f":{killed[0]}") for w in campaign.read_summary(tmp_path / "killed")["worker"])


# ---- replay over the bus -------------------------------------------------------------------
@pytest.fixture(scope="module")
def replayed(embedded, tmp_path_factory):
    spec, out, _, _ = embedded
    run_dir = tmp_path_factory.mktemp("replay") / "run"
    done = run_rig("run", "fig11", "--controller", "smc-ft", "--unit", f"{spec.source}:1", "--rerun", "off",
               "--out", str(run_dir))
    assert done.returncode == 0, done.stderr
    keys = ["axis", "index"]
    bus = read_results(run_dir).sort_values(keys).reset_index(drop=True)
    targets = campaign.read_targets(out)
    mine = targets[targets["unit"] == 1].sort_values(keys).reset_index(drop=True)
    for column in PHYSICS + TIMING:  # as results.csv holds them (Python's round to 6 decimals, not numpy's)
        if mine[column].dtype.kind == "f":
            mine[column] = [round(v, 6) for v in mine[column].tolist()]
    return run_dir, bus, mine


@pytest.mark.e2e
def test_rig_run_unit_replays_the_units_parameters_and_options(replayed, embedded):
    spec, *_ = embedded
    run_dir, bus, mine = replayed
    run = pd.read_json(run_dir / "run.json", typ="series")
    assert run["seed"] == spec.unit(1)["seed"] and run["options"]["max_multiple"] == 2
    assert len(bus) == len(mine) == 3000


@pytest.mark.e2e
def test_a_replayed_unit_moves_exactly_as_in_the_campaign(replayed):
    _, bus, mine = replayed
    for column in PHYSICS:
        assert np.array_equal(bus[column].to_numpy(), mine[column].to_numpy()), column


@pytest.mark.e2e
def test_a_replayed_unit_equals_the_campaign_bit_for_bit(replayed):
    _, bus, mine = replayed
    for column in TIMING:
        assert np.array_equal(bus[column].to_numpy(), mine[column].to_numpy()), column


def test_a_run_folder_is_no_campaign_folder(capsys, tmp_path):
    from tests.test_run_dirs import random_run_dir

    run = random_run_dir(tmp_path / "run")
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    code, lines = rig_in_process(capsys, "campaign", write_spec(tmp_path), "--out", run, "--workers", "1")
    assert code == 2 and len(lines) == 1 and "is a run folder" in lines[0], lines
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before


def test_a_server_that_is_no_dask_scheduler_is_one_line_and_exit_2(capsys, tmp_path):
    import http.server
    import threading

    class Quiet(http.server.BaseHTTPRequestHandler):
        def log_message(self, *args):  # (on stderr, where the rig's one line is counted)
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)  # it answers, but not as Dask does
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        code, lines = rig_in_process(capsys, "campaign", write_spec(tmp_path), "--out", tmp_path / "c",
                                     "--scheduler", f"tcp://127.0.0.1:{server.server_port}")
    finally:
        server.shutdown()
    assert code == 2 and len(lines) == 1 and "no Dask scheduler at" in lines[0], lines

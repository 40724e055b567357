"""A finished task's files must be that task's: another unit's files renamed into its place, or
another campaign's, are set aside and the task run again, as damaged files are, so the yield is
the campaign's own."""

from __future__ import annotations

import json
import shutil

import pandas as pd
import pyarrow.parquet as pq
import pytest

from rig import campaign
from rig.campaign import CampaignSpec, Task
from tests.test_campaign import comparable, fake_campaign
from tests.test_cli_inputs import rig_in_process

SPEC = ('seed = 1\nunits = 2\ncontrollers = ["smc"]\nrequired_yield = 1.0\n[plans.random]\ncount = 3\n'
        '[vary]\n"friction.Fc" = { dist = "tolerance", pct = 30 }\n')
PLACE = "plan=random/controller=smc"


def put(source, source_unit: int, directory, unit: int) -> None:
    """A task's two files copied over another task's, as a hand (or a script) might."""
    for part in ("summary", "targets"):
        shutil.copy(source / part / PLACE / f"unit-{source_unit:05d}.parquet", directory / part / PLACE / f"unit-{unit:05d}.parquet")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The campaign of the two units (one passes), and another campaign (seed 5) of one unit, which passes."""
    tmp = tmp_path_factory.mktemp("other-files")
    (tmp / "c1.toml").write_text(SPEC)
    (tmp / "c2.toml").write_text(SPEC.replace("seed = 1", "seed = 5").replace("units = 2", "units = 1"))
    client = campaign.open_client(workers=2)
    try:
        summary = campaign.execute(CampaignSpec.load(tmp / "c1.toml"), tmp / "C1", client)
        other = campaign.execute(CampaignSpec.load(tmp / "c2.toml"), tmp / "C2", client)
    finally:
        campaign.close_client(client)
    # the yield the planted files must not change, and passing files to plant
    assert summary.set_index("unit")["passed"].to_dict() == {0: False, 1: True}
    assert other["passed"].tolist() == [True]
    return tmp


@pytest.mark.e2e
@pytest.mark.parametrize("source, source_unit", [("C1", 1), ("C2", 0)], ids=["another unit's", "another campaign's"])
def test_files_of_another_task_in_a_units_place_are_run_again_and_the_yield_is_the_campaigns(
        capsys, tmp_path, runs, source, source_unit):
    directory = tmp_path / "C1y"
    shutil.copytree(runs / "C1", directory)
    put(runs / source, source_unit, directory, 0)
    code, lines = rig_in_process(capsys, "campaign", runs / "c1.toml", "--out", directory, "--workers", "2")
    assert code == 1, lines
    notes = [line for line in lines if "running random smc unit 0 again" in line]
    assert len(notes) == 1 and f"summary/{PLACE}/unit-00000.parquet holds another unit's rows" in notes[0], lines
    assert any(line.startswith("random smc: 1/2 units pass, yield 50.0%") and "copies" not in line for line in lines), lines
    for part in ("summary", "targets"):
        assert (directory / part / PLACE / ".unit-00000.parquet.damaged").exists()
    for ran, original in zip(comparable(directory), comparable(runs / "C1")):  # unit 0's own rows again
        pd.testing.assert_frame_equal(ran, original)


# ---- which files are another task's (no task run) ------------------------------------------------
def rewrite(path, frame: pd.DataFrame | None = None, written_for: dict | None = None) -> None:
    """The file at `path` with other rows, or with the task it says it was written for changed
    (None: said nothing, as a rig before it was recorded)."""
    table = pq.read_table(path)
    campaign._write_parquet(table.to_pandas() if frame is None else frame, path, written_for)


def test_another_units_file_saying_nothing_of_its_task_is_run_again(tmp_path):
    """Files that do not say which task they were written for (a rig before it recorded that, or
    pandas saving them again) are run again, whatever campaign.json says: the rows alone do not
    tell one controller's from another's."""
    directory = tmp_path / "c"
    spec = fake_campaign(directory)
    held = json.loads((directory / "campaign.json").read_text())
    (directory / "campaign.json").write_text(json.dumps({k: v for k, v in held.items() if k != "version"}))
    for part in ("summary", "targets"):
        rewrite(directory / part / Task("fig11", "smc-ft", 2).file)  # no record of the task
        shutil.copy(directory / part / Task("fig11", "smc-ft", 2).file, directory / part / Task("fig11", "smc-ft", 1).file)
    notes: list[str] = []
    assert campaign.prepare(spec, directory, notes.append) == [Task("fig11", "smc-ft", 1), Task("fig11", "smc-ft", 2)]
    assert "unit-00001.parquet holds another unit's rows: its unit is 2, unit 1's 1" in notes[0], notes
    assert "unit-00002.parquet does not say which task it was written for" in notes[1], notes
    assert list(campaign.read_summary(directory)["unit"]) == [0]


def test_files_of_no_task_of_the_campaign_are_not_counted_and_said(tmp_path):
    """Another spec's partition left in the folder, or a file manager's copy of a task file: named in
    one line, and left out of the yield (read_summary with the spec reads its own tasks' files only)."""
    directory = tmp_path / "c"
    spec = fake_campaign(directory)
    place = directory / "summary" / Task("fig11", "smc-ft", 0).file
    shutil.copy(place, place.with_name("unit-00000 (copy).parquet"))
    other = directory / "summary" / "plan=fig11" / "controller=smc"
    other.mkdir()
    shutil.copy(place, other / "unit-00000.parquet")
    notes: list[str] = []
    assert campaign.prepare(spec, directory, notes.append) == []
    assert len(notes) == 1 and "2 file(s) under" in notes[0] and "are no task of this campaign and are not counted" in notes[0]
    counted = campaign.read_summary(directory, spec)
    assert len(counted) == 3 and set(counted["controller"]) == {"smc-ft"}
    assert len(campaign.read_summary(directory)) == 5  # the whole folder, as pandas reads it


@pytest.mark.parametrize("changed", [{"plan": "random"}, {"controller": "smc"}, {"campaign": "0123456789"}])
def test_a_file_of_this_unit_written_for_another_task_is_run_again(tmp_path, changed):
    directory = tmp_path / "c"
    spec = fake_campaign(directory)
    task = Task("fig11", "smc-ft", 1)
    path = directory / "targets" / task.file
    rewrite(path, written_for=campaign._written_for(task, spec) | changed)  # its rows are unit 1's
    notes: list[str] = []
    assert campaign.prepare(spec, directory, notes.append) == [task]
    said = json.dumps(campaign._written_for(task, spec) | changed)
    assert len(notes) == 1 and f"{path} is another task's file (written for {said})" in notes[0], notes


@pytest.mark.parametrize("change, says", [
    (lambda frame: frame.assign(seed=frame["seed"] + 1), "its seed is"),
    (lambda frame: frame.assign(**{"friction.Fc": frame["friction.Fc"] * 1.01}), "its friction.Fc is"),
    (lambda frame: frame.assign(**{"motor.J": 1e-5}), "varies motor.J, which unit 1 of this campaign does not"),
    (lambda frame: frame.drop(columns=["motor.R"]), "has no column motor.R"),
])
def test_rows_not_of_the_units_parameters_are_run_again(tmp_path, change, says):
    directory = tmp_path / "c"
    spec = fake_campaign(directory)
    task = Task("fig11", "smc-ft", 1)
    for part in ("summary", "targets"):
        notes: list[str] = []
        path = directory / part / task.file
        rewrite(path, change(pd.read_parquet(path)), campaign._written_for(task, spec))
        assert campaign.prepare(spec, directory, notes.append) == [task]
        assert len(notes) == 1 and str(path) in notes[0] and says in notes[0], (part, notes)
        fake_campaign(directory)  # whole again
        assert campaign.prepare(spec, directory) == []


@pytest.mark.parametrize("part", ["summary", "targets"])
def test_a_file_saved_again_without_its_task_is_run_again(tmp_path, part):
    """pandas' to_parquet drops the task a file was written for: then nothing says which controller's
    or plan's rows it holds (the rows do not), so the task is run again."""
    directory = tmp_path / "c"
    spec = fake_campaign(directory)
    task = Task("fig11", "smc-ft", 1)
    path = directory / part / task.file
    pd.read_parquet(path).to_parquet(path, index=False)
    notes: list[str] = []
    assert campaign.prepare(spec, directory, notes.append) == [task]
    assert len(notes) == 1 and f"{path} does not say which task it was written for" in notes[0], notes


@pytest.mark.parametrize("key, value", [("passed", False), ("pct_within_tol", 99.0), ("worst_error_um", 0.2),
                                        ("mean_error_um", 0.0), ("measurements", "[]")])
def test_a_summary_its_targets_do_not_give_is_run_again(tmp_path, key, value):
    """A task's verdict and figures are scored again from its targets: a summary row that says
    otherwise (a hand edit) is not counted."""
    directory = tmp_path / "c"
    spec = fake_campaign(directory)
    task = Task("fig11", "smc-ft", 2)
    path = directory / "summary" / task.file
    rewrite(path, pd.read_parquet(path).assign(**{key: value}), campaign._written_for(task, spec))
    notes: list[str] = []
    assert campaign.prepare(spec, directory, notes.append) == [task]
    assert len(notes) == 1 and f"{path} says {key} {value!r}, its targets give" in notes[0], notes

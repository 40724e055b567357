"""Units that are one stage are no independent units: a spec whose units cannot differ is
refused, and units that happen to be the same stage count once in the yield."""

from __future__ import annotations


from rig import campaign
from rig.campaign import CampaignSpec
from tests.test_cli_inputs import rig_in_process

COPIES = 'seed = 7\nunits = 4\ncontrollers = ["smc-ft"]\n[plans.random]\ncount = 2\n[vary]\n"seed" = [5]\n'


def test_a_spec_whose_units_are_all_one_stage_is_refused_in_one_line_exit_2(capsys, tmp_path):
    path = tmp_path / "copies.toml"
    path.write_text(COPIES)
    code, lines = rig_in_process(capsys, "campaign", path, "--out", tmp_path / "c", "--workers", "1")
    assert code == 2 and len(lines) == 1 and "would be copies of one stage" in lines[0], lines
    assert not (tmp_path / "c").exists()
    for nothing_drawn in ('"motor.R" = { dist = "normal", mean = 11, std = 0 }', '"motor.R" = { dist = "tolerance", pct = 0 }',
                          '"substeps" = { dist = "uniform", low = 1.6, high = 2.4 }'):  # rounds to 2 alone
        path.write_text(COPIES + nothing_drawn + "\n")
        code, lines = rig_in_process(capsys, "campaign", path, "--out", tmp_path / "c", "--workers", "1")
        assert code == 2 and "would be copies of one stage" in lines[0], (nothing_drawn, lines)
    path.write_text(COPIES.replace("units = 4", "units = 1"))  # one unit per grid point: no copies
    assert CampaignSpec.load(path).n_units == 1


def finished(spec: CampaignSpec, directory, passed) -> None:
    """The campaign's directory with every task done, as `execute` leaves it, without running any."""
    from tests.test_campaign import save_task_files

    campaign.prepare(spec, directory)
    for task in spec.tasks():
        save_task_files(spec, directory, task, passed(spec.unit(task.unit)))


def test_units_that_are_the_same_stage_count_once_in_the_yield(capsys, tmp_path):
    # the rod fixed and an integer parameter drawn from 3 values: 12 units, at most 3 stages
    path = tmp_path / "few.toml"
    path.write_text('seed = 3\nunits = 12\n[vary]\n"seed" = [5]\n'
                    '"firmware.fine_tune_threshold_counts" = { dist = "uniform", low = 8, high = 10 }\n')
    spec = CampaignSpec.load(path)
    stages = {round(spec.unit(n)["firmware.fine_tune_threshold_counts"]) for n in range(spec.n_units)}
    assert 1 < len(stages) <= 3
    finished(spec, tmp_path / "c", lambda unit: round(unit["firmware.fine_tune_threshold_counts"]) != 9)
    row = campaign.yields(campaign.read_summary(tmp_path / "c")).iloc[0]
    assert (row["units"], row["copies"]) == (len(stages), 12 - len(stages))
    assert row["passed"] == len(stages - {9})
    assert (row["yield_low"], row["yield_high"]) == campaign.wilson(row["passed"], len(stages))
    code, lines = rig_in_process(capsys, "campaign", path, "--out", tmp_path / "c", "--workers", "1")
    said = f"fig11 smc-ft: {row['passed']}/{len(stages)} units pass"
    assert any(said in line and f"{12 - len(stages)} more were copies" in line for line in lines), lines


def test_units_of_their_own_rods_are_all_counted(tmp_path):
    path = tmp_path / "rods.toml"
    path.write_text('seed = 3\nunits = 12\n[vary]\n"firmware.fine_tune_threshold_counts" = [9]\n')
    spec = CampaignSpec.load(path)
    finished(spec, tmp_path / "c", lambda unit: True)
    row = campaign.yields(campaign.read_summary(tmp_path / "c")).iloc[0]
    assert (row["units"], row["passed"], row["copies"]) == (12, 12, 0)

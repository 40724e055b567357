"""A campaign folder is continued only by the stage model (PARAMS_VERSION) and stagerig it
was run with: new units of another model would be mixed with the old ones in one yield."""

from __future__ import annotations

import json

import pytest
from plant_sim.model import PARAMS_VERSION

from rig import campaign
from rig.campaign import CampaignError, CampaignSpec
from rig.report import installed_version
from tests.test_campaign_copies import finished
from tests.test_cli_inputs import rig_in_process


@pytest.fixture
def done(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text('seed = 3\nunits = 3\n[vary]\n"motor.R" = { dist = "tolerance", pct = 5 }\n')
    spec = CampaignSpec.load(path)
    finished(spec, tmp_path / "c", lambda unit: True)
    return path, spec, tmp_path / "c"


def edit(directory, **changes):
    saved = directory / "campaign.json"
    held = json.loads(saved.read_text())
    saved.write_text(json.dumps({k: v for k, v in (held | changes).items() if v is not None}))


def test_campaign_json_records_the_model_and_stagerig(done):
    _, _, directory = done
    held = json.loads((directory / "campaign.json").read_text())
    assert (held["params_version"], held["version"]) == (PARAMS_VERSION, installed_version())


def test_continuing_a_campaign_of_another_stage_model_is_refused_in_one_line_exit_2(capsys, done):
    path, spec, directory = done
    edit(directory, params_version="1999.01-1")
    summary = directory / "summary" / campaign.Task("fig11", "smc-ft", 1).file
    summary.unlink()
    before = sorted(p.relative_to(directory) for p in directory.rglob("*"))
    code, lines = rig_in_process(capsys, "campaign", path, "--out", directory, "--workers", "1")
    assert code == 2 and len(lines) == 1, lines
    assert f"simulated-stage parameters 1999.01-1, this rig has {PARAMS_VERSION}" in lines[0]
    assert "choose a new --out" in lines[0]
    assert sorted(p.relative_to(directory) for p in directory.rglob("*")) == before  # nothing run, nothing written


def test_a_damaged_task_of_another_model_is_not_set_aside_but_refused(done):
    _, spec, directory = done
    edit(directory, params_version=None)  # not recorded: not this model's either
    targets = directory / "targets" / campaign.Task("fig11", "smc-ft", 0).file
    targets.write_bytes(b"cut")
    with pytest.raises(CampaignError, match="simulated-stage parameters unrecorded"):
        campaign.prepare(spec, directory)
    assert targets.read_bytes() == b"cut"


def test_continuing_a_campaign_of_another_stagerig_is_refused(done):
    _, spec, directory = done
    edit(directory, version="0.0.1")
    (directory / "summary" / campaign.Task("fig11", "smc-ft", 2).file).unlink()
    with pytest.raises(CampaignError, match=f"stagerig 0.0.1, this rig has {installed_version()}"):
        campaign.prepare(spec, directory)
    edit(directory, version=None)  # a campaign from before stagerig's version was recorded
    assert campaign.prepare(spec, directory) == [campaign.Task("fig11", "smc-ft", 2)]


def test_a_finished_campaign_of_another_model_is_still_reported(capsys, done):
    path, _, directory = done
    edit(directory, params_version="1999.01-1")
    code, lines = rig_in_process(capsys, "campaign", path, "--out", directory, "--workers", "1")
    assert code == 0 and any("3/3 units pass" in line for line in lines), lines

"""A campaign spec's values are checked, not coerced: an integer where an integer is meant,
a bool never a number, no controller or grid point twice; one line naming the key, exit 2."""

from __future__ import annotations

import re

import pytest

from rig.campaign import CampaignError, CampaignSpec
from tests.test_cli_inputs import rig_in_process


@pytest.mark.parametrize("bad, message", [
    ("units = 2.7", "units must be an integer, 1 <= units <= 100000, not 2.7"),
    ("units = true", "units must be an integer, 1 <= units <= 100000, not True"),
    ('units = "3"', "units must be an integer, 1 <= units <= 100000, not '3'"),
    ("seed = 1.9", "seed must be an integer, 0 <= seed <= 4294967295, not 1.9"),
    ("seed = 4294967296", "seed must be an integer, 0 <= seed <= 4294967295"),  # rig run --seed's range
    ("seed = 9223372036854775807", "seed must be an integer, 0 <= seed <= 4294967295"),
    ("retries = true", "retries must be an integer, 0 <= retries <= 100, not True"),
    ("retries = 1.5", "retries must be an integer"),
    ('required_yield = "0.5"', "required_yield must be a number, 0 <= required_yield <= 1, not '0.5'"),
    ("required_yield = true", "required_yield must be a number"),
    ("required_yield = nan", "required_yield must be a number"),
    ('controllers = ["smc-ft", "smc-ft"]', "controllers names 'smc-ft' twice"),
    ('controllers = "smc-ft"', "controllers must be a list of controller names"),
    ('plans = ["fig11", "fig11"]', "plans names 'fig11' twice"),
    ("plans = 3", "plans must be a list of plan names"),
    ("[plans]\nfig11 = 3", "[plans.fig11] must be a table"),
    ('[vary]\n"smc.mu" = [true, 1.0]', "[vary] smc.mu: a grid is a non-empty list of numbers"),
    ('[vary]\n"smc.mu" = [1.0, 1.1, 1.0]', "[vary] smc.mu names 1.0 twice"),
    ('[vary]\n"smc.mu" = [1, 1.0]', "[vary] smc.mu names 1.0 twice"),  # one point
    ('[vary]\n"smc.mu" = { grid = 3 }', "[vary] smc.mu: a grid is a non-empty list"),
    ('[vary]\n"seed" = [5.0]', "[vary] seed: an integer parameter's grid holds integers"),
    ('[vary]\n"substeps" = [2, 2.5]', "[vary] substeps: an integer parameter's grid holds integers"),
    ('[vary]\n"motor.R" = { dist = "uniform", low = "10", high = 12 }', "[vary] motor.R: low must be a number, not '10'"),
    ('[vary]\n"motor.R" = { dist = "tolerance", pct = true }', "[vary] motor.R: pct must be a number, not True"),
])
def test_a_value_of_the_wrong_type_or_repeated_is_refused_naming_its_key(tmp_path, bad, message):
    path = tmp_path / "spec.toml"
    path.write_text(bad)
    with pytest.raises(CampaignError, match=re.escape(message)):
        CampaignSpec.load(path)


def test_values_of_the_right_type_are_taken_as_given(tmp_path):
    spec = CampaignSpec.from_dict({"seed": 4294967295, "units": 3, "retries": 0, "required_yield": 1,
                                   "vary": {"seed": [0, 4294967295], "smc.mu": [1, 1.5],
                                            "motor.R": {"dist": "tolerance", "pct": 5}}})
    assert (spec.seed, spec.units, spec.retries, spec.required_yield, spec.n_units) == (4294967295, 3, 0, 1, 12)


def test_rig_campaign_refuses_a_float_unit_count_in_one_line_exit_2(capsys, tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text("units = 2.7\n")
    code, lines = rig_in_process(capsys, "campaign", path, "--out", tmp_path / "c", "--workers", "1")
    assert code == 2 and len(lines) == 1 and "units must be an integer" in lines[0], lines
    assert not (tmp_path / "c").exists()

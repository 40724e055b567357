"""How far the simulated stage's clock may run: a speed factor, or max with an idle cap."""

from __future__ import annotations

import pytest

from plant_sim.bench.pacing import FLAT_OUT, IDLE_HOLD_S, Pacer, parse_speed
from plant_sim.model.params import TS


def test_speeds():
    assert parse_speed("max") is None and parse_speed("realtime") == 1.0 and parse_speed("2.5") == 2.5
    with pytest.raises(ValueError):
        parse_speed("0")


def test_max_runs_flat_out_while_busy_and_caps_a_quiescent_stage():
    pacer = Pacer(None, idle_speed=1000.0)
    pacer.heard(0.0)
    assert pacer.budget(0, busy=True, now=0.0) == (FLAT_OUT, 0.0)
    assert pacer.budget(500, busy=False, now=0.0)[0] == 0
    ticks, _ = pacer.budget(500, busy=False, now=0.01)
    assert ticks == pytest.approx(0.01 * 1000 / TS, rel=1e-3)
    # nobody has spoken for a while: real time
    late = IDLE_HOLD_S + 1.0
    pacer.budget(10_000, busy=False, now=late)
    ticks, _ = pacer.budget(10_000, busy=False, now=late + 0.01)
    assert ticks == pytest.approx(0.01 / TS, abs=2)


def test_a_factor_paces_to_wall_time_and_forgives_a_long_pause():
    pacer = Pacer(2.0)
    assert pacer.budget(0, busy=True, now=100.0)[0] == 0
    ticks, _ = pacer.budget(0, busy=True, now=100.05)
    assert ticks == pytest.approx(0.05 * 2 / TS, abs=1)
    ticks, wait = pacer.budget(ticks, busy=True, now=100.05)
    assert ticks == 0 and 0 < wait <= 1.1e-3
    ticks, _ = pacer.budget(1000, busy=True, now=200.0)  # a pause of 100 s is not caught up
    assert ticks == 0

"""What the direct path (campaigns) does to be quick must not change a number: the two axes'
physics taken side by side equals each taken alone, and the direct adapter's telemetry
frames are the frames a reader decodes off the UART for the same trace, bit for bit."""

from __future__ import annotations

import numpy as np

from drivers.protocol.telemetry import TelemetryDecoder, encode_frames
from plant_sim.bench.direct import DirectStage
from plant_sim.model import Stage
from plant_sim.model.physics import physics_step, physics_step_pair


def _moving_axes() -> np.ndarray:
    """Two axes in the middle of moves at different speeds: X fast enough that its bristles
    take more sub-steps than Y's."""
    stage = Stage(seed=4)
    stage.set_profile("X", 5.0, 0.1)
    stage.set_profile("Y", 0.5, 2e-3)
    stage.move("X", 8e-3)
    stage.move("Y", -3e-3)
    stage.run(700)
    return stage.axis_records()


def test_two_axes_side_by_side_step_as_each_alone():
    pair, alone = _moving_axes(), _moving_axes()
    assert abs(pair["v"][0]) > 0.05 > abs(pair["v"][1]) > 0.0
    for k in range(3000):
        volts = (0.6 * np.sin(k / 50.0), -0.4)
        physics_step_pair(pair[0], volts[0], 1.3, 0.3, 0.02, pair[1], volts[1], 1.1, 0.4, -0.01)
        physics_step(alone[0], volts[0], 1.3, 0.3, 0.02)
        physics_step(alone[1], volts[1], 1.1, 0.4, -0.01)
    assert pair.tobytes() == alone.tobytes()


def _session(stage: Stage, read) -> None:
    """Moves with landings traced at every tick, a set-zero between them; `read` after each."""
    stage.enable_trace(49, landing=1)
    for target_x, target_y in ((2e-3, -1e-3), (2.5e-3, -0.2e-3), (-1e-3, 1e-3)):
        stage.move("X", target_x)
        stage.move("Y", target_y)
        stage.run(9000)
        read()
        stage.set_zero("X")


def test_direct_telemetry_frames_are_those_decoded_off_the_wire():
    direct = DirectStage(Stage(seed=1))
    got: list[np.ndarray] = []
    _session(direct.stage, lambda: got.append(direct.telemetry.read_batch()))
    wired, decoder, sent = Stage(seed=1), TelemetryDecoder(), [0]
    decoded: list[np.ndarray] = []

    def over_the_wire() -> None:
        columns = wired.take_trace()
        decoded.append(decoder.feed(encode_frames(columns, sent[0])))
        sent[0] += len(columns["tick"])

    _session(wired, over_the_wire)
    frames, on_the_wire = np.concatenate(got), np.concatenate(decoded)
    assert len(frames) > 3000 and frames.dtype == on_the_wire.dtype
    assert frames.tobytes() == on_the_wire[:len(frames)].tobytes()  # the direct adapter holds the newest back

"""A simulated stage in this process, on a python-can virtual channel of its own (the
simulator's in-process server; this module imports it, and so numba)."""

from __future__ import annotations

import contextlib
import itertools
from collections.abc import Iterator

import can

from drivers import StageClient
from plant_sim.bench.in_process import InProcessStage

_channels = itertools.count()


def virtual_channel(name: str) -> str:
    """A virtual channel name no other stage of this process uses."""
    return f"{name}-{next(_channels)}"


@contextlib.contextmanager
def virtual_stage(name: str, seed: int = 0) -> Iterator[tuple[InProcessStage, StageClient, can.BufferedReader, can.BusABC]]:
    """A simulated stage on a virtual channel of its own, a StageClient on it, and a second
    bus on the channel whose every frame a reader records: (sim, client, reader, bus)."""
    channel = virtual_channel(name)
    with InProcessStage(channel=channel, seed=seed) as sim:
        bus = can.Bus(interface="virtual", channel=channel)
        reader = can.BufferedReader()
        notifier = can.Notifier(bus, [reader], timeout=0.05)
        try:
            with StageClient.open(interface="virtual", channel=channel) as client:
                yield sim, client, reader, bus
        finally:
            notifier.stop()
            bus.shutdown()

"""Waiting on a condition with a timeout: what a test does instead of sleep()."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def wait_for(condition: Callable[[], T], timeout_s: float, what: str = "the condition", poll_s: float = 0.01) -> T:
    """The first truthy value of condition(), polled every poll_s; TimeoutError naming `what`
    after timeout_s. (For what has no event to wait on: a file growing, another process's
    state, the stage clock.)"""
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise TimeoutError(f"{what} did not happen within {timeout_s:g} s")
        time.sleep(poll_s)

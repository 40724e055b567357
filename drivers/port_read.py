"""What a serial port holds now, in one system call.

pyserial's `in_waiting` (an ioctl) followed by `read(n)` (a select, then the read) is three
system calls and two Python layers per piece; the rig's readers take a piece every few
hundred microseconds in a lockstep run. pyserial opens a POSIX port non-blocking, so one
os.read says it all: bytes, or nothing yet.
"""

from __future__ import annotations

import os

import serial

READ_SIZE = 1 << 16


def read_now(port: serial.Serial, ready: bool = False) -> bytes:
    """The bytes waiting in `port` (b"" if none). `ready`: select() said the port is readable, so
    nothing means the other end hung up (a tty read with VMIN 0, pyserial's, returns nothing
    while no byte waits): SerialException then, as pyserial raises."""
    try:
        data = os.read(port.fileno(), READ_SIZE)
    except (BlockingIOError, InterruptedError):
        return b""
    except OSError as err:
        raise serial.SerialException(f"read failed: {err}") from err
    if not data and ready:  # readable and nothing: the other end hung up (pyserial says the same)
        raise serial.SerialException("device reports readiness to read but returned no data "
                                     "(device disconnected or multiple access on port?)")
    return data


__all__ = ["read_now"]

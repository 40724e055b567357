"""One connection to a stage for one controller's run: the CAN client, the telemetry
reader (its history feeds the reference sensor and the plans' traces, and a sink sends it
to the recording), the reference sensor, the CAN trace files, and (when simulated) the plant-sim
process with a watchdog that stops the run within a second if the process dies.

The CAN traffic of each session (a run, then each resume) goes to files of its own,
never overwritten: can-<controller>.asc and can-<controller>.log for the first,
can-<controller>-2.asc / .log for the next, ... The .log is the candump format that
`cantools decode` and can-utils read; the .asc is Vector's, for CANalyzer-style tools.

A simulated stage (the rig's own, or a station's plant-sim) is reset to its seed's
power-up state and run in lockstep (rig/lockstep.py): each controller's run then gives
the same results whatever ran before it and however busy the host is."""

from __future__ import annotations

import threading
from pathlib import Path

import can

from drivers import SOFT_LIMIT_M, StageClient, TelemetryReader
from drivers.errors import StageTimeout, TelemetryTimeout

from .errors import StageDied, StageFrozen, StationError, WrongStage
from .lockstep import LockstepClock
from .reference_sensor import EncoderReference, TelemetryReference
from .simulator import SimulatorProcess
from .station import Station
from .telemetry_file import TelemetryFile
from .telemetry_sink import RecordingSink

TRACE_FORMATS = (".asc", ".log")  # python-can's ASCWriter and CanutilsLogWriter (candump -L)


def session_stem(directory: Path, stem: str, suffixes: tuple[str, ...]) -> Path:
    """The first of stem, stem-2, stem-3, ... with no file of any of these suffixes yet."""
    n = 1
    while True:
        path = Path(directory) / (stem if n == 1 else f"{stem}-{n}")
        if not any(path.with_name(path.name + suffix).exists() for suffix in suffixes):
            return path
        n += 1


class Connection:
    def __init__(self, station: Station, seed: int, directory: Path, controller: str, recording=None,
                 can_log: bool = True, telemetry_file: bool = False, lockstep: bool = True):
        self.station, self.seed, self.directory = station, seed, Path(directory)
        self.lockstep = lockstep  # hold a simulated stage's clock (off: it runs free, as for a plain client)
        self.controller, self.recording, self.can_log = controller, recording, can_log
        self.save_telemetry = telemetry_file
        self.simulator: SimulatorProcess | None = None
        self._client: StageClient | None = None
        self.telemetry: TelemetryReader | None = None
        self.sink: RecordingSink | None = None
        self.telemetry_file: TelemetryFile | None = None
        self._loggers: list[can.Listener] = []
        self.clock: LockstepClock | None = None
        self._stop_watch = threading.Event()
        self._died: str | None = None

    def __enter__(self) -> Connection:
        try:
            self._open()
        except BaseException:
            self.close()
            raise
        return self

    @property
    def client(self) -> StageClient:
        """The CAN client of the open connection."""
        if self._client is None:
            raise RuntimeError("the connection to the stage is not open")
        return self._client

    @property
    def reference(self) -> TelemetryReference | EncoderReference:
        """The reference sensor the plans score against: the station's source, read from the telemetry."""
        if self.telemetry is None:
            raise StationError(f"station {self.station.name}: no telemetry, and the reference sensor "
                               f"({self.station.reference}) is read from it")
        if self.station.reference == "telemetry":
            return TelemetryReference(self.telemetry)
        return EncoderReference(self.telemetry)

    def _open(self) -> None:
        telemetry_port: str | None
        if self.station.simulated:
            self.simulator = SimulatorProcess(self.seed, extra_args=self.station.simulator_args,
                                            log_path=self.directory / "plant-sim.log").start()
            can_config, telemetry_port = self.simulator.can_config(), self.simulator.telemetry_port
            self._watch()
        else:
            can_config, telemetry_port = self.station.can, self.station.telemetry_port
        self._client = client = StageClient.open(**can_config)
        limit = self._soft_limit_m()
        client.travel_limits_m = (-limit, limit)
        if self.lockstep and (self.station.simulated or self.station.plant_sim):
            self.clock = LockstepClock(client)
            self.clock.start()  # before the telemetry reader opens: it drops what came before
            if self.clock.stage_seed is not None and self.clock.stage_seed != self.seed:  # a hand-started plant-sim's own
                raise WrongStage(f"the plant-sim of station {self.station.name!r} draws its stage from --seed "
                                 f"{self.clock.stage_seed}, and this run's seed is {self.seed}: start it with --seed "
                                 f"{self.seed}, or run with --seed {self.clock.stage_seed}")
            client.before_blocking = self.clock.run_to_event
        if self.can_log:
            stem = session_stem(self.directory, f"can-{self.controller}", TRACE_FORMATS)
            for suffix in TRACE_FORMATS:
                self._loggers.append(can.Logger(str(stem.with_name(stem.name + suffix))))
                client.add_listener(self._loggers[-1])
        if telemetry_port:
            if self.save_telemetry:
                stem = session_stem(self.directory, f"telemetry-{self.controller}", (".parquet",))
                self.telemetry_file = TelemetryFile(stem.with_name(stem.name + ".parquet"))
            self.sink = RecordingSink(self.recording, self.controller, telemetry_file=self.telemetry_file)
            self.telemetry = TelemetryReader(telemetry_port, self.station.telemetry_baudrate, sinks=(self.sink,))
            self.telemetry.stage_clock = client.clock_reaching  # readings are checked against the stage's clock
            if self.clock:
                self.telemetry.before_blocking = self.clock.run_to_trace_row

    def _soft_limit_m(self) -> float:
        """The station file's, else the simulated stage's own, else the drivers' default."""
        if self.station.soft_limit_mm is not None:
            return self.station.soft_limit_mm * 1e-3
        if self.simulator is not None:
            return float(self.simulator.endpoints.get("soft_limit_m", SOFT_LIMIT_M))
        return SOFT_LIMIT_M

    def _watch(self) -> None:
        """Turn the death of plant-sim into StageDied, whatever the rig waits on: the watchdog
        shuts the bus down, which wakes the waiting call (the Notifier's error reaches the
        client and the lockstep clock); __exit__ then names the death."""

        def watch():
            while not self._stop_watch.wait(0.2):
                if self._died is None and not self.simulator.alive():
                    self._died = self.simulator.death_note()
                if self._died is not None and self._client is not None:
                    try:  # wakes the blocked call, which then raises StageDied
                        self._client.bus.shutdown()
                    except (can.CanError, OSError):
                        pass  # the adapter's other end is gone with the stage: closing it may fail, nothing to save
                    return

        threading.Thread(target=watch, name="plant-sim watchdog", daemon=True).start()

    @property
    def deterministic(self) -> bool:
        """Whether the same commands give the same results, bit for bit (a simulated stage in lockstep)."""
        return self.clock is not None

    def check(self) -> None:
        if self._died:
            raise StageDied(self._died)

    def close(self) -> None:
        self._stop_watch.set()
        if self.clock is not None and self.simulator is None:
            try:
                self.clock.release()  # a station's plant-sim: free running again for whoever comes next
            except Exception:
                pass
        for closer in (self._client, self.telemetry):
            if closer is not None:
                try:
                    closer.close()
                except Exception:
                    pass
        unsent = None
        if self.sink is not None:
            try:
                self.sink.close()  # after the reader: nothing comes in any more
            except Exception as err:  # raised once the rest is closed too
                unsent = err
        unwritten = None
        for stop in (*(logger.stop for logger in self._loggers),
                     *((self.telemetry_file.close,) if self.telemetry_file is not None else ())):
            try:
                stop()
            except OSError as err:  # a full disk: the stage is stopped all the same, then it is said
                unwritten = unwritten or err
        if self.simulator is not None:
            self.simulator.stop()
        if unwritten is not None:
            raise unwritten
        if unsent is not None:
            raise unsent

    def __exit__(self, kind, error, tb):
        self.close()
        if error is None or isinstance(error, (StageDied, KeyboardInterrupt)) or self.simulator is None:
            return
        if self.simulator.killed and isinstance(error, StageTimeout):  # TelemetryTimeout is one too
            # it was alive but frozen; our own kill ended it, which is no death to report
            waited = self._client.timeout * (1 + self._client.retries) if self._client else 0.0
            what = "no telemetry" if isinstance(error, TelemetryTimeout) else f"no ACK within {waited:g} s"
            raise StageFrozen(f"the stage stopped answering: {what} ({error}); {self.simulator.death_note()}") from error
        if self._simulator_died():
            raise StageDied(self.simulator.death_note()) from error

    def _simulator_died(self) -> bool:
        """Whether the simulated stage had gone before we stopped it (a broken bus is then
        its death, not the cause). Called after close(), which stops a live one with SIGTERM
        (and kills it if that does not end it: our own doing, not its death)."""
        return self._died is not None or (self.simulator is not None and self.simulator.died)

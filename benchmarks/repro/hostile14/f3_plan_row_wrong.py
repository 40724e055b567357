"""F3: F2 carried through the plans' own scoring (test_plans.base: move_and_wait, reference_after_dwell,
target_row) in lockstep with telemetry, as rig/connection.py wires it. One lost MOVE_DONE_TIME plus a
forged one stamped just after the MOVE was sent: the reference is read 500 ms after that tick, mid-move,
and target_row records a row (pass False, error of millimetres) for a move that really landed within
tolerance. No error. Usage: python f3_plan_row_wrong.py"""
import threading

from drivers import TelemetryReader, protocol
from rig.reference_sensor import TelemetryReference
from test_plans.base import PlanContext, move_and_wait, reference_after_dwell, target_row
from common import Bench, DropOnce, frame

TIME_ID = protocol.message("MOVE_DONE_TIME").frame_id
DONE_ID = protocol.message("MOVE_DONE").frame_id
STAGE_IDS = {protocol.message(n).frame_id for n in ("ACK", "PONG", "MOVE_DONE", "MOVE_DONE_TIME", "STATUS",
                                                     "STATUS_CLOCK", "FAULT", "PUSHED")}
link = {}
armed = threading.Event()


def wrap(t):
    link["t"] = DropOnce(t, lambda f: armed.is_set() and f.arbitration_id == TIME_ID)
    return link["t"]


b = Bench(lockstep=True, telemetry=True, wrap=wrap)
state = {"gen": 0, "seen": 0}


def on(msg):
    if msg.arbitration_id not in STAGE_IDS:
        return
    state["gen"] += 1
    m, f = protocol.decode(msg)
    name = m.name
    if name == "PONG":
        state["seen"] = max(state["seen"], f["tick"])
    if name == "MOVE_DONE" and armed.is_set():
        gen = state["gen"]

        def later():
            if state["gen"] == gen:  # its time half never came
                b.send(frame("MOVE_DONE_TIME", seq_low=f["seq"] & 0xFF, settle_ticks=7,
                             tick=(state["seen"] + 8) & protocol.CLOCK_MASK))
        threading.Timer(0.003, later).start()


b.listen(on)
c = b.client
tel = TelemetryReader(b.sim.telemetry.path)
tel.stage_clock = c.clock_reaching
tel.before_blocking = b.clock.run_to_trace_row
rows = []
ctx = PlanContext(client=c, reference=TelemetryReference(tel), controller="smc-ft", seed=0,
                  options={"telemetry_divider": 10, "tolerance_um": 2.0}, record_target=rows.append,
                  trace=tel.between)
try:
    c.set_controller("X", "smc-ft")
    c.set_telemetry_rate(10)
    for i, target in enumerate([10e-3, -15e-3]):
        if i == 1:
            armed.set()  # the second move's time half is lost
        results = move_and_wait(ctx, {"X": target})
        ticks, reference = reference_after_dwell(ctx, results)
        row = target_row(ctx, "random", "X", i, target, results["X"], reference["X"])
        rows.append(row)
        print(f"row {i}: target {row['target_mm']:.3f} mm encoder {row['encoder_mm']:.4f} mm reference "
              f"{row['reference_mm']:.4f} mm error {row['error_um']:+.1f} um settle {row['settle_time_s']*1e3:.1f} ms "
              f"pass={row['pass']} tick={row['tick']}")
    real = protocol.decode(link["t"].dropped[0])[1]
    print("the stage's own (lost) MOVE_DONE_TIME of the 2nd move:", real)
    print("RESULT: row 1 recorded with no error raised;",
          "WRONG VERDICT" if abs(results["X"].position_m - target) < 2e-6 and not rows[-1]["pass"] else "check")
except Exception as err:
    print("RAISED", type(err).__name__, err)
finally:
    tel.close()
    b.close()

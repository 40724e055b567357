"""F4: the simulator freezes (its server thread stops serving) while the rig waits on a lockstep grant;
a second node answers each of the rig's SIM_CONTROL resends with SIM_CLOCK running=1 ("still running").
LockstepClock._request takes each as a sign of life and never raises StageTimeout (4 s otherwise).
Usage: python f4_frozen_sim_kept_alive.py [forge|noforge]   (gives up after 20 s)"""
import os
import sys
import threading
import time

from plant_sim.bench import sim_protocol
from common import Bench, CTRL_ID

forge = (sys.argv[1] if len(sys.argv) > 1 else "forge") == "forge"
b = Bench(lockstep=True)
c = b.client
c.ping()
c.move("X", 20e-3)
b.sim._stop.set()
b.sim._thread.join(5)  # frozen: no more answers from the simulator
print("simulator thread alive:", b.sim._thread.is_alive())


def on(msg):
    if forge and msg.arbitration_id == CTRL_ID:
        f = sim_protocol.decode(msg)
        b.send(sim_protocol.encode(sim_protocol.CLOCK, seq=f["seq"], lockstep=1, running=1, tick=b.clock.tick))


b.listen(on)
result = {}


def wait():
    try:
        result["r"] = c.wait_done("X", timeout_s=600)
    except Exception as err:
        result["r"] = err


t0 = time.monotonic()
th = threading.Thread(target=wait, daemon=True)
th.start()
th.join(20)
print(f"after {time.monotonic() - t0:.1f} s:", "STILL WAITING (no StageTimeout)" if th.is_alive()
      else f"{type(result['r']).__name__}: {result['r']}")
os._exit(0)

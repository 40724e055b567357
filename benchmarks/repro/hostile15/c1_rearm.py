"""Claim 1 finding: the sample that re-arms an IDLE SMC axis' settled hold is passed over.

A nudge (under the push threshold) moves the held axis out of its hold's band; it comes to
rest before `still` reaches settle_ticks. holds() is true (rearms_hold() is still false),
held_ticks() is NEVER for IDLE, so the batch passes over the sample where `still` reaches
settle_ticks and arm_hold() runs: hold_enc / hold_u stay stale until the next sample that runs.
Changing the SMC gains in between (SET_SMC while idle) makes it visible in the voltage and the
position: the stage run sample by sample keeps the hold armed with the old gains, the batch
re-arms it late, with the new ones."""
from common import StageParams, make, run_mode, with_overrides

params = with_overrides(StageParams(), {"smc.hold_band_counts": 1, "firmware.settle_ticks": 2000})
out = {}
for mode in (("trace", 1, 0), "step", "batch"):
    st = make(mode, 3, params)
    st.set_controller("X", "smc")
    st.move("X", 1.0e-3)
    st.run_until_done("X")
    st.run(1000)
    st.push("X", 1.3, 0.002)          # ~4 counts: out of the 1-count band, under the 25-count push threshold
    run_mode(st, mode, 5000)
    r = st._axes[0]
    a = (st.tick, int(r["enc"]), int(r["hold_enc"]), float(r["hold_u"]), float(r["u"]))
    st.set_smc("X", 1.0, 0.0077, 2.0, 20e-6)   # new mu while idle
    run_mode(st, mode, 3000)
    b = (st.tick, float(r["u"]), st.true_position_m("X"), st.encoder_counts("X"))
    out[str(mode)] = (a, b)
    print(f"{str(mode):16s} after nudge: tick,enc,hold_enc,hold_u,u = {a}\n{'':16s} after SET_SMC + 3000: tick,u,x,counts = {b}")
print("trace(1) == step:", out["('trace', 1, 0)"] == out["step"], "  trace(1) == batch:", out["('trace', 1, 0)"] == out["batch"])

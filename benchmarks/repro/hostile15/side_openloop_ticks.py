"""S1: physics._end_sample decremented rec.ol_ticks too (since 9b960a9), so an
OPEN_LOOP drive of N ticks applied its volts for ~N/2 samples while the axis moved."""
from common import Stage
for volts, n in ((6.0, 100), (6.0, 10), (0.5, 100)):
    st = Stage(seed=0)
    st.open_loop("X", volts, n)
    driven = 0
    for _ in range(3 * n):
        st.run(1)
        driven += st.voltage("X") == volts
    print(f"open_loop(X, {volts} V, {n} ticks): the drive was at {volts} V for {driven} samples")

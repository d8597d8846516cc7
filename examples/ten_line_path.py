"""The ten-line Python path: learn a vehicle's setpoint shift from another vehicle's flight.

Vehicle A flies a scaled copy of the route; vehicle B learns from A's flight (the exact
law, A one sample ahead) the shift that makes it track the route, and flies with and
without it. Run with ``MPLBACKEND=Agg python examples/ten_line_path.py``: it prints the
largest per-axis ratio of B's RMS tracking error with the shift to without (well under
0.05).
"""

# the ten lines as issue 17 writes them:
# fmt: off
import numpy as np, control, pmol
dt = 0.01
A = pmol.VehicleModel.from_control("A", control.tf([16], [1, 2.96, 16]), dt)
B = pmol.VehicleModel.from_control("B", control.tf([36], [1, 7.2, 36]), dt)
route = pmol.Route([[0, 0, 0], [1, 0, 0], [1, 1, 0.5]], shape="minjerk", segment_time=1.5).sample(dt)
src = pmol.fly(A, route.transformed(scale=[2, 0.5, 0.5], start=[4, 0, 0]))
learned = pmol.learn_shift(B, [src], law="exact", lead=1)
before, after = pmol.fly(B, route), pmol.fly(B, route, shift=learned)
assert type(src) is type(before) is type(after), (type(src), type(after))
assert abs(after.dt - dt) < 1e-12 and after.pos.shape[1] == 3
frame = after.to_frame()
fig = after.plot(compare=before)
ratio = after.rms_error / before.rms_error
print(f"{float(np.max(ratio)):.3e}")   # well under 0.05
# fmt: on

"""Limits: keep a learned shift within what the vehicle may be commanded.

Vehicle B learns its shift from vehicle A's flight (as in ``ten_line_path.py``) on a
fast route; the learned shift asks for more than B may do. The limits QP
(:func:`pmol.limits.constrain_shift`) finds the shift closest to it in tracking cost
whose commanded setpoint stays within ``max_shift`` (m), ``max_speed`` (m/s) and
``max_accel`` (m/s^2), and whose predicted flight stays inside a geofence. The result,
a :class:`pmol.limits.ConstrainedShift`, says which limits were active where, and
:func:`pmol.fly` flies it as it flies a learned shift. Run with
``MPLBACKEND=Agg python examples/limits.py [OUT_DIR]``.
"""

import sys
from pathlib import Path

import control
import numpy as np

import pmol
from pmol.limits import constrain_shift, setpoint_quantities

dt = 0.01
A = pmol.VehicleModel.from_control("A", control.tf([16], [1, 2.96, 16]), dt)
B = pmol.VehicleModel.from_control("B", control.tf([36], [1, 7.2, 36]), dt)
route = pmol.Route([[0, 0, 0], [1, 0, 0], [1, 1, 0.5]], segment_time=0.8).sample(dt)
src = pmol.fly(A, route.transformed(scale=[2, 0.5, 0.5], start=[4, 0, 0]))
learned = pmol.learn_shift(B, [src], law="exact", lead=1)

limits = dict(max_shift=0.3, max_speed=3.0, max_accel=60.0, geofence_max=[1.02, 1.02, 0.6])
bounded = constrain_shift(B.discrete, route.positions, learned.shift, dt, start=route.start,
                          **limits)  # fmt: skip
print(bounded.message)
print(bounded.to_frame()[["limit", "axis", "bound", "active_samples", "peak_before", "peak_after"]])

none, free, kept = (pmol.fly(B, route, shift=s) for s in (None, learned, bounded))
q = setpoint_quantities(route.positions, bounded.shift, dt, start=route.start)
big, small = np.abs(learned.shift).max(), np.abs(bounded.shift).max()
print(f"max |shift| {big:.3f} m learned, {small:.3f} m within the limits; "
      f"max setpoint speed {np.abs(q['max_speed']).max():.2f} m/s")  # fmt: skip
for name, f in (("no shift", none), ("learned shift", free), ("within the limits", kept)):
    print(f"{name:>18}: RMS error per axis {np.array2string(1e3 * f.rms_error, precision=3)} mm, "
          f"max position {np.round(f.pos.max(axis=0), 3)} m")  # fmt: skip
assert np.abs(bounded.shift).max() <= limits["max_shift"] + 1e-9
assert np.all(kept.pos.max(axis=0) <= np.asarray(limits["geofence_max"]) + 1e-6)
assert np.all(kept.rms_error < none.rms_error)  # still far better than no shift
if len(sys.argv) > 1:
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    kept.plot(compare=free).savefig(out / "limits.png", dpi=90)
    bounded.plot().savefig(out / "limits_shift.png", dpi=90)

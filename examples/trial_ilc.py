"""Trial-to-trial ILC: a vehicle learns its shift by flying the same route again and again.

The nominal model of vehicle B is off: the true loop has an extra first-order lag. The
norm-optimal ILC law, designed on the nominal model, updates the shift from the error of
each flight; the error falls trial by trial. The result (:class:`pmol.ilc.TrialsResult`)
is a result like every other (``ok``, ``message``, ``plot()``, ``to_frame()``) and each
trial is a :class:`pmol.Flight` (``result.flights``). Run with
``MPLBACKEND=Agg python examples/trial_ilc.py [OUT_DIR]``.
"""

import sys
from pathlib import Path

import control
import numpy as np

import pmol
from pmol.ilc import run_trials

dt = 0.01
nominal = pmol.VehicleModel.from_control("B", control.tf([36], [1, 7.2, 36]), dt)
lag = control.tf([36 * 20], np.polymul([1, 7.2, 36], [1, 20]))  # the truth: a 20 rad/s lag more
truth = pmol.VehicleModel.from_control("B-true", lag, dt)
route = pmol.Route([[0, 0, 0], [1, 0, 0], [1, 1, 0.5]], segment_time=1.5).sample(dt)

result = run_trials(
    truth, nominal, route, trials=6, law="norm-optimal", rng=np.random.default_rng(0)
)
print(result.message)
print(result.to_frame()[["trial", "rms_m", "rms_from_t1_m", "shift_max_m"]])
first, last = result.flights[0], result.flights[-1]
print(f"per-axis RMS error, trial 0: {np.round(1e3 * first.rms_error, 2)} mm; "
      f"trial {len(result.flights) - 1}: {np.round(1e3 * last.rms_error, 3)} mm")  # fmt: skip
assert result.ok and result.rms_from_t1[-1] < 0.1 * result.rms_from_t1[0]
if len(sys.argv) > 1:
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    result.plot().savefig(out / "ilc_trials.png", dpi=90)
    last.plot(compare=first).savefig(out / "ilc_first_and_last.png", dpi=90)

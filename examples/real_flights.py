"""Learn the next flight of a route from the last real one: a Crazyflie flown twice.

Run: ``python examples/real_flights.py [OUT_DIR]`` with the shared data beside the
repository (``../shared/data/crazyflie``) or ``PMOL_SHARED`` pointing at it.

The Crazyflie flew the same fast circle twice (NanoBench's ``B2_circle_fast`` rep2 and
rep3). pmol learns from rep2 alone the shift that rep3 should fly, then we look at what
rep3 actually did: the error it flew without a shift, and the error the shift is
predicted to leave by a model fitted to rep3 (a flight the learner never saw).
"""

import os
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import cont2discrete, lfilter

import pmol
from pmol.learn import learn_from_data

out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(".")
root = Path(os.environ.get("PMOL_SHARED", Path(__file__).resolve().parents[2] / "shared"))
folder = root / "data" / "crazyflie"

last = pmol.load_flight(folder / "B2_circle_fast_rep2.csv")  # the flight we have
nxt = pmol.load_flight(folder / "B2_circle_fast_rep3.csv")  # the flight to improve
learned = learn_from_data(None, [last], route=nxt.route)  # placed, filtered, flyable
print(learned.message)
for a in learned.alignments:
    print("route found in the last flight:", a.to_dict()["placements"])
pmol.io.write_shift(out / "shift.csv", learned, learned.route, header=learned.header())


def loop(th, u, dt):
    """A 2nd-order loop with dead time (tau s, wn rad/s, zeta, K), from rest."""
    tau, wn, z, k = th
    b, a, _ = cont2discrete(([k * wn * wn], [1, 2 * z * wn, wn * wn]), dt, method="zoh")
    t = np.arange(u.size) * dt
    return lfilter(np.ravel(b), np.ravel(a), np.interp(t - tau, t, u, left=0.0))


# judge on the next flight: its error, and what the shift would have removed, by a model
# of rep3 fitted here (independent of the learner)
e = nxt.route - nxt.pos
fly = np.flatnonzero(nxt.setpoint[:, 2] > 0.45)
w = slice(fly[0] + 200, fly[-1] + 1)
pred = np.empty_like(e)
for i in range(3):
    u, y = nxt.setpoint[:, i], nxt.pos[:, i]
    th = least_squares(
        lambda th, u=u, y=y: loop(th, u - y[0], nxt.dt) + y[0] - y,
        [0.05, 2.5, 0.6, 1.0],
        bounds=([0, 0.1, 0.05, 0.3], [2, 60, 4, 3]),
    ).x
    pred[:, i] = e[:, i] - loop(th, learned.shift[:, i], nxt.dt)
ratio = np.sqrt(np.mean(pred[w] ** 2, axis=0) / np.mean(e[w] ** 2, axis=0))
print("next flight, predicted RMS error with the shift / without, x y z:", np.round(ratio, 3))
assert np.all(ratio < 0.35), ratio  # the data's ceilings: 0.12, 0.14, 0.23

import matplotlib.pyplot as plt  # noqa: E402

fig, axs = plt.subplots(3, 1, sharex=True, figsize=(9, 6.5), layout="constrained")
for i, ax in enumerate(axs):
    ax.plot(nxt.t, e[:, i], lw=0.9, label="rep3 as flown (no shift)")
    ax.plot(nxt.t, pred[:, i], lw=0.9, label="rep3 with the shift learned from rep2 (predicted)")
    ax.plot(nxt.t, learned.shift[:, i], lw=0.9, ls="--", label="shift")
    ax.set_ylabel(f"{'xyz'[i]} error (m)")
    ax.grid(alpha=0.3)
axs[0].legend(fontsize=8)
axs[-1].set_xlabel("t (s)")
fig.savefig(out / "real_flights.png", dpi=110)
learned.plot().savefig(out / "shift.png", dpi=110)

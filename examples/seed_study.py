"""A seed study: the seed paper's Sec. IV study, by the seed's law and by the exact one.

The training vehicle (``wn = 4 rad/s, zeta = 0.37``) flies ahead of the target; the target
learns its shift from it, once by the seed's law (its high-gain approximations) and once
by the exact law, on the seed's step route and on a minimum-jerk route through the same
waypoints. Each row is a :class:`pmol.studies.seed.StudyRow`, a result (``ok``,
``message``, ``warnings``, ``plot()``, ``to_frame()``) holding its scenario run. On the
step route the learned shift is a train of huge spikes (a step has no finite inverse):
the flyability guard says so and the row is not ok. Run with
``MPLBACKEND=Agg python examples/seed_study.py [OUT_DIR]`` (the figures go to ``OUT_DIR``).
"""

import sys
from pathlib import Path

import pandas as pd

from pmol.studies.seed import SEED_TARGET_OVERSHOOT, reproduce_seed

rows = reproduce_seed(shapes=("minjerk", "step"), studies=("IV",))
for row in rows:
    print(f"{'ok    ' if row.ok else 'NOT ok'} {row.message}")
print(f"(the seed reports a target overshoot of {SEED_TARGET_OVERSHOOT:.4f} m on its route)")
table = pd.concat([row.to_frame() for row in rows], ignore_index=True)
print(table[["shape", "law", "rms_m", "rms_nolearn_m", "target_overshoot_m", "max_shift_m"]])

smooth = {row.law: row for row in rows if row.shape == "minjerk"}
assert all(row.ok for row in smooth.values())
# the exact law is exact on the models: it leaves only rounding of the error
assert smooth["exact"].rms_m < 1e-9 * smooth["exact"].rms_nolearn_m
assert smooth["seed"].rms_m < 0.5 * smooth["seed"].rms_nolearn_m
assert not any(row.ok for row in rows if row.shape == "step")  # the guard's verdict
if len(sys.argv) > 1:
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    for row in rows:
        row.plot().savefig(out / f"seed_{row.study}_{row.shape}_{row.law}.png", dpi=90)

"""A live flight on loopback: a learner node and the vehicles as processes over Zenoh.

The built-in scenario ``seed_unified`` flies live: one process per vehicle and one for the
learner, talking over Zenoh on 127.0.0.1 (signed messages, a virtual clock: as fast as the
messages go). The target learns its shift while its source flies one sample ahead. The
live flight equals the batch run (:func:`pmol.run_scenario`) to 1e-9 m, and each node's
record is a :class:`pmol.Flight` file. Needs the ``live`` extra (``pip install
"pmol[live]"``). Run with ``MPLBACKEND=Agg python examples/live_loopback.py [OUT_DIR]``.
"""

import sys
import tempfile
from pathlib import Path

import numpy as np

import pmol
from pmol.live import live_demo  # the live package's public API
from pmol.scenario import builtin_text, load_builtin

sc = load_builtin("seed_unified")
with tempfile.TemporaryDirectory(prefix="pmol-live-") as tmp:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tmp)
    demo = live_demo(sc, builtin_text("seed_unified"), out, fast=True, timeout=300.0)
    print(demo.summary())
    target = pmol.Flight.load(out / "target.csv")  # what the target recorded, live
batch = pmol.run_scenario(sc)
print(f"live - batch: max |shift| {np.abs(target.shift - batch.target.shift).max():.2e} m, "
      f"max |pos| {np.abs(target.pos - batch.target.pos).max():.2e} m")  # fmt: skip
assert np.allclose(target.shift, batch.target.shift, rtol=0, atol=1e-9)
assert np.allclose(target.pos, batch.target.pos, rtol=0, atol=1e-9)

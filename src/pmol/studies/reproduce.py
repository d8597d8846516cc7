"""The seed's three numerical studies (Sections III, IV and V), run and compared.

The seed (Zheng, Chen, Liang, DSCC 2019) reports its results as figures. Its
source holds the data of two of them (:mod:`pmol.studies.seed_figures`): the
references of Sec. III (Fig. 2) and the references and flown paths of Sec. IV
(Fig. 5). Read off them:

* the training vehicle's peak on a 1 m step: 1.286 m, which a 2nd-order closed
  loop with ``wn = 4 rad/s, zeta = 0.37`` reproduces;
* the target's overshoot with learning on the same route: 0.0155 m (its path
  reaches x = 3.5155 m on the step to 3.5 m).

Each study is flown with the seed's law (its high-gain approximations) and with
the exact law, on the seed's step routes (sharp turns, 3 s per segment) and on
minimum-jerk routes of the same waypoints. :func:`compare_with_seed` then puts
the seed's own curves beside pmol's (:mod:`pmol.studies.seed_compare`): distances,
the step routes' segment time fitted to the seed's training path, and a search of
the choices the seed does not state for its target overshoot.

The parts: :mod:`pmol.studies.reproduce_studies` (the studies and their runs),
:mod:`pmol.studies.reproduce_compare` (against the seed's figure data) and
:mod:`pmol.studies.reproduce_output` (the tables, figures and output folder). Every
name defined here before is importable from here still.
"""

from __future__ import annotations

from pmol.studies.reproduce_compare import SeedComparison, compare_with_seed
from pmol.studies.reproduce_output import comparison_table, seed_table, write_reproduction
from pmol.studies.reproduce_output import load_fig2 as load_fig2  # re-exported
from pmol.studies.reproduce_output import overlay_figures as overlay_figures  # re-exported
from pmol.studies.reproduce_studies import (
    SEED_TARGET_OVERSHOOT as SEED_TARGET_OVERSHOOT,  # re-exported
)
from pmol.studies.reproduce_studies import (
    SEED_TRAINING_PEAK as SEED_TRAINING_PEAK,  # re-exported
)
from pmol.studies.reproduce_studies import (
    STUDIES,
    StudyRow,
    overshoot,
    reproduce_seed,
    study_scenario,
)

__all__ = [
    "STUDIES",
    "StudyRow",
    "SeedComparison",
    "study_scenario",
    "reproduce_seed",
    "compare_with_seed",
    "overshoot",
    "comparison_table",
    "seed_table",
    "write_reproduction",
]

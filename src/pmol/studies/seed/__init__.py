"""The seed's three numerical studies (Sections III, IV and V), run and compared.

The seed (Zheng, Chen, Liang, DSCC 2019) reports its results as figures. Its
source holds the data of two of them (:func:`load_seed_figures`): the
references of Sec. III (Fig. 2) and the references and flown paths of Sec. IV
(Fig. 5). Read off them:

* the training vehicle's peak on a 1 m step: 1.286 m, which a 2nd-order closed
  loop with ``wn = 4 rad/s, zeta = 0.37`` reproduces;
* the target's overshoot with learning on the same route: 0.0155 m (its path
  reaches x = 3.5155 m on the step to 3.5 m).

Each study is flown with the seed's law (its high-gain approximations) and with
the exact law, on the seed's step routes (sharp turns, 3 s per segment) and on
minimum-jerk routes of the same waypoints. :func:`compare_with_seed` then puts
the seed's own curves beside pmol's (:func:`path_distance`): distances,
the step routes' segment time fitted to the seed's training path, and a search of
the choices the seed does not state for its target overshoot.

The studies and their runs: :data:`STUDIES`, :class:`StudyRow`, :func:`study_scenario`,
:func:`reproduce_seed`, :func:`overshoot` (:data:`SEED_TRAINING_PEAK`,
:data:`SEED_TARGET_OVERSHOOT`). Against the seed's figure data: :func:`compare_with_seed`
(:class:`SeedComparison`), :func:`load_seed_figures`, :func:`path_distance`. The tables,
figures and output folder: :func:`comparison_table`, :func:`seed_table`,
:func:`write_reproduction`, :func:`load_fig2`, :func:`overlay_figures`. Every one of the
seed's six figures, drawn beside its data with a caption of what matches:
:func:`seed_gallery` (:data:`GALLERY`, :class:`GalleryFigure`), :func:`write_gallery`.
"""

from pmol.studies.seed._compare import SeedComparison, compare_with_seed
from pmol.studies.seed._distances import path_distance, seed_numbers, verdict
from pmol.studies.seed._figures import load_seed_figures, parse_seed_figures
from pmol.studies.seed._gallery import (
    GALLERY,
    GalleryFigure,
    load_fig2,
    overlay_figures,
    seed_gallery,
    write_gallery,
)
from pmol.studies.seed._output import (
    comparison_table,
    seed_table,
    write_reproduction,
)
from pmol.studies.seed._studies import (
    SEED_TARGET_OVERSHOOT,
    SEED_TRAINING_PEAK,
    STUDIES,
    StudyRow,
    overshoot,
    reproduce_seed,
    study_scenario,
)

__all__ = [
    "SeedComparison",
    "compare_with_seed",
    "path_distance",
    "seed_numbers",
    "verdict",
    "load_seed_figures",
    "parse_seed_figures",
    "GALLERY",
    "GalleryFigure",
    "seed_gallery",
    "write_gallery",
    "comparison_table",
    "load_fig2",
    "overlay_figures",
    "seed_table",
    "write_reproduction",
    "SEED_TARGET_OVERSHOOT",
    "SEED_TRAINING_PEAK",
    "STUDIES",
    "StudyRow",
    "overshoot",
    "reproduce_seed",
    "study_scenario",
]

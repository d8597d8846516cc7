"""Studies: many scenarios at once, and the seed paper's reproduction.

Sweeps
    :func:`load_sweep` / :func:`parse_sweep` (a sweep file: a base scenario and the axes
    of overrides, :func:`apply_overrides`, :func:`resolve`, :func:`check_value`,
    :func:`column_name`), :func:`run_sweep` (cases run, batched where they share a
    fleet: :func:`run_fleet`, :func:`fleet_run`, :func:`batchable`; resumable results
    in a store, :func:`store_for`, :func:`metrics_row`, :func:`column_orders`; what it
    did: a :class:`SweepOutcome`), and :func:`write_summary` (:data:`METRICS`; a
    :class:`SweepSummary`).
Source selection
    :func:`select_sources` (a :class:`Selection`), :func:`predict_scenario` (a
    :class:`Prediction`).
The seed's studies
    :mod:`pmol.studies.seed`: the seed paper's three studies, run and compared with its
    figures.
"""

from pmol.studies._batch import batchable, fleet_run, run_fleet
from pmol.studies._execute import SweepOutcome, column_orders, metrics_row, run_sweep, store_for
from pmol.studies._overrides import apply_overrides, check_value, column_name, resolve
from pmol.studies._select import Prediction, Selection, predict_scenario, select_sources
from pmol.studies._summary import METRICS, SweepSummary, write_summary
from pmol.studies._sweep import load_sweep, parse_sweep

__all__ = [
    "SweepOutcome",
    "SweepSummary",
    "Prediction",
    "Selection",
    "batchable",
    "fleet_run",
    "run_fleet",
    "column_orders",
    "metrics_row",
    "run_sweep",
    "store_for",
    "apply_overrides",
    "check_value",
    "column_name",
    "resolve",
    "predict_scenario",
    "select_sources",
    "METRICS",
    "write_summary",
    "load_sweep",
    "parse_sweep",
]

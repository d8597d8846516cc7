"""Reports: the files, tables, figures and HTML pages of runs.

Run output
    :func:`write_run` (a run's directory: metrics, series, records, written whole),
    :func:`write_series_csv`, :func:`json_dumps`, :func:`figure_files`, :func:`load_json`.
HTML pages
    :class:`Report` and :class:`Section` (a self-contained page, :func:`format_number`,
    :func:`figure_data_uri`); :func:`build_report` / :func:`write_report` (the page of a
    run, with :func:`derived_checks`), :func:`identify_report`, :func:`learn_report`,
    :func:`data_learn_report`,
    :func:`reproduce_report` (the seed reproduction).
Figures
    :func:`run_figures`, :func:`save_figures`, :func:`save_figure` (:data:`FORMATS`);
    :func:`timeseries_figure`, :func:`routes_figure`, :func:`bode_figure`,
    :func:`convergence_figure`, :func:`trials_figure`, :func:`learn_figure`,
    :func:`overlay_figure`, :func:`seed_bode_figure` (:data:`SEED_BODE_COLORS`),
    :func:`learning_loop_figure` (the seed's figures); :func:`channel_groups` (which
    response channels share a panel); :data:`COLORS`.
"""

from pmol.reports._fig_freq import bode_figure, channel_groups, convergence_figure
from pmol.reports._fig_routes import routes_figure
from pmol.reports._fig_seed import SEED_BODE_COLORS, overlay_figure, seed_bode_figure
from pmol.reports._fig_seed_loop import learning_loop_figure
from pmol.reports._fig_time import learn_figure, timeseries_figure, trials_figure
from pmol.reports._figures import FORMATS, run_figures, save_figure, save_figures
from pmol.reports._html import (
    Report,
    Section,
    figure_data_uri,
    figure_files,
    format_number,
    load_json,
)
from pmol.reports._output import json_dumps, write_run, write_series_csv
from pmol.reports._pages import build_report, derived_checks, write_report
from pmol.reports._pages_files import data_learn_report, identify_report, learn_report
from pmol.reports._pages_seed import reproduce_report
from pmol.reports._style import COLORS

__all__ = [
    "bode_figure",
    "channel_groups",
    "convergence_figure",
    "routes_figure",
    "SEED_BODE_COLORS",
    "overlay_figure",
    "seed_bode_figure",
    "learning_loop_figure",
    "learn_figure",
    "timeseries_figure",
    "trials_figure",
    "FORMATS",
    "run_figures",
    "save_figure",
    "save_figures",
    "Report",
    "Section",
    "figure_data_uri",
    "figure_files",
    "format_number",
    "load_json",
    "json_dumps",
    "write_run",
    "write_series_csv",
    "build_report",
    "derived_checks",
    "write_report",
    "identify_report",
    "learn_report",
    "data_learn_report",
    "reproduce_report",
    "COLORS",
]

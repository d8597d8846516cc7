"""The figures carry what the issue asks of them, checked on the artists they draw."""

from __future__ import annotations

import numpy as np
import pytest

from pmol.models import VehicleModel
from pmol.reports import bode_figure, channel_groups, run_figures, save_figures
from pmol.scenario import parse_scenario, run_scenario

from conftest import COUPLED, SEED_A, SEED_B

DT = 0.01


def _data(**over) -> dict:
    data = {
        "name": "fig",
        "dt": DT,
        "reference": {
            "waypoints": [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 0, 0]],  # a closed route
            "shape": "minjerk",
            "segment_time": 1.0,
            "final_hold": 0.5,
        },
        "vehicles": {"A": SEED_A, "B": SEED_B},
        "target": {"vehicle": "B"},
        "sources": [{"vehicle": "A", "scale": [2.0, 0.5, 0.5], "start": [4, 0, 0], "lead": 1}],
        "learning": {"law": "exact"},
    }
    data.update(over)
    return data


def test_an_unflyable_shift_is_flagged_with_the_guards_verdict():
    # the seed's step route with the exact law: shifts of about 1,000 m, alternating
    from pmol.studies.seed import study_scenario

    data = study_scenario("IV", "exact", "step")
    data["reference"]["waypoints"] = data["reference"]["waypoints"][:3]
    res = run_scenario(parse_scenario(data), guard="warn")
    assert not res.guard["target"].ok
    ts = run_figures(res)["timeseries"]
    shift_x = [ax for ax in ts.axes if ax.get_ylabel() == "shift x (m)"][0]
    note = " ".join(t.get_text() for t in shift_x.texts)
    assert "not flyable" in note and shift_x.get_yscale() == "symlog"
    # a smooth route's shift passes: no note
    ok = run_scenario(parse_scenario(_data()))
    ts = run_figures(ok)["timeseries"]
    assert not any("not flyable" in t.get_text() for ax in ts.axes for t in ax.texts)


def test_channel_groups_merge_identical_axes_and_keep_couplings():
    f = np.logspace(-2, 1, 50)
    seed = VehicleModel.from_table("A", SEED_A, DT).frequency_response(f)
    assert channel_groups([seed]) == [[(0, 0), (1, 1), (2, 2)]]
    coupled = VehicleModel.from_table("C", COUPLED, DT).frequency_response(f)
    groups = channel_groups([seed, coupled])
    # three different diagonals, then the two couplings: z -> y (P[y, z]) and x -> z (P[z, x])
    assert groups == [[(0, 0)], [(1, 1)], [(2, 2)], [(1, 2)], [(2, 0)]]


def test_bode_shows_only_channels_with_data():
    models = [VehicleModel.from_table(n, t, DT) for n, t in (("A", SEED_A), ("C", COUPLED))]
    fig = bode_figure(models)
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert not any("no coupling" in t for t in texts)
    assert len(fig.axes) == 2 * 5  # magnitude and phase per channel group, no empty panel
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert any("z setpoint → y position" in t for t in titles)
    assert all(ax.get_ylabel() in ("magnitude (dB)", "phase (deg)") for ax in fig.axes)


def test_run_figures_show_filters_limits_and_every_trial(tmp_path):
    lim = parse_scenario(_data(limits={"max_speed": 2.0, "max_accel": 8.0}))
    res = run_scenario(lim)
    figs = run_figures(res)
    bode = figs["bode"]
    # vehicles (x, y, z identical) and the target's filters (y and z identical, x scaled by 2)
    titles = [ax.get_title() for ax in bode.axes if ax.get_title()]
    assert sum(t.startswith("Learning filters") for t in titles) == 2
    legend = bode.axes[2].get_legend()
    assert "preview" in legend.get_title().get_text()
    ts = figs["timeseries"]
    titles = [ax.get_title() for ax in ts.axes]
    assert "Commanded speed, largest axis" in titles
    speed = ts.axes[titles.index("Commanded speed, largest axis")]
    limit = [ln for ln in speed.get_lines() if ln.get_label() == "limit 2"]
    assert limit and np.allclose(limit[0].get_ydata(), 2.0)
    shifted = [ln for ln in speed.get_lines() if ln.get_label() == "route + shift"][0]
    assert shifted.get_ydata().max() <= 2.0 + 1e-6  # the QP kept the limit
    log = [ax for ax in ts.axes if ax.get_yscale() == "log"]
    assert len(log) == 1
    # closed route: the start ring and the end square are both drawn
    routes = figs["routes"]
    labels = [c.get_label() for c in routes.axes[1].collections]
    assert "start (= end: closed route)" in labels and "end" in labels
    paths = save_figures(figs, tmp_path, fmt="svg")
    assert all(p.read_text().lstrip().startswith("<?xml") for p in paths)

    trials = run_scenario(parse_scenario(_data(iterations={"trials": 2, "law": "norm-optimal"})))
    figs = run_figures(trials)
    err_x = figs["timeseries"].axes[0]
    names = [ln.get_label() for ln in err_x.get_lines()]
    assert names[-3:] == ["transfer", "ILC trial 1", "ILC trial 2"]
    assert "after 2 ILC trials" in " ".join(
        c.get_label() for c in figs["routes"].axes[1].get_lines()
    )
    ax = figs["trials"].axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["transfer", "trial 1", "trial 2"]
    assert "ILC" in ax.get_title() and "lam=" not in ax.get_title()


def test_trials_plot_has_whole_trial_ticks():
    from pmol.ilc import run_trials

    model = VehicleModel.from_table("B", SEED_B, DT)
    ref = np.zeros((120, 3))
    ref[20:, 0] = np.minimum(np.arange(100) * DT, 0.5)
    res = run_trials(model, model, ref, trials=3, law="norm-optimal", lam=1e-4)
    fig = res.plot()
    fig.canvas.draw()
    ticks = fig.axes[0].get_xticks()
    assert np.allclose(ticks, np.round(ticks))
    assert "lam=" not in fig.axes[0].get_title()


def test_empirical_response_recovers_a_known_loop():
    from pmol.identification import empirical_response

    model = VehicleModel.from_table("A", SEED_A, DT)
    rng = np.random.default_rng(3)
    u = np.cumsum(rng.normal(0, 0.01, (6000, 3)), axis=0)  # a random walk setpoint
    y = model.discrete.run(u)
    f, H, coh = empirical_response(u, y, DT)
    ok = (coh[:, 0] > 0.99) & (f < 5.0)
    assert ok.sum() > 20
    truth = model.discrete.freqresp(f[ok])[:, 0, 0]
    np.testing.assert_allclose(H[ok, 0, 0], truth, rtol=0.03, atol=1e-3)
    assert np.abs(H[ok, 0, 1]).max() < 0.05  # no coupling where there is none


def test_identification_figure_keeps_the_record_clock(tmp_path):
    from pmol.identification import design_excitation, identify

    model = VehicleModel.from_table("A", SEED_A, DT)
    exc = design_excitation(DT, 20.0, band_hz=(0.1, 2.0), rng=np.random.default_rng(0))
    y = model.discrete.run(exc.route)
    t = 100.0 + np.arange(exc.route.shape[0]) * DT  # the record's clock
    m = identify(exc.route, y, DT, order=2, t=t)
    for fmt in ("png", "svg", "pdf"):
        fig = m.plot(tmp_path / f"ident.{fmt}")
        assert (tmp_path / f"ident.{fmt}").stat().st_size > 1000
    t = fig.axes[0].get_lines()[0].get_xdata()
    assert t[0] == pytest.approx(100.0)
    assert sum(ax.get_title().startswith("trusted") for ax in fig.axes) == 3  # one per axis

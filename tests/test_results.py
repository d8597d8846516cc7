"""The result protocol (issue 17): every public result type satisfies ``pmol.Result``.

Each type is built the way a user gets it (the public function that returns it); then
``dt``, ``warnings`` (a tuple of strings), ``ok`` (a bool) with a one-line ``message``,
``plot()`` (a matplotlib figure) and ``to_frame()`` (a DataFrame) are checked on it. A
figure that fails to draw returns a figure that says why, with a warning: it never takes
the result with it.
"""

from __future__ import annotations

import copy
import warnings

import control
import numpy as np
import pytest

import pmol
from pmol.identification import design_excitation
from pmol.ilc import ilc_convergence, run_trials
from pmol.io import ImportOptions, import_log
from pmol.limits import AIRFRAMES, check_flight, constrain_shift, repair_shift, solve_tracking_qp
from pmol.results import FigureWarning, Result, check_result, safe_figure
from pmol.scenario import parse_scenario, run_scenario
from pmol.studies import parse_sweep, predict_scenario, run_sweep, select_sources, write_summary
from pmol.studies.seed import compare_with_seed, reproduce_seed
from pmol.transfer import (
    assess_shift,
    convergence_check,
    explicit_filter,
    inverse_variance_weights,
    learn_from_records,
)

from conftest import SEED_A, SEED_B

pd = pytest.importorskip("pandas", reason='needs the "frame" extra: pip install "pmol[frame]"')
Figure = pytest.importorskip("matplotlib.figure").Figure

#: every public result type: what a public function returns as its outcome
RESULT_TYPES = {
    "LearnedShift", "LogImport", "ImportReport", "IdentifiedModel", "ConstrainedShift",
    "TrackingSolution", "ShiftAssessment", "ConvergenceReport", "FusionReport",
    "RobustChoice", "OfflineLearning", "TrialsResult", "IlcConvergence", "RunResult",
    "Prediction", "Selection", "SweepOutcome", "SweepSummary", "StudyRow", "SeedComparison",
    "RotorPyFlight", "DataShift", "FlightCheck", "FlightRepair",
}  # fmt: skip
#: public classes with an ``ok`` or ``message`` that are not results: the solver's raw
#: answer (a plug-in contract of :mod:`pmol.limits`)
NOT_RESULTS = {"QPResult"}
PACKAGES = (
    "pmol.io", "pmol.io.logs", "pmol.models", "pmol.references", "pmol.sim", "pmol.sim.rotorpy",
    "pmol.limits", "pmol.identification", "pmol.transfer", "pmol.ilc", "pmol.learn",
    "pmol.scenario", "pmol.studies", "pmol.studies.seed",
)  # fmt: skip

DT = 0.01
A = pmol.VehicleModel.from_control("A", control.tf([16], [1, 2.96, 16]), DT)
B = pmol.VehicleModel.from_control("B", control.tf([36], [1, 7.2, 36]), DT)
ROUTE = pmol.Route([[0, 0, 0], [1, 0, 0], [1, 1, 0.5]], segment_time=1.0, final_hold=0.5)
BASE = {
    "name": "small",
    "dt": DT,
    "reference": {
        "waypoints": [[0, 0, 0], [1, 0, 0], [1, 1, 0.5]],
        "segment_time": 1.0,
        "final_hold": 0.5,
    },  # fmt: skip
    "vehicles": {"A": copy.deepcopy(SEED_A), "B": copy.deepcopy(SEED_B)},
    "target": {"vehicle": "B"},
    "sources": [{"vehicle": "A", "scale": [2.0, 0.5, 0.5], "start": [3, 0, 0], "lead": 1}],
    "learning": {"law": "exact", "robust_filter": {"kind": "none"}},
}


@pytest.fixture(scope="module")
def flown():
    route = ROUTE.sample(DT)
    src = pmol.fly(A, route.transformed(scale=[2, 0.5, 0.5], start=[4, 0, 0]))
    learned = pmol.learn_shift(B, [src], law="exact", lead=1)
    return route, src, learned


def _log(tmp_path):
    """A plain CSV log (t, setpoint, position) of a flight of A."""
    exc = design_excitation(DT, 8.0, band_hz=(0.1, 2.0), amplitude=0.3,
                            rng=np.random.default_rng(0))  # fmt: skip
    pos = pmol.fly(A, pmol.SampledRoute(exc.route, DT, np.zeros(3))).pos
    t = np.arange(exc.route.shape[0]) * DT
    path = tmp_path / "log.csv"
    rows = ["t,sx,sy,sz,px,py,pz"] + [
        ",".join(f"{v:.9g}" for v in (t[k], *exc.route[k], *pos[k])) for k in range(t.size)
    ]
    path.write_text("\n".join(rows) + "\n")
    return path


MAP = "t=t,setpoint_x=sx,setpoint_y=sy,setpoint_z=sz,pos_x=px,pos_y=py,pos_z=pz"


def _results(tmp_path, flown):
    """(name, result) for every public result type, as the public functions give them."""
    route, src, learned = flown
    out = [("LearnedShift (pmol.learn_shift)", learned)]
    imported = import_log(_log(tmp_path), ImportOptions(columns=MAP))
    out += [("LogImport (import_log)", imported), ("ImportReport", imported.report)]
    flight = pmol.load_flight(_log(tmp_path), columns=MAP)
    out.append(("IdentifiedModel (identify)", pmol.identify(flight, coupling=False)))
    out.append(
        (
            "ConstrainedShift",
            constrain_shift(B.discrete, route.positions, learned.shift, DT, max_shift=0.05),
        )  # fmt: skip
    )
    target = B.discrete.run(route.deviation())
    out.append(("TrackingSolution", solve_tracking_qp(B.discrete, target, DT, max_shift=0.5)))
    out.append(("ShiftAssessment", assess_shift(route.positions, learned.shift, B)))
    env = AIRFRAMES["crazyflie"].replace(lead=0.01)
    out.append(("FlightCheck", check_flight(B.discrete, route.positions, learned.shift, env)))
    out.append(("FlightRepair", repair_shift(B.discrete, route.positions, learned.shift, env)))
    out.append(("ConvergenceReport", convergence_check(learned.filters, [A])))
    out.append(
        ("FusionReport", inverse_variance_weights([None], [src.measured_error], learned.filters))
    )
    out.append(("RobustChoice", explicit_filter("lowpass", 5.0, DT)))
    rec = src.with_shift(np.zeros_like(src.shift))
    off = learn_from_records([rec], {"A": A}, B, route.positions, robust_filter="none")
    out.append(("OfflineLearning (learn_from_records)", off))
    trials = run_trials(B, B, route, trials=2, law="inverse", check="off")
    out.append(("TrialsResult (run_trials)", trials))
    out.append(("IlcConvergence", ilc_convergence(B, "inverse", 50)))
    run = run_scenario(parse_scenario(copy.deepcopy(BASE)))
    out.append(("RunResult (run_scenario)", run))
    out.append(("Prediction (predict_scenario)", predict_scenario(parse_scenario(BASE))))
    sel = select_sources(BASE, {"C": copy.deepcopy(SEED_A)}, top=2)
    out.append(("Selection (select_sources)", sel))
    spec = parse_sweep({"base": copy.deepcopy(BASE), "seed": 1,
                        "grid": {"sources.0.lead": [1, 2]}})  # fmt: skip
    outcome = run_sweep(spec, tmp_path / "sweep", workers=0, progress=False, log=lambda s: None)
    out.append(("SweepOutcome (run_sweep)", outcome))
    df = pd.DataFrame({"case": [0, 1, 2], "status": ["ok", "ok", "failed"],
                       "error": [None, None, "boom"], "lead": [1, 2, 3],
                       "rms_ratio": [0.1, 0.2, np.nan],
                       "rms_error_m": [0.01, 0.02, np.nan]})  # fmt: skip
    out.append(
        (
            "SweepSummary (write_summary)",
            write_summary(
                df, tmp_path / "sum", name="t", params=["lead"], random=[], figures=False
            ),
        )
    )
    own = pmol.fly(A, route)  # the route flown once: the data-driven learner learns from it
    out.append(
        ("DataShift (learn_from_data)", pmol.learn.learn_from_data(None, [own], route=route))
    )
    return out


def test_every_public_result_type_satisfies_the_protocol(tmp_path, flown):
    seen = []
    for name, res in _results(tmp_path, flown):
        assert isinstance(res, Result), name
        assert check_result(res) == [], name
        with warnings.catch_warnings():
            warnings.simplefilter("error", FigureWarning)  # each draws for real
            fig = res.plot()
        assert isinstance(fig, Figure), name
        assert isinstance(res.to_frame(), pd.DataFrame), name
        seen.append(type(res).__name__)
    assert len(set(seen)) == len(seen)
    assert set(seen) == RESULT_TYPES - {"StudyRow", "SeedComparison", "RotorPyFlight"}


def _public_classes():
    import importlib
    import inspect

    for pkg in PACKAGES:
        mod = importlib.import_module(pkg)
        for name in mod.__all__:
            obj = getattr(mod, name)
            if inspect.isclass(obj) and not issubclass(obj, BaseException):
                yield pkg, name, obj


def test_the_list_holds_every_public_result_type():
    """A public class that reports an outcome (an ``ok``, a ``message``, or a name that says
    so) is a result type, and is in :data:`RESULT_TYPES` (so the test above covers it)."""
    outcome = ("Result", "Report", "Outcome", "Summary", "Assessment", "Comparison")
    found = {
        name
        for _, name, obj in _public_classes()
        if name.endswith(outcome) or hasattr(obj, "ok") or hasattr(obj, "message")
    }
    assert found - RESULT_TYPES - NOT_RESULTS == set()
    names = {name for _, name, _ in _public_classes()}
    assert RESULT_TYPES - names == set()  # each a public name, for annotations


@pytest.mark.slow
def test_the_seed_studies_satisfy_the_protocol():
    rows = reproduce_seed(shapes=("step",), studies=("IV",))
    grid = {"law": ("seed",), "cutoff_hz": (None,), "max_shift": (None,), "lead": (1,)}
    cmp = compare_with_seed(rows, grid=grid)
    for res in (rows[0], cmp):
        assert check_result(res) == [] and isinstance(res, Result)
        assert isinstance(res.plot(), Figure) and isinstance(res.to_frame(), pd.DataFrame)


def test_rotorpy_flight_satisfies_the_protocol():
    pytest.importorskip("rotorpy")
    from pmol.sim.rotorpy import fly_rotorpy

    sp = ROUTE.sample(DT).positions[:150]
    res = fly_rotorpy(sp, DT, "crazyflie")
    assert check_result(res) == [] and res.ok
    assert isinstance(res.plot(), Figure) and isinstance(res.to_frame(), pd.DataFrame)


def test_a_figure_that_fails_is_a_figure_of_the_message(flown):
    def broken():
        raise ValueError("no data on axis z")

    with pytest.warns(FigureWarning, match="no data on axis z"):
        fig = safe_figure(broken, "the figure of X")
    assert isinstance(fig, Figure)
    assert "no data on axis z" in fig.axes[0].texts[0].get_text()
    _, src, learned = flown
    bad = src.with_shift(np.zeros_like(src.shift))
    object.__setattr__(bad, "route", bad.route[:10])  # a broken flight: its figure says so
    with pytest.warns(FigureWarning, match="figure of flight"):
        assert isinstance(bad.plot(), Figure)


def test_check_result_names_what_is_missing():
    class Half:
        dt = 0.01
        warnings = ["a list"]
        ok = 1
        message = "two\nlines"

        def plot(self):
            return None

    assert check_result(object()) == [f"no {n}" for n in pmol.results.PROTOCOL]
    bad = check_result(Half())
    assert any("to_frame" in b for b in bad)
    half = Half()
    half.to_frame = lambda: None
    assert sorted(check_result(half)) == sorted([
        "warnings is list, not a tuple of str",
        "ok is int, not bool",
        "message is not one non-empty line: 'two\\nlines'",
    ])  # fmt: skip

"""pmol's reproduction of the seed's studies against the seed's own figure data.

:func:`compare_with_seed` puts the seed's curves beside pmol's
(:mod:`pmol.studies.seed`): distances, the step routes' segment time fitted
to the seed's training path, and a search of the choices the seed does not state
for its target overshoot; :class:`SeedComparison` holds the result.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pmol.results import StaticResult
from pmol.scenario import RunResult, parse_scenario, run_scenario
from pmol.studies.seed._distances import (
    configure,
    fit_segment_time,
    path_distance,
    search_choices,
    seed_numbers,
    verdict,
)
from pmol.studies.seed._figures import load_seed_figures
from pmol.studies.seed._studies import StudyRow, find_row, study_scenario


@dataclass
class SeedComparison(StaticResult):
    """pmol against the seed's figure data (see :mod:`pmol.studies.seed`;
    :class:`pmol.Result`: ``ok`` when no comparison "does not match", the table is its
    frame).

    Attributes
    ----------
    seed
        What the seed's data say (:func:`pmol.studies.seed.seed_numbers`).
    segment_time
        ``(T, rms, max)``: the step routes' segment time (s) fitted to the seed's
        training path and the path distance there (m).
    fitted
        Law -> the Sec. IV step study flown with the fitted segment time.
    search
        Every setting of the unstated choices tried, with its target overshoot.
    best
        The setting whose target overshoot is closest to the seed's.
    table
        One dict per comparison: study, figure, quantity, seed, pmol, distance,
        verdict and why.
    """

    seed: dict[str, Any]
    segment_time: tuple[float, float, float]
    fitted: dict[str, RunResult]
    search: list[Any]
    best: Any
    table: list[dict[str, Any]]

    @property
    def warnings(self) -> tuple[str, ...]:
        """The comparisons that do not match, with why."""
        return tuple(
            f"study {r['study']}, Fig. {r['figure']}, {r['what']}: does not match ({r['why']})"
            for r in self.table
            if r["verdict"] == "does not match"
        )

    @property
    def ok(self) -> bool:
        """True when every comparison matches or is close."""
        return not self.warnings

    @property
    def message(self) -> str:
        """One line: how many comparisons match, are close or do not."""
        v = [r["verdict"] for r in self.table]
        return (
            f"{len(v)} comparisons with the seed's figures: {v.count('matches')} match, "
            f"{v.count('close')} close, {v.count('does not match')} do not match"
        )

    def _columns(self) -> dict[str, Any]:
        keys = ("study", "figure", "what", "seed", "pmol", "distance_m", "verdict", "why")
        return {k: [r[k] for r in self.table] for k in keys}

    def to_dict(self) -> dict[str, Any]:
        """JSON-able content (``seed_comparison.json``)."""
        return {
            "seed": {
                "training_peak_per_m": self.seed["training_peak_per_m"],
                "target_overshoot_m": self.seed["target_overshoot_m"],
            },
            "segment_time_s": self.segment_time[0],
            "distance": "RMS and max over the seed's plotted points of the distance (m) to "
            "the nearest point of pmol's path; the seed's paths carry no time stamps",
            "table": self.table,
            "search": [p.as_dict() for p in self.search],
            "best": self.best.as_dict(),
        }


def _row(study, figure, what, seed, pmol, dist, verdict, why) -> dict[str, Any]:
    return {
        "study": study,
        "figure": figure,
        "what": what,
        "seed": seed,
        "pmol": pmol,
        "distance_m": dist,
        "verdict": verdict,
        "why": why,
    }


def compare_with_seed(rows: list[StudyRow], grid: dict | None = None) -> SeedComparison:
    """Distances and verdicts against the seed's figure data; search its unstated choices.

    ``rows`` are :func:`reproduce_seed` rows (the Sec. IV step rows are used when
    present); ``grid`` is the search grid
    (:data:`pmol.studies.seed.DEFAULT_GRID` by default).
    """

    figs = load_seed_figures()
    sn = seed_numbers(figs)
    table = []
    # Fig. 2: the references of Sec. III (and V, which reuses them)
    base = _reference_rows(figs, sn, table)
    seg = fit_segment_time(base, sn["training_path"])
    step3 = find_row(rows, "IV", "step", "seed")
    if step3 is not None:
        d = path_distance(sn["training_path"], step3.result.sources[0].pos)
        table.append(
            _row(
                "IV",
                5,
                "training path, 3 s segments",
                "140 points",
                "flight",
                d[0],
                verdict(d[0]),
                f"max {d[1]:.3f} m: with 3 s per segment the vehicle settles at each corner, while "
                "the seed's path turns before its first peak (the seed used shorter segments)",
            )
        )
    table.append(
        _row(
            "IV",
            5,
            f"training path, {seg[0]:.3g} s segments (fitted)",
            "140 points",
            "flight",
            seg[1],
            verdict(seg[1]),
            f"max {seg[2]:.3f} m: the best segment time for a wn = 4 rad/s, zeta = 0.37 loop on "
            "every axis; what is left is the seed's unknown per-axis dynamics (its Fig. 4, "
            "which the source lacks)",
        )
    )
    pk = step3.training_peak_per_m if step3 is not None else float("nan")
    table.append(
        _row(
            "IV",
            5,
            "training peak on the 1 m step (m)",
            sn["training_peak_per_m"],
            pk,
            abs(pk - sn["training_peak_per_m"]),
            verdict(abs(pk - sn["training_peak_per_m"])),
            "zeta = 0.37 was chosen to reproduce it",
        )
    )
    table += _bode_rows(base, sn)
    fitted_sc = dict(base)
    fitted_sc["reference"] = dict(base["reference"], segment_time=seg[0])
    fitted = {
        law: run_scenario(parse_scenario(configure(fitted_sc, law, None, None, 1)), guard="warn")
        for law in ("seed", "exact")
    }
    for law, res in fitted.items():
        d = path_distance(sn["target_path"], res.target.pos)
        table.append(
            _row(
                "IV",
                5,
                f"target path, {law} law, fitted segments",
                "41 points",
                "flight",
                d[0],
                verdict(d[0]),
                f"max {d[1]:.3f} m; largest shift {np.abs(res.target.shift).max():.3g} m",
            )
        )
    best, search = _search_rows(rows, grid, fitted_sc, sn, table)
    return SeedComparison(sn, seg, fitted, search, best, table)


def _bode_rows(base: dict, sn: dict) -> list[dict[str, Any]]:
    """Fig. 4: the training loop's resonant peak against the one the Fig. 5 data imply."""
    os_ = sn["training_peak_per_m"] - 1.0
    lg = np.log(os_)
    zeta = float(-lg / np.sqrt(np.pi**2 + lg**2))
    implied = float(-20 * np.log10(2 * zeta * np.sqrt(1 - zeta**2)))
    model = parse_scenario(base).vehicles[base["sources"][0]["vehicle"]]
    f = np.linspace(0.01, 0.5 / model.dt, 20_000)
    ours = float(20 * np.log10(np.abs(model.frequency_response(f)[:, 0, 0]).max()))
    return [
        _row(
            "IV",
            4,
            "training loop's resonant peak (dB)",
            implied,
            ours,
            abs(ours - implied),
            "matches" if abs(ours - implied) < 0.05 else "does not match",
            f"the seed's Fig. 4 is an image only; its Fig. 5 peak implies zeta = {zeta:.3f} "
            "for a 2nd-order loop (the difference is in dB)",
        ),
        _row(
            "IV",
            4,
            "the rest of the Bode plots",
            "no data",
            "-",
            None,
            "not comparable",
            "the seed's source holds the figure as an image only; it is a 3 x 3 grid with "
            "coupling channels, pmol's loops are decoupled",
        ),
    ]


def _reference_rows(figs, sn, table):
    """The references of Sec. III/V and of Sec. IV against the seed's, one row each."""
    f2 = figs["Reference2"]
    refs = {s["legend"]: np.asarray(s["points"]) for s in f2["series"]}
    for study in ("III", "V"):
        sc = study_scenario(study, "exact", "step")
        wp = np.asarray(sc["reference"]["waypoints"], float)
        src = sc["sources"][0]
        src_wp = np.asarray(src["start"]) + np.asarray(src["scale"]) * (wp - wp[0])
        for legend, ours in (
            ("Test reference for Training UAV", src_wp),
            ("Test reference for Target UAV", wp),
        ):
            d = float(np.abs(refs[legend] - ours).max())
            table.append(
                _row(
                    study,
                    2,
                    legend.replace("Test reference", "reference"),
                    "10 waypoints",
                    "10 waypoints",
                    d,
                    verdict(d),
                    "the same waypoints: Lambda = diag(2, 0.5, 0.5), starts (0, 0, 0) and (4, 0, 0)"
                    if d == 0
                    else "the waypoints differ",
                )
            )
        table.append(
            _row(
                study,
                3 if study == "III" else 6,
                "flown paths",
                "no data",
                "-",
                None,
                "not comparable",
                "the seed's source holds this figure as an image only",
            )
        )
    # Fig. 5: Sec. IV
    base = study_scenario("IV", "seed", "step")
    wp = np.asarray(base["reference"]["waypoints"], float)
    for legend, ours in (("training_reference", wp - wp[0]), ("target_reference", wp)):
        d = float(np.abs(sn[legend] - ours).max())
        table.append(
            _row(
                "IV",
                5,
                legend.replace("_", " "),
                "10 waypoints",
                "10 waypoints",
                d,
                verdict(d),
                "the same waypoints",
            )
        )
    return base


def _search_rows(rows: list[StudyRow], grid: dict | None, fitted_sc, sn, table):
    """The search of the seed's unstated choices for its target overshoot, and its rows."""
    search = search_choices(fitted_sc, sn["target_path"], grid)
    target_os = sn["target_overshoot_m"]
    best = min(search, key=lambda p: (abs(p.target_overshoot_m - target_os), p.target_path_rms_m))
    for law in ("seed", "exact"):
        r = find_row(rows, "IV", "step", law)
        if r is not None:
            table.append(
                _row(
                    "IV",
                    5,
                    f"target overshoot (m), {law} law, 3 s segments",
                    target_os,
                    r.target_overshoot_m,
                    abs(r.target_overshoot_m - target_os),
                    "matches"
                    if abs(r.target_overshoot_m - target_os) < 0.005
                    else "does not match",
                    "the seed's law keeps its high-gain approximation error"
                    if law == "seed"
                    else f"zero error from t_1, with shifts up to {r.max_shift_m:.3g} m",
                )
            )
    setting = (
        f"{best.law} law, robust filter "
        f"{'none' if best.cutoff_hz is None else f'{best.cutoff_hz:g} Hz'}, shift bound "
        f"{'none' if best.max_shift is None else f'{best.max_shift:g} m'}, lead {best.lead}"
    )
    gap = abs(best.target_overshoot_m - target_os)
    tamed = [p.target_overshoot_m for p in search if p.cutoff_hz is not None or p.max_shift]
    floor = min(tamed) if tamed else float("nan")
    table.append(
        _row(
            "IV",
            5,
            "target overshoot (m), closest searched setting",
            target_os,
            best.target_overshoot_m,
            gap,
            "matches" if gap < 0.005 else "does not match",
            f"{setting} ({len(search)} settings tried); largest shift "
            f"{best.max_abs_shift_m:.3g} m, target path RMS distance "
            f"{best.target_path_rms_m:.3g} m. "
            + (
                _near_text(search, target_os)
                if gap < 0.005
                else f"Unfiltered, unbounded inversion reaches 0 m with huge shifts; every "
                f"filtered or bounded setting leaves at least {floor:.3g} m at the step's first "
                "corner, so the seed's figure cannot come from these choices alone"
            ),
        )
    )
    return best, search


def _near_text(search: list, target_os: float, tol: float = 0.005, flyable_m: float = 5.0) -> str:
    """What the settings within ``tol`` of the seed's overshoot do to the whole flight."""
    near = [p for p in search if abs(p.target_overshoot_m - target_os) < tol]
    fly = [p for p in near if p.max_abs_shift_m <= flyable_m]
    out = f"{len(near)} settings land within {1000 * tol:.0f} mm of the seed's overshoot"
    if fly:
        lo = min(p.rms_ratio for p in fly)
        hi = max(p.rms_ratio for p in fly)
        out += (
            f"; those with shifts up to {flyable_m:g} m leave {100 * lo:.0f}-{100 * hi:.0f} % "
            "of the no-learning RMS error"
        )
    big = [p for p in near if p.max_abs_shift_m > flyable_m]
    if big:
        b = min(big, key=lambda p: p.rms_ratio)
        out += (
            f", the one that improves most ({100 * b.rms_ratio:.0f} %) needs shifts of "
            f"{b.max_abs_shift_m:,.0f} m"
        )
    good = [p for p in fly if p.rms_ratio < 0.5]
    out += ". The overshoot alone does not pin the seed's choices down" + (
        ", and no flyable setting also halves the RMS error as the seed's 'significantly "
        "enhanced' tracking suggests"
        if not good
        else ""
    )
    return out

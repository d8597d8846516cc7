"""Light models chosen on held-out data (the learner's model, and its judge).

:func:`validate_models`: the flight's span in blocks; the first (the take-off, where the
vehicle is most excited) always trains; every candidate fitted on the other blocks
predicts each held-out block's tracking error. :func:`choose_model`: the best held-out fit
(or, where no candidate explains the held-out error, the best fit to the whole flight; a
fit that ends on a bound of its family only where every one does), and
as its judge the best other candidate: the model that produced a shift never judges it
alone.
"""

from __future__ import annotations

import numpy as np

from pmol.errors import InputError
from pmol.learn._light import LightModel, fit_light, nrmse
from pmol.learn._source import EXCITE_MIN, Source, runs, segments
from pmol.validate import AXES

__all__ = ["validate_models", "choose_model", "EXPLAINED", "MIN_FIT"]

#: A model that explains less than this (%) of an axis's positions is not a model of it:
#: the axis is then not identified (it takes another axis's model, flagged).
MIN_FIT = 50.0

#: Held-out scores count only where some candidate explains this much (%) of the held-out
#: tracking error; below it, the error there is not the loop's (a disturbance, noise) and
#: no candidate is judged by it.
EXPLAINED = 20.0


def validate_models(src: Source, i: int, kinds, given: LightModel | None, dt: float,
              folds: int) -> tuple[dict[str, float], str]:  # fmt: skip
    """Held-out error fit (%) of each candidate (module doc, step 4), and a note.

    The flight's span is cut into ``folds + 1`` blocks in time; the first (the take-off,
    where the vehicle is most excited) always trains. For each later block, every candidate
    is fitted on the other blocks and predicts the held-out block's tracking error
    ``u - y`` (its initial state fitted on the samples of its run that train); the score is
    the NRMSE fit of that prediction, averaged over the blocks that excite the axis.
    """
    v = src.valid[:, i]
    idx = np.flatnonzero(v)
    if idx.size < 16 * (folds + 1):
        return {}, "too few samples to hold any out"
    edges = np.linspace(idx[0], idx[-1] + 1, folds + 2).astype(int)
    sp, pos = src.record.setpoint[:, i], src.record.pos[:, i]
    names = list(kinds) + (["identified"] if given is not None else [])
    scores: dict[str, list[float]] = {k: [] for k in names}
    unexcited = 0
    for j in range(1, folds + 1):
        held = np.zeros(v.size, dtype=bool)
        held[edges[j] : edges[j + 1]] = True
        held &= v
        x = sp[held]
        if x.size < 16 or (np.std(x) < EXCITE_MIN and np.ptp(x) < 5 * EXCITE_MIN):
            unexcited += 1
            continue
        train, rest = segments(src, i, exclude=slice(edges[j], edges[j + 1]))
        if not train:
            continue
        cands: dict[str, LightModel | None] = {}
        for k in kinds:
            try:
                cands[k] = fit_light(k, train, dt, at_rest=rest)
            except InputError:
                cands[k] = None
        if given is not None:
            cands["identified"] = given
        e_all, eh_all = [], []
        pred = {k: [] for k in cands}
        for a, b in runs(v):
            h = held[a:b]
            if not h.any():
                continue
            u, y = sp[a:b], pos[a:b]
            e_all.append((u - y)[h])
            for k, m in cands.items():
                if m is None:
                    continue
                rest_here = src.at_rest and a == src.span.start
                yhat = m.predict(u, y, fit=~h & (np.arange(b - a) >= int(1.0 / dt)),
                                 at_rest=rest_here)  # fmt: skip
                pred[k].append((u - yhat)[h])
        if not e_all:
            continue
        e_cat = np.concatenate(e_all)
        for k, parts in pred.items():
            if parts:
                scores[k].append(nrmse(e_cat, np.concatenate(parts)))
        eh_all.append(e_cat)
    final = {k: float(np.mean(s)) for k, s in scores.items() if s}
    note = ""
    if not final:
        note = ("not validated: the held-out parts do not excite this axis" if unexcited
                else "not validated")  # fmt: skip
    return final, note


def choose_model(src: Source, i: int, kinds: tuple[str, ...], given: LightModel | None,
                 dt: float, folds: int):  # fmt: skip
    """The model of axis ``i`` (fitted on the whole source), its held-out scores, its name,
    a note and its judge; None where no candidate explains :data:`MIN_FIT` % of its
    positions.

    The candidate with the best held-out error fit wins (where no candidate explains the
    held-out parts, :data:`EXPLAINED`, the best fit to the whole flight), among those that do
    not end on a bound of their family (:attr:`~pmol.learn.LightModel.at_bound`) if any;
    its judge is the best other candidate: the model that produced a shift never judges it
    alone.
    """
    scores, note = validate_models(src, i, kinds, given, dt, folds)
    segs, rest = segments(src, i)
    fits: dict[str, LightModel] = {}
    for k in kinds:
        try:
            fits[k] = fit_light(k, segs, dt, at_rest=rest)
        except InputError:
            pass
    if given is not None:
        fits["identified"] = given
    if not fits:
        raise InputError(f"flights: axis {AXES[i]}", "data a model can be fitted on", "none")
    if max(m.fit for m in fits.values()) < MIN_FIT:
        return None
    if scores and max(scores.values()) < EXPLAINED:
        note = (f"held-out parts not explained by any model (best {max(scores.values()):.0f} %): "
                "chosen on its fit to the whole flight")  # fmt: skip
        scores = {}
    score = {k: scores.get(k, fits[k].error_fit) for k in fits}
    if not scores:
        note = note or "chosen on its fit to the whole flight"
    # a fit on a bound of its family (LightModel.at_bound) comes after every one that is not
    order = sorted(fits, key=lambda k: (bool(fits[k].at_bound), -score[k]))
    if fits[order[0]].at_bound:
        note = "; ".join(filter(None, [note, "every candidate ends on a bound of its family"]))
    judge = fits[order[1]] if len(order) > 1 else fits[order[0]]
    return fits[order[0]], scores, order[0], note, judge

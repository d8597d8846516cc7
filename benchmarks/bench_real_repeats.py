"""Learning from real repeated flights, judged on data (issue 16's "Done means").

Run: ``python benchmarks/bench_real_repeats.py [--out benchmarks/results/real-repeats]
[--data DIR] [--quick]``

For every pair of repeated flights in the Crazyflie folder of the shared data
(``NAME_repK.csv`` and ``NAME_rep(K+1).csv``), in both directions, the learner sees the
last flight only and learns the shift for the next flight's route, as ``pmol improve``
does (:func:`pmol.load_flight`, :func:`pmol.learn.learn_from_data`). It is then judged
as the issue says, without a simulator of the vehicle:

* **judge**: ``e_pred = e_next - G s``, ``G`` a second-order loop with dead time fitted
  by output error on the **next** flight (setpoint to position, from rest at its start;
  scipy only, written here: not the learner's models);
* **ceiling**: ``RMS(e_next - e_last) / RMS(e_next)`` after alignment, by the data
  folder's own ``ceiling.py`` (what a perfect inverse of the last flight's whole error
  would leave);
* **flyable oracle**: the best shift within the vehicle's flight envelope (the same
  :func:`pmol.limits.airframe_envelope` limits the learner keeps: lead, predicted speed
  and acceleration, the shift's own speed and acceleration), computed with the next
  flight's own error and the judge's model; a sparse state-space QP written here, solved
  with Clarabel (not pmol's limits QP);
* the criterion per axis with a ceiling of at most 0.6: ``ratio <= ceiling + 0.05``, or,
  where the oracle cannot reach the ceiling, ``ratio <= oracle + 0.05``; every axis of every
  pair ``<= 1.02``.

Also measured: the time of import, identification (:func:`pmol.identify`) and learning
of each 40 s flight, and **laps**: where the last flight flies the next route several
times (one lap of a circle taken as the next route), learning from all laps against
learning from the last lap alone, judged the same way on that lap of the next flight.

Reads only the shared data's Crazyflie folder.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import re
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402
from scipy.signal import butter, cont2discrete, lfilter, sosfiltfilt  # noqa: E402

import pmol  # noqa: E402
from pmol.learn import learn_from_data  # noqa: E402
from pmol.limits import airframe_envelope  # noqa: E402

HERE = Path(__file__).resolve().parent
AXES = "xyz"
#: the criteria of the issue
SLACK, WORST, CEILING_MAX = 0.05, 1.02, 0.6
#: the shift's ramp-in (s) at the start of a lap taken as the next route (not judged)
RAMP = 3.0


def shared_crazyflie(given: str | None) -> Path | None:
    """The shared Crazyflie folder (``--data``, ``$PMOL_SHARED/data`` or beside the repo)."""
    cands = [Path(given)] if given else []
    if os.environ.get("PMOL_SHARED"):
        cands.append(Path(os.environ["PMOL_SHARED"]) / "data" / "crazyflie")
    cands += [HERE.parents[1] / "shared" / "data" / "crazyflie", HERE.parent / "shared" / "data"
              / "crazyflie"]  # fmt: skip
    return next((c for c in cands if (c / "ceiling.py").is_file()), None)


def pairs_in(folder: Path) -> list[tuple[Path, Path]]:
    """Consecutive repetitions ``NAME_repK`` -> ``NAME_rep(K+1)`` found in ``folder``."""
    reps: dict[str, dict[int, Path]] = {}
    for p in folder.glob("*_rep*.csv"):
        m = re.fullmatch(r"(.+)_rep(\d+)\.csv", p.name)
        if m:
            reps.setdefault(m.group(1), {})[int(m.group(2))] = p
    out = []
    for name in sorted(reps):
        ks = sorted(reps[name])
        out += [(reps[name][a], reps[name][b]) for a, b in zip(ks, ks[1:], strict=False)
                if b == a + 1]  # fmt: skip
    return out


# -- the judge: 2nd order + dead time, output error, on the next flight -------------------


def _sim(th, u, dt, y0):
    tau, wn, z, k = th
    b, a, _ = cont2discrete(([k * wn * wn], [1, 2 * z * wn, wn * wn]), dt, method="zoh")
    t = np.arange(u.size) * dt
    pre = y0 / k
    ud = np.interp(t - tau, t, u, left=pre)
    return lfilter(np.ravel(b), np.ravel(a), ud - pre) + k * pre


def judge_fit(u, y, dt):
    """(tau s, wn rad/s, zeta, K) of the judge, multi-start least squares."""
    best = None
    for tau in (0.0, 0.1, 0.3):
        for wn in (1.0, 2.5, 6.0):
            r = least_squares(lambda th: _sim(th, u, dt, y[0]) - y, [tau, wn, 0.6, 1.0],
                              bounds=([0, 0.1, 0.05, 0.3], [2.0, 60, 4.0, 3.0]),
                              max_nfev=300)  # fmt: skip
            if best is None or r.cost < best.cost:
                best = r
    return best.x


def judge_effect(th, s, dt):
    """``G s`` from rest (the shift is zero before the route)."""
    return _sim(th, s, dt, 0.0)


# -- the flyable oracle: a sparse state-space QP on Clarabel ------------------------------


def _state_space(th, dt):
    """The judge's loop with its (fractional) input delay as ``(A, B, C)``."""
    tau, wn, z, k = th
    A, B, C, _, _ = cont2discrete((np.array([[0, 1], [-wn**2, -2 * z * wn]]),
                                   np.array([[0], [k * wn**2]]), np.array([[1, 0]]),
                                   np.zeros((1, 1))), dt, method="zoh")  # fmt: skip
    m = int(np.floor(tau / dt))
    f = tau / dt - m
    n = 2 + m + 1
    Aa, Ba = np.zeros((n, n)), np.zeros((n, 1))
    Aa[:2, :2] = A
    Ba[2, 0] = 1.0  # delay chain: q_j[k] = u[k - j]
    for j in range(1, m + 1):
        Aa[2 + j, 1 + j] = 1.0
    cw, dw = np.zeros(n), 0.0
    for j, wt in ((m, 1 - f), (m + 1, f)):
        if j == 0:
            dw += wt
        else:
            cw[1 + j] += wt
    Aa[:2, :] += B @ cw[None, :]
    Ba[:2, 0] += B[:, 0] * dw
    Ca = np.zeros((1, n))
    Ca[0, :2] = C[0]
    return Aa, Ba, Ca


def oracle(th, e, route, pos, dt, env, axis, w):
    """The best shift within the envelope for the next flight itself (module doc)."""
    import clarabel

    A, B, C = _state_space(th, dt)
    n, N = A.shape[0], e.size
    nv = N + (N + 1) * n
    rows = np.arange(N)
    Cy = sp.csr_matrix((np.tile(C[0], N), (np.repeat(rows, n), N + (rows[:, None] * n
                        + np.arange(n)).ravel())), shape=(N, nv))  # fmt: skip
    Dd = sp.eye(N, nv, format="csr")
    W = sp.diags(w)
    lam = 1e-8
    P = 2 * (Cy.T @ W @ Cy) + 2 * lam * (Dd.T @ Dd)
    c = -2 * Cy.T @ (W @ e)
    Ex = sp.kron(sp.eye(N + 1), sp.eye(n)) - sp.kron(sp.eye(N + 1, k=-1), sp.csr_matrix(A))
    Ed = sp.vstack([sp.csr_matrix((n, N)), -sp.kron(sp.eye(N), sp.csr_matrix(B))])
    E = sp.hstack([Ed, Ex]).tocsc()
    yb = sosfiltfilt(butter(2, 5.0 * 2 * dt, output="sos"), pos)
    D1 = sp.diags([-1.0, 1.0], [0, 1], shape=(N - 1, N))
    D2 = sp.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(N - 2, N))
    blocks = []

    def bound(M, base, lim):  # |base + M z| <= lim, where the flown flight already is
        lim = np.maximum(lim, np.abs(base) * 1.0001)
        blocks.append((sp.diags(1 / lim) @ M, -1 - base / lim, 1 - base / lim))

    bound(Dd - Cy, route - yb, env.lead)
    bound(D1 @ Cy / dt, np.diff(yb) / dt, env.speed)
    bound(D2 @ Cy / dt**2, np.diff(yb, 2) / dt**2, env.axis_accel(axis))
    bound(D1 @ Dd / dt, np.zeros(N - 1), env.shift_speed)
    bound(D2 @ Dd / dt**2, np.zeros(N - 2), env.shift_accel)
    G = sp.vstack([b[0] for b in blocks]).tocsc()
    lo, hi = np.concatenate([b[1] for b in blocks]), np.concatenate([b[2] for b in blocks])
    Acl = sp.vstack([E, G, -G]).tocsc()
    bcl = np.r_[np.zeros(E.shape[0]), hi, -lo]
    cones = [clarabel.ZeroConeT(E.shape[0]), clarabel.NonnegativeConeT(2 * G.shape[0])]
    st = clarabel.DefaultSettings()
    st.verbose = False
    sol = clarabel.DefaultSolver(sp.triu(P).tocsc(), np.asarray(c).ravel(), Acl, bcl, cones,
                                 st).solve()  # fmt: skip
    return np.array(sol.x)[:N], str(sol.status)


# -- the benchmark --------------------------------------------------------------------------


def _ceiling_module(folder: Path):
    spec = importlib.util.spec_from_file_location("shared_ceiling", folder / "ceiling.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _rms(x):
    return float(np.sqrt(np.mean(np.asarray(x) ** 2)))


def _window(flight):
    """The ceiling's window on a flight: setpoint z above 0.45 m, from 2 s after take-off."""
    fly = np.flatnonzero(flight.setpoint[:, 2] > 0.45)
    return slice(fly[0] + int(round(2.0 / flight.dt)), fly[-1] + 1)


def _load(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pmol.load_flight(path)


def judge_pair(last_path, next_path, ceil_mod, env, timing):
    """One direction of one pair: per axis ratio, ceiling, oracle, verdict."""
    t0 = time.perf_counter()
    last = _load(last_path)
    t_import = time.perf_counter() - t0
    nxt = _load(next_path)
    t_ident = None
    if timing:
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pmol.identify(last)
        t_ident = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = learn_from_data(None, [last], route=nxt.route)
    t_learn = time.perf_counter() - t0
    _, ceil = ceil_mod.ceiling(last_path, next_path)
    e = nxt.route - nxt.pos
    w = _window(nxt)
    wv = np.zeros(nxt.n_samples)
    wv[w] = 1.0
    axes = []
    for i in range(3):
        th = judge_fit(nxt.setpoint[:, i], nxt.pos[:, i], nxt.dt)
        ratio = _rms((e[:, i] - judge_effect(th, res.shift[:, i], nxt.dt))[w]) / _rms(e[w, i])
        so, status = oracle(th, e[:, i], nxt.route[:, i], nxt.pos[:, i], nxt.dt, env, i, wv)
        ro = _rms((e[:, i] - judge_effect(th, so, nxt.dt))[w]) / _rms(e[w, i])
        c = float(ceil[i])
        if ratio > WORST:
            verdict = "WORSE"
        elif c > CEILING_MAX:
            verdict = "n/a"
        elif ratio <= c + SLACK or (ro > c and ratio <= ro + SLACK):
            verdict = "ok"
        else:
            verdict = "short"
        axes.append({"axis": AXES[i], "ceiling": round(c, 4), "oracle": round(ro, 4),
                     "oracle_status": status, "ratio": round(ratio, 4),
                     "learned": res.axes[i].learned, "reason": res.axes[i].reason,
                     "max_shift_m": round(float(np.abs(res.shift[:, i]).max()), 4),
                     "verdict": verdict})  # fmt: skip
    return {
        "last": last_path.name, "next": next_path.name, "axes": axes,
        "import_s": round(t_import, 3), "identify_s": None if t_ident is None else
        round(t_ident, 3), "learn_s": round(t_learn, 3),
        "flight_s": round(last.n_samples * last.dt, 1),
        "laps": [a.laps for a in res.alignments], "warnings": list(res.warnings),
    }  # fmt: skip


def _period(route, dt):
    """The route's period (s) from its own autocorrelation, or None if it does not repeat."""
    x = route - route.mean(axis=0)
    n = x.shape[0]
    ac = sum(np.correlate(x[:, i], x[:, i], "full")[n - 1 :] for i in range(3))
    ac = ac / np.arange(n, 0, -1)  # per overlapping sample
    ac /= ac[0] if ac[0] > 0 else 1.0
    lo = int(2.0 / dt)
    if n < 3 * lo:
        return None
    k = lo + int(np.argmax(ac[lo : n // 2]))
    return k * dt if ac[k] > 0.8 else None


def judge_laps(last_path, next_path, env):
    """All laps of the last flight against each lap alone, on one lap of the next.

    The next route is one lap in the middle of the next flight; the shift starts from zero
    at its first sample (the flight before it flew none), so the first :data:`RAMP` s of the
    lap are the shift's ramp-in, the same whatever was learned: the ratio is taken after it.
    """
    last, nxt = _load(last_path), _load(next_path)
    w = _window(nxt)
    T = _period(nxt.route[w], nxt.dt)
    if T is None:
        return None
    m = int(round(T / nxt.dt))
    a = w.start + (w.stop - w.start) // 2 - m // 2  # a lap in the middle of the next flight
    lap = nxt.route[a : a + m]
    wl = slice(w.start, None)
    out = {"last": last_path.name, "next": next_path.name, "period_s": round(T, 3)}
    e = nxt.route - nxt.pos
    judges = [judge_fit(nxt.setpoint[wl, i], nxt.pos[wl, i], nxt.dt) for i in range(3)]
    seg = slice(a - w.start + int(RAMP / nxt.dt), a - w.start + m)

    def ratios(res):
        r = []
        for i, th in enumerate(judges):
            s = np.zeros(nxt.n_samples)
            s[a : a + m] = res.shift[:, i]
            pred = e[wl, i] - judge_effect(th, s[wl], nxt.dt)
            r.append(round(_rms(pred[seg]) / _rms(e[wl, i][seg]), 4))
        return r

    try:
        every = learn_from_data(None, [last], route=lap)
        singles = []
        for p in every.alignments[0].placements:  # each lap alone: where it lies
            k0, k1 = np.nanmin(p.index), np.nanmax(p.index)
            win = (last.t[0] + (k0 - 10) * last.dt, last.t[0] + (k1 + 10) * last.dt)
            singles.append(ratios(learn_from_data(None, [last], route=lap, window=win)))
    except pmol.errors.PmolError as exc:  # e.g. a helix: its laps differ in height
        return {**out, "skipped": str(exc)}
    if len(singles) < 2:  # the lap lies once in the last flight: no laps to compare
        return {**out, "skipped": "the lap lies once in the last flight (its other laps differ: "
                "a helix climbs)"}  # fmt: skip
    out["laps"] = len(singles)
    out["all laps"] = ratios(every)
    out["last lap"] = singles[-1]
    out["mean of single laps"] = [round(float(np.mean([s[i] for s in singles])), 4)
                                  for i in range(3)]  # fmt: skip
    xy = slice(0, 2)  # the axes the laps move (z is held during a lap)
    out["all laps beat one lap"] = bool(np.mean(out["all laps"][xy]) < np.mean(out["last lap"][xy]))
    out["all laps beat the mean single lap"] = bool(
        np.mean(out["all laps"][xy]) < np.mean(out["mean of single laps"][xy])
    )
    return out


def _table(rows, laps) -> str:
    lines = [
        "# Learning from real repeated flights, judged on data",
        "",
        "Judge: a 2nd-order + dead-time loop fitted on the next flight (never seen by the "
        "learner); ratio = RMS(e_next - G s) / RMS(e_next) over the ceiling's window. "
        "Ceiling from the data's `ceiling.py`; oracle = best flyable shift for the next flight "
        "itself (Clarabel). Verdict: ok = within ceiling + 0.05, or within oracle + 0.05 where "
        "the oracle cannot reach the ceiling; n/a = ceiling above 0.6 (still <= 1.02); "
        "WORSE = above 1.02. `*` = axis not learned (shift kept at zero).",
        "",
        "| last -> next | axis | ceiling | oracle | pmol | verdict | max shift (m) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        for a in r["axes"]:
            star = "" if a["learned"] else "*"
            lines.append(f"| {r['last']} -> {r['next']} | {a['axis']} | {a['ceiling']:.3f} | "
                         f"{a['oracle']:.3f} | {a['ratio']:.3f}{star} | {a['verdict']} | "
                         f"{a['max_shift_m']:.3f} |")  # fmt: skip
    lines += [
        "",
        "| last | flight (s) | import (s) | identify (s) | learn (s) |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        ident = "-" if r["identify_s"] is None else f"{r['identify_s']:.2f}"
        lines.append(f"| {r['last']} | {r['flight_s']} | {r['import_s']:.2f} | {ident} | "
                     f"{r['learn_s']:.2f} |")  # fmt: skip
    if laps:
        lines += ["", "Laps: one lap in the middle of the next flight as the route; learning "
                  "from every lap of the last flight against each lap alone (ratios x, y, z "
                  f"on that lap, after the shift's {RAMP:g} s ramp-in).", "",
                  "| last -> next | period (s) | laps | all laps | last lap | mean single lap "
                  "| all beat last (x, y) | all beat mean single (x, y) |",
                  "|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for r in laps:
            lines.append(f"| {r['last']} -> {r['next']} | {r['period_s']} | {r['laps']} | "
                         f"{r['all laps']} | {r['last lap']} | {r['mean of single laps']} | "
                         f"{r['all laps beat one lap']} | "
                         f"{r['all laps beat the mean single lap']} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(HERE / "results" / "real-repeats"))
    ap.add_argument("--data", default=None, help="The shared Crazyflie folder")
    ap.add_argument("--quick", action="store_true", help="The first pair only, no timing")
    args = ap.parse_args(argv)
    folder = shared_crazyflie(args.data)
    if folder is None:
        print("bench_real_repeats: the shared Crazyflie data was not found (--data)")
        return 2
    ceil_mod = _ceiling_module(folder)
    env = airframe_envelope("crazyflie")
    pairs = pairs_in(folder)
    if args.quick:
        pairs = pairs[:1]
    rows, laps = [], []
    for a, b in pairs:
        for last, nxt in ((a, b), (b, a)):
            r = judge_pair(last, nxt, ceil_mod, env, timing=not args.quick and last == a)
            rows.append(r)
            print(f"{last.name} -> {nxt.name}: " + ", ".join(
                f"{x['axis']} {x['ratio']:.3f} ({x['verdict']}, ceiling {x['ceiling']:.3f}, "
                f"oracle {x['oracle']:.3f})" for x in r["axes"]) + f"; learn {r['learn_s']:.1f} s",
                flush=True)  # fmt: skip
            if not args.quick:
                lp = judge_laps(last, nxt, env)
                if lp is not None and "skipped" in lp:
                    print(f"  laps: skipped: {lp['skipped']}", flush=True)
                elif lp is not None:
                    laps.append(lp)
                    print(f"  laps: all {lp['all laps']} vs last {lp['last lap']}, mean "
                          f"single {lp['mean of single laps']}", flush=True)  # fmt: skip
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = {
        "pairs": rows, "laps": laps,
        "criteria": {"axes": sum(len(r["axes"]) for r in rows),
                     "ok": sum(a["verdict"] == "ok" for r in rows for a in r["axes"]),
                     "short": sum(a["verdict"] == "short" for r in rows for a in r["axes"]),
                     "worse": sum(a["verdict"] == "WORSE" for r in rows for a in r["axes"]),
                     "not_applicable": sum(a["verdict"] == "n/a" for r in rows for a in r["axes"]),
                     "laps_all_beat_one": sum(lp["all laps beat one lap"] for lp in laps),
                     "laps_all_beat_mean_single": sum(lp["all laps beat the mean single lap"]
                                                      for lp in laps),
                     "laps_cases": len(laps)},
        "python": sys.version.split()[0], "pmol": pmol.__version__,
    }  # fmt: skip
    name = "quick" if args.quick else "real-repeats"
    (out / f"{name}.json").write_text(json.dumps(summary, indent=1))
    (out / f"{name}.md").write_text(_table(rows, laps))
    print(json.dumps(summary["criteria"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())

r"""Convergence conditions of trial-to-trial ILC, on lifted operators and in frequency.

Lifted trial map (exact, noise-free, for the finite trial). The iteration lives
on the ``N - 1`` reachable samples (see :mod:`pmol.ilc`): the error
``e_j = h_j[1:]`` and the shift ``u_j = s_j[:N-1]``, with ``e_j = d - Pa u_j``
(``Pa`` the plant's lifted ``z P`` on ``N - 1`` samples, lower block-triangular
with ``C B`` on the diagonal).

* Without ``Q`` the error obeys exactly ``e_{j+1} = E e_j``, ::

      E = I - Pa L

  (*error space*), ``L`` the law lifted on the reachable samples. For a causal
  ``L`` (``"p"``, ``"pd"``, ``"inverse"``) ``E`` is lower block-triangular
  Toeplitz, so its eigenvalues are those of its diagonal block ``I - C B L_0``:
  the spectral radius is ``max |eig(I - C B L_0)|`` (for a diagonal loop
  ``max_axis |1 - cb_i l_i|``), whatever ``N``. It is computed so, not by a
  numerical eigen-solver (which is unreliable on such non-normal matrices).
* With ``Q`` the shift obeys exactly ``u_{j+1} - u* = M (u_j - u*)``, ::

      M = Q (I - L Pa)

  (*shift space*), ``Q`` lifted on ``N - 1`` samples with its ends; the error
  follows as ``e_j - e* = -Pa (u_j - u*)``. The error-space map ``Pa M Pa^-1``
  has the same spectrum (it is ``Q (I - Pa L)`` where ``Q`` and ``Pa`` commute)
  but cannot be formed numerically for a non-minimum-phase plant (``Pa^-1``
  grows without bound), so the singular value is given in shift space.

*Asymptotic* convergence: spectral radius ``< 1``. *Monotonic* convergence (in the
2-norm of the reachable error, or of the shift): the largest singular value ``< 1``.
Lifted matrices are dense, so they are evaluated on at most ``max_lifted``
samples (a trial of that length); for a lower-triangular Toeplitz ``E`` the
largest singular value grows with ``N`` towards its long-trial limit, the
H-infinity norm ::

    sup_w sigma_max( Q(w) (I - z P(w) L(w)) ),   z = e^{j w dt}

(for norm-optimal ILC, ``L(w)`` is the stationary gain; for coupled loops the
lifted shift-space map has ``L z P`` in the other order). With a multiplicative
uncertainty ``P_true = (I + Delta W) P``, ``|Delta| <= 1``, the robust monotonic
condition is ::

    sup_w |Q| ( sigma_max(I - z P L) + |W| sigma_max(z P L) ) < 1.

``W`` (:class:`UncertaintyWeight`) is a first-order high pass
``W(s) = bound s / (s + w_c)`` with ``w_c = 2 pi above_hz / 3``: ``|W|`` is
``0.95 bound`` at ``above_hz`` and tends to ``bound`` above it, and falls by
20 dB per decade below ``above_hz / 3``. For a diagonal loop the uncertainty
at the input, ``P (I + Delta W)``, gives the same condition.

The frequency grid (:func:`pmol.lti.frequency_grid`) is 2001 linearly
spaced points from 0 to Nyquist (inclusive) plus 400 log-spaced from 1 mHz; the
supremum is the largest grid value.

Every condition is ``value < 1``; a value within :data:`TOL` (1e-9) of 1 is
reported as holding and marked *marginal* in the notes: these maps are
ill-conditioned (a norm-optimal law leaves ``1 - |P|^2 / lam``, about
``1 - 1e-8``, near Nyquist), and floating point cannot tell such a value from 1.
A marginal mode neither decays nor grows measurably: the law does not learn there.

The lifted analysis is exact for the finite trial, the frequency bound is not:
it ignores the trial's ends, where a filtered update can diverge although its
frequency-domain bound holds (see ``q_edges`` in :mod:`pmol.ilc`).
Trust the lifted numbers.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError
from pmol.ilc._laws import IlcLaw, block_toeplitz
from pmol.lti import channel_groups, frequency_grid
from pmol.models import UncertaintyWeight, VehicleModel
from pmol.results import StaticResult, frequency_figure

#: values within TOL of 1 count as holding (marginal, see the module doc)
TOL = 1e-9


@dataclass(frozen=True)
class IlcConvergence(StaticResult):
    """Convergence conditions of one law on one plant (see the module doc).

    Attributes
    ----------
    law
        Description of the law.
    plant
        Name of the loop the trial map was evaluated on.
    samples, lifted_samples
        Trial length ``N`` and the length of the lifted evaluation (``<= N``).
    space
        ``"error"`` (reachable error, no ``Q``) or ``"shift"`` (with ``Q``).
    lower_triangular
        Whether the lifted map is lower block-triangular (causal ``L``, no ``Q``).
    spectral_radius, asymptotic
        Spectral radius of the lifted map and whether it is ``< 1``.
    sigma_max, monotonic
        Largest singular value of the lifted map and whether it is ``< 1``.
    hinf, hinf_holds, peak_hz
        ``sup_w sigma_max(Q (I - zPL))``, whether ``< 1``, and where it peaks (Hz).
    robust, robust_holds, robust_peak_hz
        The robust monotonic quantity (``None`` without an uncertainty weight).
    uncertainty
        The weight used, if any.
    f_hz, gain, robust_gain
        The frequency curves behind ``hinf`` and ``robust``.
    notes
        How the numbers were obtained.
    """

    law: str
    plant: str
    samples: int
    lifted_samples: int
    space: str
    lower_triangular: bool
    spectral_radius: float
    asymptotic: bool
    sigma_max: float
    monotonic: bool
    hinf: float
    hinf_holds: bool
    peak_hz: float
    robust: float | None
    robust_holds: bool | None
    robust_peak_hz: float | None
    uncertainty: UncertaintyWeight | None
    f_hz: NDArray[np.float64]
    gain: NDArray[np.float64]
    robust_gain: NDArray[np.float64] | None
    notes: tuple[str, ...] = ()

    @property
    def warnings(self) -> tuple[str, ...]:
        """The conditions that fail, in words (:meth:`failures`)."""
        return tuple(self.failures())

    @property
    def ok(self) -> bool:
        """True when every condition checked holds."""
        return not self.failures()

    @property
    def message(self) -> str:
        """One line: the quantities against 1, or the first condition that fails."""
        if not self.ok:
            return self.failures()[0]
        return (
            f"{self.law} on {self.plant!r}: spectral radius {self.spectral_radius:.3g}, "
            f"sigma_max {self.sigma_max:.3g}, sup |Q (1 - zPL)| {self.hinf:.3g} (all < 1)"
        )

    def _figure(self):
        curves = {"|Q (1 - zPL)|": self.gain, "robust": self.robust_gain}
        return frequency_figure(self.f_hz, curves, title=self.message, ylabel="gain")

    def failures(self) -> list[str]:
        """The conditions that fail, in words (empty when all hold)."""
        out = []
        if not self.asymptotic:
            out.append(
                f"asymptotic condition fails on {self.plant!r}: spectral radius of the lifted "
                f"trial map {self.spectral_radius:.4g} >= 1, the learning diverges"
            )
        if not self.monotonic:
            out.append(
                f"monotonic condition fails on {self.plant!r}: largest singular value of the "
                f"lifted trial map {self.sigma_max:.4g} >= 1 ({self.space} space, "
                f"{self.lifted_samples} samples); the error can grow from trial to trial"
            )
        elif not self.hinf_holds:
            out.append(
                f"long-trial monotonic bound fails on {self.plant!r}: "
                f"sup |Q (1 - zPL)| = {self.hinf:.4g} >= 1 at {self.peak_hz:.3g} Hz"
            )
        if self.robust_holds is False:
            out.append(
                f"robust monotonic condition fails: sup |Q| (|1 - zPL| + |zPL W|) = "
                f"{self.robust:.4g} >= 1 at {self.robust_peak_hz:.3g} Hz "
                f"(uncertainty {self.uncertainty.bound:g} above {self.uncertainty.above_hz:g} Hz)"
            )
        return out

    def to_dict(self) -> dict:
        """JSON-able summary (without the curves)."""
        return {
            "law": self.law,
            "plant": self.plant,
            "samples": self.samples,
            "lifted_samples": self.lifted_samples,
            "space": self.space,
            "lower_triangular": self.lower_triangular,
            "spectral_radius": self.spectral_radius,
            "asymptotic": self.asymptotic,
            "sigma_max": self.sigma_max,
            "monotonic": self.monotonic,
            "hinf": self.hinf,
            "hinf_holds": self.hinf_holds,
            "peak_hz": self.peak_hz,
            "robust": self.robust,
            "robust_holds": self.robust_holds,
            "robust_peak_hz": self.robust_peak_hz,
            "notes": list(self.notes),
        }


def _select(H: NDArray[np.float64], ax: list[int]) -> NDArray[np.float64]:
    return H[:, ax][:, :, ax]


def axis_groups(law: IlcLaw, plant: VehicleModel, n: int) -> list[list[int]]:
    """Channel groups to evaluate separately.

    The groups of :func:`pmol.lti.channel_groups` over the law's model,
    the plant and the law's filter (``[[0, 1, 2]]`` for a coupled loop, ``[[0],
    [1, 2]]`` when only y and z interact); of identical single-axis groups only
    the first is kept (e.g. ``[[0]]`` when all three axes are the same). ``n`` is
    the trial length: axes count as identical when their first ``n`` Markov
    parameters agree.
    """
    systems = [law.model.discrete, plant.discrete]
    if law.filter is not None:
        systems.append(law.filter)
    groups = channel_groups(*systems)
    mats = [law.model.discrete.markov(n + 1), plant.discrete.markov(n + 1)]
    if law.filter is not None:
        mats.append(law.filter.markov(n))
    out: list[list[int]] = []
    seen: list[list[NDArray]] = []
    for g in groups:
        if len(g) > 1:
            out.append(g)
            continue
        i = g[0]
        key = [H[:, i, i] for H in mats]
        same = (
            all(
                np.allclose(a, b, rtol=1e-12, atol=1e-15 * np.abs(b).max())
                for a, b in zip(key, k, strict=True)
            )
            for k in seen
        )
        if not any(same):
            seen.append(key)
            out.append(g)
    return out


def lifted_trial_map(
    law: IlcLaw, plant: VehicleModel, n: int, axes: list[int] | None = None
) -> tuple[NDArray[np.float64], str]:
    """The exact lifted trial map on ``n`` samples for the channels ``axes``.

    Returns the map (sample-major, ``len(axes)`` channels per sample) and its space,
    ``"error"`` (no ``Q``) or ``"shift"`` (see the module doc). Restricting to some
    axes is exact only for axis-decoupled loops and laws (:func:`axis_groups`).
    """
    ax = [0, 1, 2] if axes is None else list(axes)
    c = len(ax)
    k = c * (n - 1)
    L1 = law.lifted_gain(n, ax)
    Pa = block_toeplitz(_select(plant.discrete.advanced().markov(n - 1), ax))
    R = law.lifted_leak(n, ax)
    if law.q.half == 0 and not R.any():
        return np.eye(k) - Pa @ L1, "error"
    Q1 = np.kron(law.lifted_q(n - 1), np.eye(c))
    return Q1 @ (np.eye(k) - R - L1 @ Pa), "shift"


def ilc_convergence(
    model: VehicleModel,
    law: str | IlcLaw,
    N: int,
    *,
    q: Any = None,
    gains: Mapping[str, Any] | None = None,
    uncertainty: Mapping[str, Any] | UncertaintyWeight | None = None,
    plant: VehicleModel | None = None,
    max_lifted: int = 800,
) -> IlcConvergence:
    """Asymptotic, monotonic and robust monotonic conditions of an ILC law.

    Parameters
    ----------
    model
        The nominal model the law is designed on.
    law
        A law name (designed here with ``q`` and ``gains``) or an :class:`IlcLaw`
        designed on ``model``.
    N
        Trial length (samples).
    q
        Robust filter (see :meth:`IlcLaw.design`), only with a law name.
    gains
        Gains, e.g. ``{"kp": 2.0}``, only with a law name.
    uncertainty
        ``{"kind": "multiplicative", "bound": 0.3, "above_hz": 2.0}``: adds the
        robust monotonic condition.
    plant
        The loop the trial map is evaluated on (default: ``model``), e.g. a
        candidate true loop.
    max_lifted
        Largest trial length evaluated with dense lifted matrices.

    Returns
    -------
    IlcConvergence
    """
    if isinstance(law, IlcLaw):
        if q is not None or gains:
            raise InputError("q, gains", "None with a designed IlcLaw (they are part of it)")
        if law.model is not model:
            raise InputError("model", f"the law's design model {law.model.name!r}", model.name)
        ilc = law
    else:
        ilc = IlcLaw.design(law, model, q=q, **dict(gains or {}))
    if not (isinstance(N, (int, np.integer)) and N >= 2):
        raise InputError("N", "a trial length of at least 2 samples", N)
    plant = model if plant is None else plant
    if not isinstance(plant, VehicleModel) or not np.isclose(plant.dt, model.dt, rtol=1e-9):
        raise InputError("plant", f"a VehicleModel with dt = {model.dt} s", plant)
    weight = UncertaintyWeight.parse(uncertainty)
    notes: list[str] = list(ilc.notes)
    if ilc.notes and ilc.kind == "inverse":
        notes.append(
            "the inverse's pole on the unit circle makes the long-trial (frequency) bound "
            "infinite there; the lifted map is the finite trial's"
        )
    n = int(min(N, max(3, max_lifted)))
    if n < N:
        notes.append(
            f"lifted map evaluated on a trial of {n} of the {N} samples (dense matrices); "
            "the H-infinity bound is its long-trial limit"
        )
    groups = axis_groups(ilc, plant, n)
    if max(len(g) for g in groups) < 3:
        notes.append(
            "loop and law decouple into channel groups: evaluated group by group "
            f"({len(groups)} distinct group(s): {groups})"
        )
    lower, rho, sigma, space = _lifted_blocks(plant, groups, ilc, n, notes)

    f = frequency_grid(model.dt, linear_points=2001, highest=1.0)
    z = np.exp(2j * np.pi * f * model.dt)
    zP, Lf = z[:, None, None] * plant.discrete.freqresp(f), ilc.frequency_gain(f)
    zPL = zP @ Lf
    qf = np.abs(ilc.q.response(f, model.dt))
    R = ilc.frequency_leak(f)
    if np.any(R):  # rho's leak: the map of the shift, I - R - L zP
        s_err = np.linalg.svd(np.eye(3) - R - Lf @ zP, compute_uv=False)[:, 0]
    else:
        s_err = np.linalg.svd(np.eye(3) - zPL, compute_uv=False)[:, 0]
    gain = qf * s_err
    i = int(np.argmax(gain))
    robust = robust_peak = robust_gain = None
    if weight is not None:
        s_pl = np.linalg.svd(zPL, compute_uv=False)[:, 0]
        robust_gain = qf * (s_err + weight.magnitude(f) * s_pl)
        k = int(np.argmax(robust_gain))
        robust, robust_peak = float(robust_gain[k]), float(f[k])
    values = {
        "spectral radius": rho,
        "largest singular value": sigma,
        "H-infinity bound": float(gain[i]),
    }
    if robust is not None:
        values["robust bound"] = robust
    marginal = [k for k, v in values.items() if 1.0 <= v < 1.0 + TOL or 1.0 - TOL < v < 1.0]
    if marginal:
        notes.append(
            f"marginal: {', '.join(marginal)} within {TOL:g} of 1 (a mode the law does not "
            "learn: it neither decays nor grows measurably)"
        )
    return IlcConvergence(
        law=ilc.describe(),
        plant=plant.name,
        samples=int(N),
        lifted_samples=n,
        space=space,
        lower_triangular=lower,
        spectral_radius=rho,
        asymptotic=rho < 1.0 + TOL,
        sigma_max=sigma,
        monotonic=sigma < 1.0 + TOL,
        hinf=float(gain[i]),
        hinf_holds=bool(gain[i] < 1.0 + TOL),
        peak_hz=float(f[i]),
        robust=robust,
        robust_holds=None if robust is None else bool(robust < 1.0 + TOL),
        robust_peak_hz=robust_peak,
        uncertainty=weight,
        f_hz=f,
        gain=gain,
        robust_gain=robust_gain,
        notes=tuple(notes),
    )


def _lifted_blocks(plant: VehicleModel | None, groups, ilc, n, notes):
    """The lifted blocks of the law on the plant, per axis group, and their spectral radius."""
    blocks = []
    for ax in groups:
        M, space = lifted_trial_map(ilc, plant, n, ax)
        blocks.append(M)
    lower = ilc.causal and ilc.q.half == 0
    symmetric = all(np.allclose(b, b.T, rtol=0, atol=1e-13 * np.abs(b).max()) for b in blocks)
    if symmetric:
        # e.g. norm-optimal on its own model: E = I - Pa (Pa'Pa + R)^-1 Pa' is symmetric
        sigma = max(float(np.abs(np.linalg.eigvalsh(0.5 * (b + b.T))).max()) for b in blocks)
    else:
        sigma = max(float(np.linalg.norm(b, 2)) for b in blocks)
    if lower:
        # the diagonal block of E, I - CB L0, for all three axes at once
        d = np.eye(3) - plant.discrete.markov(2)[1] @ ilc.filter.markov(1)[0]
        rho = float(np.max(np.abs(np.linalg.eigvals(d))))
        notes.append(
            "lifted map lower block-triangular Toeplitz: its eigenvalues are those of the "
            "diagonal block I - CB L0, spectral radius max |eig(I - CB L0)|"
        )
    elif symmetric:
        rho = sigma
    else:
        rho = max(float(np.max(np.abs(np.linalg.eigvals(b)))) for b in blocks)
    return lower, rho, sigma, space

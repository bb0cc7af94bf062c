r"""Continuation along a curve of singular points (architectural singularities, self-motions).

On some paths every solution of ``R(u, lam) = 0`` is singular: ``R_u`` has a
one-dimensional kernel at every point of a solution curve and the residual
grows quadratically along that kernel (the 3-US on the circle
``(rho, z) = (10, 10)``: the platform translates with the three leg chords
parallel, and ``R_u`` has the kernel ``(1, 0, 1, 0, 1, 0) / sqrt(3)``, the three
first joints turning together). The bordered Jacobian
of pseudo-arc-length continuation (and of the ANM) is then singular all along
the curve and Newton's method converges only linearly to the double root.

The curve is a regular solution curve of the *minimally extended system*

.. math::

    F(u, v, \mu; \lambda) =
    \begin{pmatrix} R(u, \lambda) + \mu\,\psi \\ R_u(u, \lambda)\, v \\ c^T v - 1 \end{pmatrix} = 0,
    \qquad u, v \in \mathbb R^n,\ \mu \in \mathbb R,

``2 n + 1`` equations in ``2 n + 1`` unknowns plus the same parameter ``lam``,
with ``psi`` (a left null vector of ``R_u`` at an anchor point) and ``c``
(a right null vector there) fixed. ``R_u v`` is traced from the user residual
through first-order :class:`~continuation.dual.Dual` numbers, so the extended
problem is an ordinary :class:`~continuation.problem.Problem` and the ANM runs
on it unchanged, with Taylor-mode derivatives of ``R_u v`` of every order.

Why it is regular. At a point of the curve (``R = 0``, ``R_u v = 0``,
``psi^T R_u = 0``, ``psi^T R_lam = 0`` because the rank of ``[R_u R_lam]`` is
``n - 1``) the kernel of ``[R_u R_lam]`` is spanned by ``(v, 0)`` and the
curve tangent ``t``. The ``mu`` column ``psi`` fills the missing direction of
the first block, so ``dmu = 0`` and ``(du, dlam)`` lies in that plane; the
second block then requires ``psi^T (R_uu[v, du] + R_ulam v dlam) = 0``. Along
``(v, 0)`` this is ``psi^T R_uu[v, v] != 0`` (the quadratic growth off the curve),
along ``t`` it vanishes (the curve exists), so exactly one direction survives:
the extended Jacobian has full rank ``2 n + 1`` and a one-dimensional kernel.
Only ``psi^T psi_* != 0`` and ``c^T v_* != 0`` are needed of the anchors
(``psi_*``, ``v_*`` the current null vectors), so they may come from an
approximate point, and they are refreshed ("re-anchored") when these cosines
degrade along a long curve.

Why ``mu = 0``. ``(u_*, v_*, 0)`` solves ``F = 0`` for every point of the
singular curve, and the solutions of a regular system are locally unique
(implicit function theorem), so the computed branch *is* that curve, with
``mu = -psi^T R / |psi|^2 = 0`` up to the solver tolerance. A nonzero ``mu``
flags a point where ``R_u`` is singular but ``R != 0`` (the extended system
also has such solutions away from ``R = 0``; they are not solutions of the
original problem, and a bare extended Newton from a random guess often finds
them: see ``presolve`` of :func:`solve_singular`).

Main entry points: :func:`kernel_analysis`, :func:`singular_curve_problem`,
:func:`solve_singular` (and the baseline :func:`least_squares_corrector`),
:func:`continue_singular` -> :class:`SingularCurve` (pieces, projection to
``(u, lam)``, per-step diagnostics, :meth:`SingularCurve.crossings`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass, field

import numpy as np

from ._workspace import STATUS_OK
from .anm import ANMContinuer, ANMOptions, initial_tangent
from ._pieces import sampled_residual
from .branch import Branch, Counters, Segment, Termination
from .problem import Problem, _check_int
from .singular_kernel import (KernelAnalysis, kernel_analysis)  # noqa: F401
from .singular_solve import (NewtonHistory, SingularSolution, least_squares_corrector,
                             solve_singular, _newton_ext)  # noqa: F401
from .singular_system import (SingularCurveProblem, singular_curve_problem, _ExtendedResidual,
                              _SENTINELS, _patched_tape)  # noqa: F401
from ..errors import InputError, InputTypeError

log = logging.getLogger("flexkin.continuation")

__all__ = ["KernelAnalysis", "NewtonHistory", "SingularCurve", "SingularCurveProblem",
           "SingularSolution", "continue_singular", "kernel_analysis", "least_squares_corrector",
           "project", "singular_curve_problem", "solve_singular"]


# --------------------------------------------------------------------------------------
# continuation along the curve
# --------------------------------------------------------------------------------------
def project(branch: Branch, s=None) -> np.ndarray:
    """``(u, lam)`` of an extended branch at arc-lengths ``s`` (default: every step start and the end).

    Parameters
    ----------
    branch : Branch
        A branch of a :class:`SingularCurveProblem`.
    s : float or (p,) array_like, optional

    Returns
    -------
    (n+1,) or (p, n+1) ndarray
    """
    ext = branch.problem
    if not isinstance(ext, SingularCurveProblem):
        raise InputTypeError("`branch` must be a branch of a SingularCurveProblem")
    if s is None:
        X = np.array([seg.start for seg in branch.segments] + [branch.end])
    else:
        X = branch(s)
    return ext.project(X)


@dataclass
class SingularCurve:
    """A curve of singular points traced by :func:`continue_singular`.

    The curve is a string of ANM branches ("pieces") of extended problems
    (:class:`SingularCurveProblem`): a new piece starts where the anchors
    ``psi``, ``c`` of the previous one became poorly aligned with the current
    null vectors (re-anchoring: a new extended problem), or after a jump over a
    crossing with another singular curve (same or new anchors; the gap is
    bridged by a cubic Hermite segment at the end of the previous piece).
    Arc-length ``s`` runs continuously over the pieces (it is the
    pseudo-arc-length of the extended state, ``v`` and ``mu`` included).

    Attributes
    ----------
    base_problem : Problem
    branches : list of Branch
        The pieces; ``branches[i].problem`` is the i-th :class:`SingularCurveProblem`.
    termination : Termination
        ``CLOSED`` when the curve returned to its start (modulo ``period``).
    message : str
    period_shift : (n+1,) ndarray or None
        On a closed curve: ``end - start`` in ``(u, lam)``, a multiple of the
        periods (e.g. ``(0, 2 pi, 0, 2 pi, 0, 2 pi, 2 pi)`` for the self-motion).
    steps : list of dict
        Per-step diagnostics (at each step end): ``s``, ``piece``, ``lam``,
        ``residual`` (original ``max|R|``), ``mu``, ``cos_c`` = ``|c.v|/|v|``,
        ``cos_psi`` = ``|psi . psi_*|``, ``sv_min``/``sv_gap``/``sv_max`` (the
        smallest, second smallest, largest singular values of ``[R_u R_lam]``),
        ``sv_gap_u`` (second smallest of ``R_u``; ~0 at a crossing with another
        singular curve), ``sv_ext_min`` (smallest of the extended ``[F_X F_lam]``),
        ``cond_ext`` (2-norm condition number of the bordered extended Jacobian)
        and ``cond_base`` (of the bordered original Jacobian, bordered by the
        projected tangent).
    counters : Counters
        Summed over the pieces.
    jumps : list of dict
        Singular points of the extended system jumped over (``lam_from``,
        ``lam_to``, ``length`` of the Hermite bridge, ``residual`` after the correction,
        ``bridge_residual`` the residual max-norm of the extended system sampled at 7
        interior points of the bridge; a warning is logged when it exceeds
        ``residual_tol``).
    """

    base_problem: Problem
    branches: list
    termination: Termination
    message: str = ""
    period_shift: np.ndarray | None = None
    steps: list = field(default_factory=list)
    counters: Counters = field(default_factory=Counters)
    jumps: list = field(default_factory=list)

    @property
    def bifurcations(self) -> list:
        """Bifurcation points of the extended system located by the ANM engine
        (crossings with other singular curves), as ``(u, lam)`` arrays."""
        out = []
        for b in self.branches:
            for pt in getattr(b, "bifurcations", ()):
                out.append(b.problem.project(pt.U))
        return out

    @property
    def closed(self) -> bool:
        return self.termination is Termination.CLOSED

    @property
    def n_anchors(self) -> int:
        return len(self.branches)

    @property
    def length(self) -> float:
        return float(sum(b.length for b in self.branches))

    @property
    def segments(self) -> list:
        """Every segment as ``(piece index, global s0, Segment)``."""
        out, s0 = [], 0.0
        for i, b in enumerate(self.branches):
            for seg in b.segments:
                out.append((i, s0 + seg.s0, seg))
            s0 += b.length
        return out

    @property
    def start(self) -> np.ndarray:
        return self.branches[0].problem.project(self.branches[0].start)

    @property
    def end(self) -> np.ndarray:
        return self.branches[-1].problem.project(self.branches[-1].end)

    def __call__(self, s) -> np.ndarray:
        """``(u, lam)`` at global arc-length ``s`` (scalar -> (n+1,), (p,) -> (p, n+1))."""
        return self.project(s)[0]

    def project(self, s):
        """``((u, lam), X_ext)`` at global arc-length ``s`` (extended states of their pieces)."""
        s = np.asarray(s, dtype=float)
        flat = np.atleast_1d(s)
        if np.any(flat < -1e-12) or np.any(flat > self.length * (1 + 1e-12) + 1e-12):
            raise InputError(f"`s` must lie in [0, {self.length:.6g}], got {s}")
        n = self.base_problem.n
        P = np.empty((flat.size, n + 1))
        Xe = np.empty((flat.size, 2 * n + 2))
        edges = np.cumsum([0.0] + [b.length for b in self.branches])
        idx = np.clip(np.searchsorted(edges, flat, side="right") - 1, 0, len(self.branches) - 1)
        for i in np.unique(idx):
            sel = idx == i
            b = self.branches[i]
            loc = np.clip(flat[sel] - edges[i], 0.0, b.length)
            X = np.atleast_2d(b(loc))
            Xe[sel] = X
            P[sel] = b.problem.project(X)
        if s.ndim == 0:
            return P[0], Xe[0]
        return P, Xe

    def states(self, per_segment: int = 10) -> np.ndarray:
        """``(u, lam)`` sampled ``per_segment`` times per segment plus the end, (p, n+1)."""
        rows = []
        for b in self.branches:
            for seg in b.segments:
                a = np.linspace(0.0, seg.a_max, per_segment, endpoint=False)
                rows.append(b.problem.project(seg(a)))
        rows.append(self.end[None])
        return np.vstack(rows)

    def step_ends(self) -> np.ndarray:
        """``(u, lam)`` at every (corrected) step end, (steps, n+1)."""
        return np.array([b.problem.project(seg.end if seg.end is not None else seg(seg.a_max))
                         for b in self.branches for seg in b.segments])

    def at_lam(self, lam: float) -> np.ndarray:
        """Every state ``u`` of the curve with parameter ``lam``, (k, n)."""
        out = [b.problem.project(np.column_stack([u, np.full(len(u), lam)]))[:, :-1]
               if len(u) else np.empty((0, self.base_problem.n))
               for b in self.branches for u in [b.at_lam(lam)]]
        return np.vstack(out) if out else np.empty((0, self.base_problem.n))

    def steps_frame(self):
        """The per-step diagnostics :attr:`steps` as a :class:`pandas.DataFrame`."""
        import pandas as pd
        return pd.DataFrame(self.steps)

    def crossings(self, per_segment: int = 8, xtol: float = 1e-13) -> list:
        """Points where the curve crosses another singular curve (``R_u`` of corank 2).

        The test function is ``det [[R_u, psi], [c^T, 0]]`` with the anchors of
        each piece: regular along a corank-1 curve, it changes sign (linearly)
        where ``R_u`` drops to corank 2. (The determinant of the bordered
        extended Jacobian only touches 0 there: two of its singular values
        vanish together, so it does not change sign.) Sampled ``per_segment``
        times per segment and located by bisection in the arc-length to ``xtol``.

        Returns
        -------
        list of dict
            ``s``, ``lam``, ``U`` (the point ``(u, lam)``), ``sv_u`` (the two
            smallest singular values of ``R_u`` there, both ~0 at a crossing).
        """
        from .bifurcation import crossing_test_roots
        base = self.base_problem
        n = base.n
        out = []
        s0 = 0.0
        for b in self.branches:
            ext = b.problem
            B = np.zeros((n + 1, n + 1))
            B[:n, n] = ext.psi
            B[n, :n] = ext.c

            def test(loc, b=b, ext=ext, B=B):
                P = ext.project(b(min(max(loc, 0.0), b.length)))
                B[:n, :n] = base.jacobian_U(P)[1][:, :n]
                return float(np.linalg.det(B))

            # compiled: the sampling and the bisections of a segment in one call (None:
            # the problem has its own Jacobian, then the test is evaluated in Python)
            found = []
            prev = None
            for seg in b.segments:
                res = crossing_test_roots(base, seg, ext.psi, ext.c, per_segment, s0 + seg.s0,
                                          xtol)
                if res is None:
                    found = None
                    break
                roots, ends = res
                if prev is not None and prev != 0 and prev * ends[0] < 0:
                    found.append(seg.s0)  # a sign change at the junction of two segments
                found.extend(seg.s0 + roots)
                prev = int(ends[1])
            if found is not None:
                for loc in found:
                    P = _refine_crossing(ext, b, loc, B)
                    ka = kernel_analysis(base, P)
                    out.append({"s": s0 + loc, "lam": float(P[-1]), "U": P,
                                "sv_u": ka.sv_u[-2:].copy()})
                s0 += b.length
                continue
            locs = np.concatenate([seg.s0 + np.linspace(0.0, seg.a_max, per_segment + 1)
                                   for seg in b.segments]) if b.segments else np.empty(0)
            locs = np.unique(locs)
            vals = [test(x) for x in locs]
            for k in range(len(locs) - 1):
                f0, f1 = vals[k], vals[k + 1]
                if f0 == 0.0 or f0 * f1 >= 0.0:
                    continue
                lo, hi = float(locs[k]), float(locs[k + 1])
                while hi - lo > xtol * max(1.0, abs(s0 + hi)):
                    mid = 0.5 * (lo + hi)
                    fm = test(mid)
                    if fm == 0.0:
                        lo = hi = mid
                        break
                    if (fm > 0) == (f0 > 0):
                        lo = mid
                    else:
                        hi = mid
                # widen the polynomial's bracket a little and locate on the exact curve
                loc = 0.5 * (lo + hi)
                P = _refine_crossing(ext, b, loc, B)
                ka = kernel_analysis(base, P)
                out.append({"s": s0 + loc, "lam": float(P[-1]), "U": P,
                            "sv_u": ka.sv_u[-2:].copy()})
            s0 += b.length
        return out


def _refine_crossing(ext, b, loc, B, h: float = 2e-3):
    """Locate a crossing precisely from exact curve points on both sides of it.

    The piece's polynomial brackets the crossing only to its series accuracy,
    and right at the crossing the extended system is itself singular. So four
    points of the polynomial at arc-lengths ``loc + h * (-2, -1, 1, 2)`` are
    put exactly onto the curve by Newton's method on the extended system at
    their fixed ``lam`` (well conditioned away from the crossing); the test
    function, analytic with a simple zero along the curve, is interpolated in
    ``lam`` by a cubic through them and its root taken; the state there is the
    cubic interpolant of the four exact points.
    """
    from ._workspace import _Workspace
    base = ext.base_problem
    n = base.n
    ws = _Workspace(ext, 2)
    e_lam = np.zeros(2 * n + 2)
    e_lam[-1] = 1.0

    def exact(X):
        X = np.array(X, dtype=float)
        status, its, res, step = ws.correct(X, e_lam, 1e-14, 12)
        return X, (status == STATUS_OK or res < 1e-12)

    def test(X):
        B[:n, :n] = base.jacobian_U(ext.project(X))[1][:, :n]
        return float(np.linalg.det(B))

    lams, vals, pts = [], [], []
    for k in (-2, -1, 1, 2):
        x = min(max(loc + k * h, 0.0), b.length)
        X, ok = exact(b(x))
        if ok:
            lams.append(X[-1])
            vals.append(test(X))
            pts.append(X)
    lams = np.asarray(lams)
    if len(lams) < 4 or len(set(np.sign(vals))) < 2 or np.min(np.abs(np.diff(np.sort(lams)))) < 1e-7:
        return ext.project(b(loc))
    c = np.polynomial.polynomial.polyfit(lams - lams.mean(), vals, 3)
    roots = np.polynomial.polynomial.polyroots(c)
    roots = roots[np.abs(roots.imag) < 1e-12].real + lams.mean()
    lam_b = float(ext.project(b(loc))[-1])
    if roots.size == 0:
        return ext.project(b(loc))
    lam_c = float(roots[np.argmin(np.abs(roots - lam_b))])
    if not lams.min() <= lam_c <= lams.max():
        return ext.project(b(loc))
    # the point itself: each component interpolated in lam by the same cubic
    # (Newton at lam_c would meet the singular extended system)
    P = np.array([ext.project(X) for X in pts])
    out = np.empty(n + 1)
    cj = np.polynomial.polynomial.polyfit(lams - lams.mean(), P[:, :n], 3)  # (one fit, n columns)
    out[:n] = np.polynomial.polynomial.polyval(lam_c - lams.mean(), cj)
    out[-1] = lam_c
    return out


def _bordered_cond(J, t) -> float:
    # (the 2-norm condition number s_max / s_min, as np.linalg.cond, without its checks)
    sv = np.linalg.svd(np.vstack([J, t[None, :]]), compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf


def _diagnostics(ext: SingularCurveProblem, X, t, piece, s) -> dict:
    base = ext.base_problem
    n = base.n
    P = ext.project(X)
    r, J = ext.jacobian_U(X)
    # the first n rows of the extended system are R + mu psi: its Jacobian in (u, lam) is
    # that of R (the same tape nodes; no second sweep of the original tape)
    if type(base).jacobian_U is Problem.jacobian_U:
        Jb = np.ascontiguousarray(J[:n][:, list(range(n)) + [2 * n + 1]])
        rb = r[:n] - X[ext.mu_column] * ext.psi
    else:  # (a problem with its own Jacobian)
        rb, Jb = base.jacobian_U(P)
    sv = np.linalg.svd(Jb, compute_uv=False)
    uu, svu, vtu = np.linalg.svd(Jb[:, :n])
    v = X[ext.v_columns]
    tb = ext.project(t)
    tb = tb / np.linalg.norm(tb) if np.linalg.norm(tb) > 0 else tb
    sv_ext = np.linalg.svd(J, compute_uv=False)
    return {"s": float(s), "piece": piece, "lam": float(X[-1]),
            "residual": float(np.max(np.abs(rb))), "residual_ext": float(np.max(np.abs(r))),
            "mu": float(X[ext.mu_column]),
            "cos_c": float(abs(ext.c @ v) / np.linalg.norm(v)),
            "cos_psi": float(abs(ext.psi @ uu[:, -1])),
            "sv_min": float(sv[-1]), "sv_gap": float(sv[-2]), "sv_max": float(sv[0]),
            "sv_gap_u": float(svu[-2]) if n > 1 else math.inf,
            "sv_ext_min": float(sv_ext[-1]),
            "cond_ext": _bordered_cond(J, t), "cond_base": _bordered_cond(Jb, tb)}


def _periodic_closure(seg: Segment, ext: SingularCurveProblem, start, period, tol, s_seg0,
                      min_s):
    """``(a, shift)`` if the projected segment passes through ``start + k * period``."""
    coeffs = ext.project(seg.coeffs)             # (K+1, n+1) projected coefficients
    fin = np.isfinite(period) & (period > 0)
    # cheap rejection: |P_j(a) - P_j(0)| <= B_j = sum_{k>=1} |c_kj| a_max^k, and the distance
    # reduced modulo a period is 1-Lipschitz, so every point of the segment is farther
    # than max_j (reduced |P_j(0) - start_j| - B_j) from every image of the start
    D0 = coeffs[0] - start
    D0[fin] -= np.round(D0[fin] / period[fin]) * period[fin]
    B = np.abs(coeffs[1:]).T @ (seg.a_max ** np.arange(1, coeffs.shape[0]))
    if np.max(np.abs(D0) - B) > (1.0 + 1e-9) * max(1e3 * tol, 0.1 * seg.a_max + tol):
        return None
    pseg = Segment(coeffs, seg.a_max, 0.0)
    a = np.linspace(0.0, seg.a_max, 8 * seg.order + 1)
    P = pseg(a)
    D = P - start
    k = np.zeros_like(D)
    k[:, fin] = np.round(D[:, fin] / period[fin])
    dist = np.max(np.abs(D - k * period), axis=1)
    j = int(np.argmin(dist))
    if dist[j] > max(1e3 * tol, 0.1 * seg.a_max + tol):
        return None
    shift = k[j] * period
    target = start + shift
    x = float(a[j])
    for _ in range(30):  # Newton on g(a) = (P(a) - target) . P'(a)
        d = pseg(x) - target
        d1 = pseg.derivative(x)
        d2 = pseg.derivative(x, 2)
        g = float(d @ d1)
        dg = float(d1 @ d1 + d @ d2)
        if dg <= 0:
            break
        step = g / dg
        x -= step
        if abs(step) < 1e-15 * max(1.0, abs(x)):
            break
    if not (0.0 < x <= seg.a_max * (1 + 1e-12)) or s_seg0 + x < min_s:
        return None
    if np.max(np.abs(pseg(x) - target)) >= tol:
        return None
    return min(x, seg.a_max), shift


def _correct(ext: SingularCurveProblem, Xl, border, tol, maxit=12):
    """Newton on ``[F(X); border . (X - X_pred)] = 0`` from ``Xl`` (2n+2), in place.

    Returns ``(converged, max|F|)``.
    """
    pred = Xl.copy()
    res = math.inf
    for _ in range(maxit + 1):
        r, J = ext.jacobian_U(Xl)
        res = float(np.max(np.abs(r)))
        if not np.isfinite(res):
            return False, res
        if res <= tol:
            return True, res
        A = np.vstack([J, border[None, :]])
        b = -np.append(r, border @ (Xl - pred))
        try:
            dX = np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            return False, res
        Xl += dX
    r = ext.residual_U(Xl)
    res = float(np.max(np.abs(r)))
    return res <= tol, res


def _truncate(seg: Segment, a: float, ext: SingularCurveProblem, tol: float) -> Segment:
    """The segment cut at ``a``, its end corrected onto ``F = 0``."""
    end = seg(a)
    res = float(np.max(np.abs(ext.residual_U(end))))
    corr = 0.0
    if res > tol:
        before = end.copy()
        ok, _ = _correct(ext, end, seg.unit_tangent(a), tol)
        if ok:
            corr = float(np.max(np.abs(end - before)))
        else:  # keep the polynomial value
            end = before
    return Segment(seg.coeffs, a, seg.s0, seg.rcond, res, corr, end)


def _hermite_bridge(U0, t0, U1, t1, s0, order) -> Segment:
    """Cubic Hermite segment from ``(U0, t0)`` to ``(U1, t1)`` (unit tangents), as a Segment."""
    d = U1 - U0
    L = float(np.linalg.norm(d))
    c = np.zeros((order + 1, U0.size))
    c[0] = U0
    c[1] = t0
    c[2] = (3.0 * d / L - 2.0 * t0 - t1) / L
    c[3] = (t0 + t1 - 2.0 * d / L) / (L * L)
    return Segment(c, L, s0, math.nan, math.nan, 0.0, U1.copy())


def _retangent(ext_old, ext_new, Xl, t):
    """The tangent ``t`` of the old extended problem in the normalisation of the new one."""
    v = Xl[ext_old.v_columns]
    dv = t[ext_old.v_columns]
    cv = float(ext_new.c @ v)
    out = t.copy()
    out[ext_new.v_columns] = dv / cv - v * float(ext_new.c @ dv) / (cv * cv)
    return out / np.linalg.norm(out)


def _stalled(lengths, n=4, ratio=0.75) -> bool:
    """The last ``n`` step lengths each shrank by more than ``ratio`` (steps piling
    up at a singular point of the extended system, e.g. a crossing of two curves)."""
    if len(lengths) < n + 1:
        return False
    a = lengths[-(n + 1):]
    return all(a[i + 1] < ratio * a[i] for i in range(n))


def continue_singular(problem: Problem, u0, lam0, direction: int = 1, *, v0=None, period=None,
                      reanchor: bool = True, anchor_min: float = 0.5, max_anchors: int = 100,
                      jump: bool = True, max_jumps: int = 50, correct_start: bool = True,
                      callback=None, order: int = 20, eps: float = 1e-6, tol: float = 1e-10,
                      max_steps: int = 1000, lam_range=None, box=None,
                      **anm_options) -> SingularCurve:
    r"""Trace a curve of singular points of ``R(u, lam) = 0`` by the ANM on the extended system.

    Parameters
    ----------
    problem : Problem
        The original problem.
    u0 : (n,) array_like
        A point of (or near) the singular curve at ``lam0``; corrected by
        :func:`solve_singular` unless ``correct_start`` is false.
    lam0 : float
    direction : {+1, -1}
        Initial direction in ``lam``.
    v0 : (n,) array_like, optional
        Guess of the kernel vector.
    period : float or (n+1,) array_like, optional
        Periods of the components of ``(u, lam)`` (``inf`` or ``0``: not
        periodic; a scalar applies to every component, e.g. ``2 pi`` for
        angles); default ``problem.periods`` when it has any. The curve is
        ``CLOSED`` when its ``(u, lam)`` returns to the start shifted by a
        multiple of the periods (``period_shift``), whatever the anchors.
    reanchor : bool
        Start a new piece with fresh ``psi``, ``c`` (the null vectors at the
        current step end) when ``cos_c = |c.v|/|v|`` or ``cos_psi = |psi.psi_*|``
        falls below ``anchor_min``.
    anchor_min : float in (0, 1)
    max_anchors : int
        Maximum number of pieces (re-anchorings + jumps + 1).
    jump : bool
        When the steps pile up at a singular point of the extended system
        (a crossing with another singular curve, where ``R_u`` has corank 2),
        jump over it: predict beyond the point along the tangent, correct
        (Newton, bordered by the tangent) and bridge the gap by a cubic
        Hermite segment (recorded in :attr:`SingularCurve.jumps`).
    max_jumps : int
    correct_start : bool
    callback : callable, optional
        ``callback(segment, continuer)`` after each step; ``False`` stops.
    order, eps, tol, max_steps, lam_range, **anm_options
        As for :func:`~continuation.continue_branch` (``max_steps`` counts the
        steps of all pieces).
    box : (array_like, array_like), optional
        Lower and upper bounds (``n`` entries each, ``+-inf`` for none) of the
        state ``u`` of the original problem; the curve stops (``BOX``) where it
        leaves the box (``v`` and ``mu`` are not bounded). The engine's bifurcation detection is off by
        default on the extended system (``bifurcations="off"``): the crossings
        with other singular curves are located by :meth:`SingularCurve.crossings`.

    Returns
    -------
    SingularCurve
        ``termination`` is ``CLOSED`` on a return to the start (modulo the
        periods), else that of the last piece (``LAM_RANGE``, ``MAX_STEPS``, ...).

    Examples
    --------
    >>> import numpy as np
    >>> from continuation import Problem
    >>> from continuation.singular import continue_singular
    >>> # a curve of double roots u0 = sin(lam), u1 = lam (R quadratic off it)
    >>> p = Problem(lambda u, lam: [(u[0] - np.sin(lam)) ** 2 + (u[1] - lam), u[1] - lam], 2)
    >>> curve = continue_singular(p, [0.0, 0.0], 0.0, lam_range=(-1.0, 1.0))
    >>> curve.termination.name, bool(np.max(np.abs(curve.end[0] - np.sin(1.0))) < 1e-10)
    ('LAM_RANGE', True)
    """
    if direction not in (1, -1):
        raise InputError(f"`direction` must be +1 or -1, got {direction!r}")
    if not 0.0 < anchor_min < 1.0:
        raise InputError(f"`anchor_min` must be in the open interval (0, 1), got {anchor_min!r}")
    max_anchors = _check_int("max_anchors", max_anchors, 1)
    max_jumps = _check_int("max_jumps", max_jumps, 0)
    n = problem.n
    if period is None and np.any(getattr(problem, "periods", np.zeros(1)) > 0):
        period = problem.periods
    if period is None:
        per = None
    else:
        per = np.broadcast_to(np.asarray(period, dtype=float), (n + 1,)).copy()
        per[~np.isfinite(per)] = 0.0
        if np.any(per < 0):
            raise InputError(f"`period` must be >= 0 (0 or inf: not periodic), got {period!r}")
    if "bifurcations" in {f.name for f in dataclasses.fields(ANMOptions)}:
        # the crossings with other singular curves are found by SingularCurve.crossings();
        # the engine's determinant test sees them as even crossings (costly to locate)
        anm_options.setdefault("bifurcations", "off")
    if box is not None:
        try:
            lo_b, hi_b = (np.asarray(b, dtype=float).reshape(-1) for b in box)
        except (TypeError, ValueError):
            raise InputError(f"`box` must be a pair (lower, upper) of arrays, got {box!r}") from None
        if lo_b.shape != (n,) or hi_b.shape != (n,):
            raise InputError(f"`box` bounds must have n = {n} entries, got {lo_b.size} and "
                             f"{hi_b.size}")
        free = np.full(n + 1, np.inf)
        box = (np.concatenate([lo_b, -free]), np.concatenate([hi_b, free]))
    opts = ANMOptions(order=order, eps=eps, tol=tol, max_steps=max_steps, lam_range=lam_range,
                      box=box, **anm_options)
    if correct_start:
        sol = solve_singular(problem, lam0, u0, v_guess=v0, tol=min(tol, 1e-12))
        ext, X = sol.problem, sol.X
    else:
        ext, X = singular_curve_problem(problem, np.append(np.asarray(u0, float), lam0), v0=v0)
    start = np.append(X[:n], float(lam0))
    lam = float(lam0)
    tangent = None
    branches: list[Branch] = []
    steps: list[dict] = []
    jumps: list[dict] = []
    counters = Counters()
    s_global = 0.0
    term, message, shift = Termination.RUNNING, "", None
    total_steps = 0
    min_s = 4.0 * max(opts.closed_tol, 1e-9)
    while True:
        piece = len(branches)
        popts = ANMOptions(**{**opts.as_dict(), "max_steps": max(opts.max_steps - total_steps, 1)})
        cont = ANMContinuer(ext, X, lam, direction, popts, tangent=tangent,
                            correct_start=False)  # start: solve_singular / corrected ends
        state = {"action": None, "why": "", "closure": None}
        lengths: list[float] = []
        s_piece0 = s_global

        def cb(seg, c, ext=ext, piece=piece, state=state, s_piece0=s_piece0, lengths=lengths):
            Xe = c.state.U
            d = _diagnostics(ext, Xe, c.state.tangent, piece, s_piece0 + c.state.s)
            steps.append(d)
            lengths.append(seg.a_max)
            if per is not None and total_steps + len(c.segments) >= 2:
                hit = _periodic_closure(seg, ext, start, per, opts.closed_tol,
                                        s_piece0 + seg.s0, min_s)
                if hit is not None:
                    state["closure"] = hit
                    return False
            if callback is not None and callback(seg, c) is False:
                state["action"] = "callback"
                return False
            more = len(branches) + 1 < max_anchors
            if jump and more and len(jumps) < max_jumps and _stalled(lengths):
                state["action"] = "jump"
                return False
            if reanchor and more and min(d["cos_c"], d["cos_psi"]) < anchor_min \
                    and d["sv_gap_u"] > 1e-6 * d["sv_max"]:
                state["action"] = "reanchor"
                state["why"] = (f"re-anchored at {ext.lam_name} = {Xe[-1]:.10g} "
                                f"(cos_c {d['cos_c']:.3f}, cos_psi {d['cos_psi']:.3f})")
                return False
            return None

        cont.run(cb)
        segs = list(cont.segments)
        t_piece = cont.state.termination
        msg = cont.state.message
        action = state["action"]
        if state["closure"] is not None:
            a, shift = state["closure"]
            segs[-1] = _truncate(segs[-1], a, ext, opts.tol)
            k = shift / np.where(per > 0, per, 1.0)
            t_piece, msg = Termination.CLOSED, (
                f"{Termination.CLOSED.value} (modulo the periods: shifted by "
                f"{np.round(k).astype(int).tolist()} periods)")
            action = None
        elif action == "reanchor":
            msg = state["why"]
        elif action == "callback":
            t_piece = Termination.CALLBACK
            msg = Termination.CALLBACK.value
            action = None
        elif t_piece is Termination.CLOSED:  # the engine's own test (literal or periodic)
            shift = ext.project(segs[-1].end) - start
            if per is not None:
                k = np.where(per > 0, np.round(shift / np.where(per > 0, per, 1.0)), 0.0)
                shift = k * per
            else:
                shift = np.zeros(n + 1)
        if action == "jump":
            Xe = cont.state.U.copy()
            te = cont.state.tangent.copy()
            r = lengths[-1] / lengths[-2]
            h = max(2.0 * lengths[-1], 3.0 * lengths[-1] * r / (1.0 - r))
            landed = None
            for _ in range(6):
                Xj = Xe + h * te
                _, res = _correct(ext, Xj, te, min(opts.tol, 1e-12))
                ok = res <= opts.tol
                if ok and np.max(np.abs(Xj - (Xe + h * te))) < 0.5 * h:
                    landed = Xj
                    break
                h *= 2.0
            if landed is not None:
                tj = initial_tangent(ext, landed, 1)
                if tj @ te < 0:
                    tj = -tj
                bridge = _hermite_bridge(Xe, te, landed, tj, cont.state.s, opts.order)
                # the bridge's residual (extended system), sampled inside it as connectors are
                worst = sampled_residual(cont._probe, bridge)
                segs.append(bridge)
                jumps.append({"piece": piece, "lam_from": float(Xe[-1]),
                              "lam_to": float(landed[-1]), "length": float(segs[-1].a_max),
                              "residual": float(res), "bridge_residual": float(worst)})
                if opts.residual_tol is not None and worst > opts.residual_tol:
                    log.warning("continue_singular: the bridge over the singular point near "
                                "%s = %.10g has residual %.2e > residual_tol", ext.lam_name,
                                Xe[-1], worst)
                msg = f"jumped over a singular point of the extended system near " \
                      f"{ext.lam_name} = {0.5 * (Xe[-1] + landed[-1]):.10g}"
            else:
                action = None
                msg = f"stalled at a singular point of the extended system near " \
                      f"{ext.lam_name} = {Xe[-1]:.10g}; the jump failed"
                t_piece = Termination.STEP_TOO_SMALL
        br = Branch(ext, segs, t_piece, cont.counters, popts, direction=direction, message=msg,
                    **({"bifurcations": cont.bifurcations} if hasattr(cont, "bifurcations") else {}))
        branches.append(br)
        for key, val in cont.counters.as_dict().items():
            setattr(counters, key, getattr(counters, key) + val)
        total_steps += len(cont.segments)
        s_global += br.length
        if action not in ("reanchor", "jump") or total_steps >= opts.max_steps:
            term, message = t_piece, msg
            if action in ("reanchor", "jump"):
                term, message = Termination.MAX_STEPS, Termination.MAX_STEPS.value
            break
        Xe = br.end.copy()
        te = segs[-1].unit_tangent(segs[-1].a_max)
        if action == "reanchor" or (reanchor and steps and
                                    min(steps[-1]["cos_c"], steps[-1]["cos_psi"]) < anchor_min):
            P = ext.project(Xe)
            ka = kernel_analysis(problem, P)
            v = Xe[ext.v_columns]
            new = SingularCurveProblem(problem, ka.left_null_u, v, anchor=P)
            te = _retangent(ext, new, Xe, te)
            X = new.lift(P[:n], v)
            X[new.mu_column] = Xe[ext.mu_column]
            ext = new
        else:
            X = Xe[:-1].copy()
        lam = float(Xe[-1])
        tangent = te
        log.debug("continue_singular: %s", msg)
    return SingularCurve(problem, branches, term, message, shift, steps, counters, jumps)

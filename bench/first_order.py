r"""Textbook first-order pseudo-arclength continuation (the baseline of the benchmarks).

Keller's method as in Allgower & Georg, *Introduction to Numerical Continuation
Methods* (ch. 2 and 6) and Seydel, *Practical Bifurcation and Stability
Analysis* (ch. 4), written here independently of the ANM engine and using
only ``problem.residual`` and ``problem.jacobian``:

* **predictor**: Euler step along the unit tangent, ``U_p = U_i + h t_i``;
* **corrector**: Newton's method on the bordered system

  .. math::

      \begin{pmatrix} R(U) \\ t_i^T (U - U_p) \end{pmatrix} = 0, \qquad
      \begin{pmatrix} R_u & R_\lambda \\ t_i^T \end{pmatrix} \delta U
      = -\begin{pmatrix} R(U) \\ t_i^T (U - U_p) \end{pmatrix},

  full Newton (the Jacobian re-evaluated and re-factorised at every iterate);
  converged when ``max|R| <= tol`` and ``max|dU| <= xtol``;
* **tangent** at the new point: ``[J(U_{i+1}); t_i^T] t = (0, .., 0, 1)``,
  normalised (this also keeps the orientation, ``t_{i+1} . t_i > 0``);
* **step size**: ``h <- h * clip(n_opt / n_iter, 1/2, 2)`` after a success, bounded
  by ``h_max``; halved after a failed corrector (divergence, too many
  iterations, or a corrected point farther than ``h`` from the predictor, or
  a tangent that turns by more than ``max_angle``).

The branch stops at the first converged point beyond ``lam_range``; the branch
is cut where the cubic Hermite interpolant of that last interval reaches the
bound (``FOResult.s_end``). (Newton at fixed ``lam`` on the bound is avoided:
on the benchmark branch the end ``z = 0`` is a bifurcation point, where ``R_u``
is singular.)

No printing, no timing inside.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["FOCounters", "FOResult", "first_order_continuation", "hermite_eval",
           "hermite_sample", "hermite_turning_points", "null_tangents"]


@dataclass
class FOCounters:
    """Work done by a first-order run."""

    steps: int = 0
    rejected_steps: int = 0
    residual_evaluations: int = 0
    jacobian_evaluations: int = 0
    factorisations: int = 0
    newton_iterations: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class FOResult:
    """Points and unit tangents of a first-order branch.

    Attributes
    ----------
    points : (p, n + 1) ndarray
        ``U_i = (u_i, lam_i)``, in order along the branch.
    tangents : (p, n + 1) ndarray
        Unit tangents ``t_i`` (``J(U_i) t_i = 0``), consistently oriented.
    counters : FOCounters
    termination : str
        ``"lam_range"``, ``"max_steps"``, ``"step_too_small"``, ``"stop"``.
    steps_h : (p - 1,) ndarray
        Step lengths ``h`` of the accepted steps.
    s_end : float
        Cumulative chord length at which the branch ends: where the Hermite
        interpolant of the last interval crosses the ``lam`` bound (the last
        point itself is a converged point just beyond it), else the total.
    """

    points: np.ndarray
    tangents: np.ndarray
    counters: FOCounters
    termination: str
    steps_h: np.ndarray = field(default_factory=lambda: np.empty(0))
    s_end: float = float("nan")


def _null_tangent(J, border):
    """Unit solution of ``[J; border^T] t = e_last`` (oriented along ``border``)."""
    m = J.shape[1]
    A = np.vstack([J, border[None, :]])
    rhs = np.zeros(m)
    rhs[-1] = 1.0
    t = np.linalg.solve(A, rhs)
    return t / np.linalg.norm(t)


def _issparse(a) -> bool:
    if not type(a).__module__.startswith("scipy.sparse"):
        return False
    from scipy.sparse import issparse
    return issparse(a)


def _chord_length(points):
    P = np.asarray(points, dtype=float)
    return float(np.sum(np.linalg.norm(np.diff(P, axis=0), axis=1))) if len(P) > 1 else 0.0


def _hermite_crossing(P0, P1, t0, t1, bound):
    """``tau`` in [0, 1] where the last component of the Hermite interval reaches ``bound``."""
    d = float(np.linalg.norm(P1 - P0))
    f = lambda tau: hermite_eval(P0, P1, t0 * d, t1 * d, np.array([tau]))[0, -1] - bound  # noqa: E731
    a, b = 0.0, 1.0
    fa = f(a)
    if fa == 0.0:
        return 0.0
    if fa * f(b) > 0:
        return 1.0
    for _ in range(60):
        mid = 0.5 * (a + b)
        fm = f(mid)
        if (fm > 0) == (fa > 0):
            a, fa = mid, fm
        else:
            b = mid
    return 0.5 * (a + b)


def first_order_continuation(problem, u0, lam0, direction=1, *, h0=0.1, h_max=1.0, h_min=1e-10,
                             tol=1e-12, xtol=1e-10, max_newton=8, n_opt=3, max_angle=0.5,
                             max_steps=100_000, lam_range=None, jacobian=None,
                             stop=None) -> FOResult:
    """Trace one branch of ``problem`` by first-order pseudo-arclength continuation.

    Parameters
    ----------
    problem : continuation.Problem
        Only ``problem.residual(u, lam)`` and ``problem.jacobian(u, lam)`` are used.
    u0 : (n,) array_like
        Start state, corrected by Newton's method at fixed ``lam0``.
    lam0 : float
    direction : {+1, -1}
        Initial direction in ``lam``.
    h0, h_max, h_min : float
        Initial, maximum and minimum step length (Euclidean, in ``U = (u, lam)``).
    tol : float
        Residual max-norm for convergence of the corrector.
    xtol : float
        Newton update max-norm for convergence of the corrector.
    max_newton : int
        Corrector iterations before the step is rejected.
    n_opt : int
        Desired number of corrector iterations (step-size adaptation).
    max_angle : float
        Largest accepted angle (rad) between successive tangents.
    max_steps : int
    lam_range : (lo, hi) or None
    jacobian : callable, optional
        ``jacobian(u, lam) -> dR/dU`` of shape ``(n, n + 1)`` in place of
        ``problem.jacobian``. When it returns a ``scipy.sparse`` matrix every
        linear solve (start correction, corrector, tangents) is a sparse LU
        (:func:`scipy.sparse.linalg.splu`, the border row scaled to ``1e-3``
        of the largest Jacobian entry, threshold pivoting 0.1) of the bordered
        matrix, and the
        initial tangent is the solution of ``[J; e_lam^T] t = e_last`` instead
        of an SVD (``R_u`` must be nonsingular at the start). Each LU counts as
        one factorisation.
    stop : callable, optional
        ``stop(U) -> bool`` on each accepted point: the branch ends there
        (termination ``"stop"``).

    Returns
    -------
    FOResult
    """
    n = problem.n
    c = FOCounters()

    def res(U):
        c.residual_evaluations += 1
        return problem.residual(U[:n], U[n])

    jac_of = problem.jacobian if jacobian is None else jacobian

    def jac(U):
        c.jacobian_evaluations += 1
        return jac_of(U[:n], U[n])

    def bordered_solve(J, border, rhs):
        if _issparse(J):
            # the border row scaled down (and threshold pivoting) so that the LU does
            # not pivot on it early, which fills the factors (as the sparse engine does)
            import scipy.sparse as sp
            from scipy.sparse.linalg import splu
            w = 1e-3 * float(np.max(np.abs(J.data), initial=1.0)) \
                / max(float(np.max(np.abs(border))), 1e-300)
            M = sp.vstack([J, sp.csr_matrix(w * border[None, :])], format="csc")
            b = np.array(rhs, dtype=float)
            b[-1] *= w
            return splu(M, diag_pivot_thresh=0.1).solve(b)
        return np.linalg.solve(np.vstack([J, border[None, :]]), rhs)

    # start point: Newton at fixed lam0
    U = np.append(np.asarray(u0, dtype=float), float(lam0))
    for _ in range(50):
        r = res(U)
        if np.max(np.abs(r)) <= tol:
            break
        J = jac(U)
        c.factorisations += 1
        if _issparse(J):
            from scipy.sparse.linalg import spsolve
            U[:n] += spsolve(J.tocsc()[:, :n], -r)
        else:
            U[:n] += np.linalg.solve(J[:, :n], -r)
    else:
        raise RuntimeError("first_order_continuation: the start point did not converge")
    J = jac(U)
    c.factorisations += 1
    if _issparse(J):  # initial tangent: [J; e_lam^T] t = e_last, then normalised
        e_lam = np.zeros(n + 1)
        e_lam[-1] = 1.0
        t = bordered_solve(J, e_lam, e_lam) * direction
    else:
        _, _, vt = np.linalg.svd(J)  # initial tangent: the null vector of J
        t = vt[-1] * (np.sign(vt[-1][-1]) * direction if vt[-1][-1] != 0 else 1.0)
    t /= np.linalg.norm(t)

    pts = [U.copy()]
    tans = [t.copy()]
    hs = []
    h = min(h0, h_max)
    lo, hi = (-np.inf, np.inf) if lam_range is None else (float(lam_range[0]), float(lam_range[1]))
    termination = "max_steps"
    s_end = None

    while c.steps < max_steps:
        # --- predictor / corrector ---------------------------------------------
        Up = U + h * t
        V = Up.copy()
        ok = False
        its = 0
        dmax = np.inf
        for _ in range(max_newton + 1):
            r = res(V)
            if not np.all(np.isfinite(r)):
                break
            if dmax <= xtol and np.max(np.abs(r)) <= tol:
                ok = True
                break
            if its == max_newton:
                break
            g = np.append(r, t @ (V - Up))
            J = jac(V)
            c.factorisations += 1
            try:
                dV = bordered_solve(J, t, -g)
            except (np.linalg.LinAlgError, RuntimeError):  # (splu: "exactly singular")
                break
            V += dV
            its += 1
            c.newton_iterations += 1
            dmax = float(np.max(np.abs(dV)))
            if not np.all(np.isfinite(V)):
                break
        if ok and np.linalg.norm(V - Up) > h:
            ok = False  # jumped elsewhere
        if ok:
            Jn = jac(V)
            c.factorisations += 1
            if _issparse(Jn):
                rhs = np.zeros(n + 1)
                rhs[-1] = 1.0
                try:
                    tn = bordered_solve(Jn, t, rhs)
                    tn = tn / np.linalg.norm(tn)
                except RuntimeError:  # (exactly singular)
                    tn = None
            else:
                tn = _null_tangent(Jn, t)
            if tn is None or not np.all(np.isfinite(tn)) \
                    or np.arccos(np.clip(tn @ t, -1.0, 1.0)) > max_angle:
                ok = False
        if not ok:
            c.rejected_steps += 1
            h *= 0.5
            if h < h_min:
                termination = "step_too_small"
                break
            continue
        # --- accepted ---------------------------------------------------------------
        hs.append(h)
        U, t = V, tn
        pts.append(U.copy())
        tans.append(t.copy())
        c.steps += 1
        if stop is not None and stop(U):
            termination = "stop"
            break
        if not lo <= U[-1] <= hi:
            # the last point (converged, on R = 0) lies beyond the bound: the branch is
            # cut where the Hermite interpolant of the last interval reaches it
            bound = lo if U[-1] < lo else hi
            s_end = _chord_length(pts) - np.linalg.norm(pts[-1] - pts[-2]) \
                + _hermite_crossing(pts[-2], pts[-1], tans[-2], tans[-1], bound) \
                * np.linalg.norm(pts[-1] - pts[-2])
            termination = "lam_range"
            break
        h = min(h * float(np.clip(n_opt / max(its, 1), 0.5, 2.0)), h_max)

    if s_end is None:
        s_end = _chord_length(pts)
    return FOResult(np.array(pts), np.array(tans), c, termination, np.array(hs), float(s_end))


def hermite_eval(P0, P1, T0, T1, tau):
    """Cubic Hermite curve between ``P0`` and ``P1`` with end tangents ``T0``, ``T1``
    (already scaled by the chord), at ``tau`` in [0, 1] (shape (p,)) -> (p, m)."""
    tau = np.asarray(tau, dtype=float)[:, None]
    t2, t3 = tau * tau, tau * tau * tau
    return ((2 * t3 - 3 * t2 + 1) * P0 + (t3 - 2 * t2 + tau) * T0
            + (-2 * t3 + 3 * t2) * P1 + (t3 - t2) * T1)


def hermite_sample(points, tangents, n_samples=200, s_end=None):
    """``n_samples`` points of the piecewise cubic Hermite interpolant of a point branch.

    Each interval ``[U_i, U_{i+1}]`` is the cubic Hermite curve with end tangents
    ``t_i d_i``, ``t_{i+1} d_i``, ``d_i = |U_{i+1} - U_i|`` the chord; the samples
    are equally spaced in the cumulative chord length, from 0 to ``s_end``
    (default: the total chord length).

    Returns
    -------
    s : (n_samples,) ndarray
        Cumulative chord length of each sample.
    V : (n_samples, m) ndarray
    """
    P = np.asarray(points, dtype=float)
    T = np.asarray(tangents, dtype=float)
    d = np.linalg.norm(np.diff(P, axis=0), axis=1)
    s_nodes = np.concatenate([[0.0], np.cumsum(d)])
    s = np.linspace(0.0, s_nodes[-1] if s_end is None else float(s_end), int(n_samples))
    idx = np.clip(np.searchsorted(s_nodes, s, side="right") - 1, 0, len(d) - 1)
    V = np.empty((s.size, P.shape[1]))
    for i in np.unique(idx):
        sel = idx == i
        tau = (s[sel] - s_nodes[i]) / d[i]
        V[sel] = hermite_eval(P[i], P[i + 1], T[i] * d[i], T[i + 1] * d[i], tau)
    return s, V


def hermite_turning_points(points, tangents, component=-1):
    """Cumulative chord lengths where ``d U[component] / d tau`` of the Hermite
    interpolant vanishes (folds for ``component = -1``), one per sign change of
    the tangents' component between consecutive points."""
    P = np.asarray(points, dtype=float)
    T = np.asarray(tangents, dtype=float)
    d = np.linalg.norm(np.diff(P, axis=0), axis=1)
    s_nodes = np.concatenate([[0.0], np.cumsum(d)])
    out = []
    for i in np.flatnonzero(T[:-1, component] * T[1:, component] < 0):
        p0, p1 = P[i, component], P[i + 1, component]
        m0, m1 = T[i, component] * d[i], T[i + 1, component] * d[i]
        # derivative of the cubic Hermite: a tau^2 + b tau + c
        a = 6 * p0 + 3 * m0 - 6 * p1 + 3 * m1
        b = -6 * p0 - 4 * m0 + 6 * p1 - 2 * m1
        cc = m0
        roots = np.roots([a, b, cc]) if a != 0 else np.array([-cc / b])
        roots = roots[np.isreal(roots)].real
        roots = roots[(roots >= 0) & (roots <= 1)]
        if roots.size:
            out.append(float(s_nodes[i] + roots[0] * d[i]))
    return out


def null_tangents(problem, points):
    """Unit null vectors of ``dR/dU`` at ``points``, oriented along the chords
    (for interpolating a branch given by points only)."""
    P = np.asarray(points, dtype=float)
    n = problem.n
    T = np.empty_like(P)
    for i, U in enumerate(P):
        _, _, vt = np.linalg.svd(problem.jacobian(U[:n], U[n]))
        t = vt[-1]
        chord = P[i + 1] - P[i] if i + 1 < len(P) else P[i] - P[i - 1]
        T[i] = t if t @ chord >= 0 else -t
    return T

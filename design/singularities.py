r"""Singularities of an actuation choice, located on the branches of a diagram.

With the joints split into actuated ``a`` and passive ``p`` and the output
``X`` (for the 3-US the centroid ``G``), the closed-loop equations
``R(u, X) = 0`` of a mechanism give, to first order,

.. math::

    R_p\, dp + R_a\, da + R_X\, dX = 0 .

* A **parallel** (type II) singularity is where ``[R_p R_X]`` (square,
  ``n x n``) loses rank: with the actuators locked (``da = 0``) the output can
  still move.
* A **serial** (type I) singularity is where ``[R_p R_a]`` loses rank: the
  inverse kinematics degenerates. ``[R_p R_a]`` is ``R_u`` with its columns
  permuted, so its zeros do not depend on the actuation choice: along a path
  they are the folds (workspace limits) and bifurcation points of the diagram.

The Jacobians ``R_u``, ``R_X`` of the mechanism's constraints and ``dX/dlam``
of the path come from the engine's automatic differentiation (the
constraints and the path are traced into tapes, :func:`continuation.trace`);
nobody writes them and nothing is differenced. Along a branch the signed
determinants are scalar functions of the arc-length ``s``: they are sampled on
each Taylor segment, their sign changes bracketed and located by Brent's
method on the segment polynomials, then refined on the exact solution curve
(Newton on ``R(U) = 0``, ``t . (U - U_ref) = sigma`` for each trial
``sigma``), so that the located ``lam`` is exact to ~1e-12; a sign change
of the polynomials that the exact curve does not confirm (the bracket widened
up to 9 times) is an artifact of the series error and is dropped. Signs are
trusted only where the normalised determinant ``|det| / prod ||columns||``
exceeds 1e-12. Zeros at a branch end (a bifurcation point where branches
stop) are recognised from the normalised determinant there (<= 1e-8); a
branch on which it stays below 1e-6 everywhere is singular as a whole
(architectural, e.g. a self-motion) and reported once. The first ``delta``
of a branch leaving a bifurcation point (the Hermite bridge of
:func:`continuation.explore`, not a solution) is skipped.

The path-restricted view of the seed paper (Section 4.2): along a path, an
actuated joint with a vertical tangent, ``dtheta_a/ds = 0`` while
``dlam/ds != 0``, is a parallel singularity of the path direction;
:func:`actuated_turning_points` locates them with
:meth:`continuation.Branch.turning_points` inside branches and from the end
tangents at branch ends.

Notes
-----
A zero of a determinant that does not change sign inside a branch (a double
zero, non-generic) is not located; two sign changes closer than the sample
spacing (12 points per Taylor segment) are missed. At the 3-US planar
configuration (z = 0 on the vertical path) every branch ends at a multiple
bifurcation point where ``[R_p R_X]`` has corank 3 for every actuation
choice: it is found as a branch-end zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy.optimize import brentq

from ..continuation import Diagram, trace
from ..continuation import _kernels as K
from ..errors import InputError, InputTypeError, NumericalError
from .actuation import Actuation, actuation_choices

__all__ = ["SingularPoint", "ConstraintJacobians", "find_singularities",
           "actuated_turning_points", "one_sided_slopes", "amplification",
           "amplification_exponent"]

_NODES = 12          # samples per Taylor segment (Chebyshev-Lobatto)
_END_RATIO = 1e-8    # normalised determinant under which a branch end is singular
_RANK_RTOL = 1e-7    # relative singular value under which a direction is in the kernel
_NOISE = 1e-12       # normalised determinant under which its computed sign is not trusted
_WHOLE_RATIO = 1e-6  # ... under which at every sample a branch is singular as a whole


@dataclass(frozen=True)
class SingularPoint:
    """A located singularity of an actuation choice.

    Attributes
    ----------
    kind : str
        ``"parallel singularity"`` (``[R_p R_X]`` singular), ``"serial
        singularity"`` (``[R_p R_a]`` singular) or ``"turning point"`` (an
        actuated joint stationary along the path: the path-restricted view of a
        parallel singularity).
    actuation : str
        The driven joints, comma-separated (``""`` for a serial singularity,
        which does not depend on the choice).
    branches : tuple of int
        Diagram branches on which it was found (several for a point where
        branches end).
    s : float
        Arc-length on the first of them.
    U : ndarray, shape (n + 1,)
        The point ``(u, lam)``.
    corank : int
        Rank deficiency of the singular matrix at ``U`` (``0`` for a turning
        point that is not a rank loss at the end point's accuracy).
    detected_by : str
        ``"sign change"``, ``"branch end"``, ``"whole branch"`` (singular at
        every sample of the branch: an architectural singularity; ``U`` is a
        point in its middle), ``"turning point (series): t11 stationary"``, ...
    joints : tuple of str
        For a turning point, the stationary actuated joint(s).
    info : dict
        ``ratio`` (the normalised determinant ``|det| / prod ||columns||`` at
        the point), ``refined`` (located on the exact curve), ...
    """

    kind: str
    actuation: str
    branches: tuple
    s: float
    U: np.ndarray
    corank: int
    detected_by: str
    joints: tuple = ()
    info: dict = field(default_factory=dict)

    @property
    def lam(self) -> float:
        return float(self.U[-1])

    @property
    def branch(self) -> int:
        return int(self.branches[0])


class ConstraintJacobians:
    """``R_u``, ``R_X`` and ``dX/dlam`` of a mechanism on a path, by automatic differentiation.

    Parameters
    ----------
    mechanism : models.Mechanism
    path : models.Path

    Notes
    -----
    ``mechanism.constraints(u, X)`` is traced as a function of the ``n + m``
    inputs ``(u, X)`` and ``path.point(lam)`` as a function of ``lam``; their
    Jacobians are evaluated by the compiled tape kernels.
    """

    def __init__(self, mechanism, path):
        names = getattr(mechanism, "joint_names", None)
        if not names or not callable(getattr(mechanism, "constraints", None)):
            raise InputTypeError(f"`mechanism` must be a models.Mechanism, got "
                                 f"{type(mechanism).__name__}")
        if not callable(getattr(path, "point", None)):
            raise InputTypeError(f"`path` must be a models.Path, got {type(path).__name__}")
        self.mechanism = mechanism
        self.path = path
        self.n = n = len(names)
        self.m = m = len(mechanism.output_names)
        self.names = tuple(names) + (path.lam_name,)
        self.constraints_tape = trace(None, n + m,
                                      call=lambda x: list(mechanism.constraints(x[:n], x[n:])))
        self.path_tape = trace(None, 1, call=lambda x: list(path.point(x[0])))
        if self.constraints_tape.n_out != n:
            raise InputError(f"{type(mechanism).__name__}.constraints must return n = {n} "
                             f"values, got {self.constraints_tape.n_out}")
        if self.path_tape.n_out != m:
            raise InputError(f"path {path.label!r} prescribes {self.path_tape.n_out} "
                             f"coordinates; {type(mechanism).__name__} has m = {m} outputs "
                             f"{tuple(mechanism.output_names)}")

    def output(self, lam) -> np.ndarray:
        """``X(lam)``, shape (m,)."""
        return self.path_tape.values(np.array([float(lam)]))

    def jacobians(self, U):
        """``(R_u (n, n), R_X (n, m), dX/dlam (m,))`` at ``U = (u, lam)``."""
        U = np.asarray(U, dtype=float)
        X, dX = self.path_tape.jacobian(np.array([U[-1]]))
        _, J = self.constraints_tape.jacobian(np.concatenate([U[:-1], X]))
        return J[:, : self.n], J[:, self.n:], dX[:, 0]

    def stacked(self, U) -> np.ndarray:
        """``[R_u R_X]`` at many points: ``U`` (k, n+1) -> (k, n, n + m).

        The inputs are checked once for the whole array and the compiled tape
        kernel is called from one compiled loop over the rows, with work arrays
        reused from row to row (the same values as :meth:`jacobians`, without
        its per-call checks, allocations and dispatch)."""

        U = np.atleast_2d(np.asarray(U, dtype=float))
        k = U.shape[0]
        n, m = self.n, self.m
        out = np.empty((k, n, n + m))
        if not np.all(np.isfinite(U)):
            raise InputError("`U` must be finite")
        pt, ct = self.path_tape, self.constraints_tape
        pargs, cargs = pt.args(), ct.args()
        Tp, Gp = np.zeros((pt.n_nodes, 2)), np.empty((pt.n_nodes, 1))
        rp, Jp = np.empty(m), np.empty((m, 1))
        Tc, Gc = np.zeros((ct.n_nodes, 2)), np.empty((ct.n_nodes, n + m))
        rc = np.empty(n)
        x = np.empty(n + m)
        lam = np.empty(1)
        # one compiled loop over the rows (the same kernel calls, in the same order)
        _, which, f = _stacked_rows(U, n, m, Tp, Gp, *pargs, pt.out, rp, Jp,
                                    Tc, Gc, *cargs, ct.out, rc, x, lam, out)
        if f >= 0:
            raise (pt if which == 0 else ct).domain_error(f)
        return out

    def columns(self, act: Actuation, kind: str) -> list:
        """Column indices of ``[R_u R_X]`` forming ``[R_p R_X]`` (``"parallel"``)
        or ``[R_p R_a]`` (``"serial"``)."""
        p = list(act.passive)
        if kind == "parallel":
            return p + list(range(self.n, self.n + self.m))
        if kind == "serial":
            return p + list(act.actuated)
        raise InputError(f"`kind` must be 'parallel' or 'serial', got {kind!r}")

    def determinant(self, U, act: Actuation, kind: str):
        """Signed determinant and normalised determinant ``|det| / prod ||col||``
        of ``[R_p R_X]`` or ``[R_p R_a]`` at the point(s) ``U``."""
        M = self.stacked(U)[:, :, self.columns(act, kind)]
        return _det_ratio(M)

    def corank(self, U, act: Actuation, kind: str) -> int:
        """Rank deficiency of ``[R_p R_X]`` / ``[R_p R_a]`` at ``U`` (relative
        singular values under 1e-7)."""
        return _corank(self.stacked(U)[0][:, self.columns(act, kind)])


def _corank(M) -> int:
    """Rank deficiency of a square matrix (relative singular values under 1e-7)."""
    sv = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(sv <= _RANK_RTOL * max(sv[0], 1e-300)))


@njit(cache=True)
def _stacked_rows(U, n, m, Tp, Gp, pops, pia, pib, pic, ppc, pout, rp, Jp,
                  Tc, Gc, cops, cia, cib, cic, cpc, cout, rc, x, lam, out):
    """Rows of :meth:`ConstraintJacobians.stacked` in one compiled loop: the path
    Jacobian at ``lam``, then the constraints' at ``(u, X)``; returns ``(row,
    tape (0 path, 1 constraints), node)`` of a kernel failure, ``node = -1`` if none."""
    for i in range(U.shape[0]):
        lam[0] = U[i, U.shape[1] - 1]
        f = K.eval_jacobian(Tp, Gp, pops, pia, pib, pic, ppc, np.int64(1), pout, lam, rp, Jp)
        if f >= 0:
            return i, 0, f
        for j in range(n):
            x[j] = U[i, j]
        for j in range(m):
            x[n + j] = rp[j]
        f = K.eval_jacobian(Tc, Gc, cops, cia, cib, cic, cpc, np.int64(n + m), cout, x, rc,
                            out[i])
        if f >= 0:
            return i, 1, f
    return -1, -1, np.int64(-1)


def _det_ratio(M):
    det = np.linalg.det(M)
    norms = np.prod(np.linalg.norm(M, axis=-2), axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(norms > 0, np.abs(det) / norms, 0.0)
    return det, ratio


def _check_diagram(diagram, jac: ConstraintJacobians):
    if not isinstance(diagram, Diagram):
        raise InputTypeError(f"`diagram` must be a continuation.Diagram, got "
                             f"{type(diagram).__name__}")
    if tuple(diagram.names) != jac.names:
        raise InputError(f"the diagram's unknowns {tuple(diagram.names)} are not those of "
                         f"the mechanism on the path {jac.names}")


def _connector_length(diagram, b) -> float:
    """Arc-length of the bridge at the start of a branch leaving a bifurcation point.

    :func:`continuation.explore` starts such a branch at a distance ``delta``
    from the point and bridges the gap with a cubic Hermite segment, which is
    not a solution of ``R = 0``; nothing is located on it.
    """
    if b.start is None or not b.branch.segments:
        return 0.0
    if "bifurcation" not in diagram.points[b.start].kind:
        return 0.0
    return float(b.branch.segments[0].a_max)


def _nodes(a_max, k=_NODES):
    x = 0.5 * (1.0 - np.cos(np.pi * np.arange(k) / (k - 1)))
    return a_max * x


def _branch_samples(b):
    """Arc-lengths sampling every segment of a diagram branch (ends included)."""
    s = [seg.s0 + _nodes(seg.a_max) for seg in b.branch.segments]
    s = np.unique(np.concatenate(s)) if s else np.empty(0)
    return s[(s >= 0.0) & (s <= b.branch.length)]


def _derivative(b, s):
    """``dU/ds`` (base unknowns) of a diagram branch at arc-lengths ``s`` (k,),
    from the derivatives of the segment polynomials."""
    br = b.branch
    s0 = np.array([seg.s0 for seg in br.segments])
    idx = np.clip(np.searchsorted(s0, s, side="right") - 1, 0, len(br.segments) - 1)
    d = np.empty((s.size, len(br.names)))
    for i in np.unique(idx):
        sel = idx == i
        seg = br.segments[i]
        d[sel] = seg.derivative(s[sel] - seg.s0)
    return d if b.columns is None else d[:, b.columns]


def _changes_sign(b, s, j, frac=0.02, floor=1e-7):
    """Whether ``dU_j/ds`` changes sign across ``s`` above the series noise: at
    ``s -+ h`` (``h`` = ``frac`` of the local segment) both values exceed
    ``floor`` and have opposite signs. Rejects the spurious roots of a
    derivative that is merely tiny (e.g. ``t1 ~ z^3`` near the 3-US planar
    configuration, where ``dt1/ds`` is at the level of the truncation error)."""
    segs = b.branch.segments
    s0 = np.array([seg.s0 for seg in segs])
    i = int(np.clip(np.searchsorted(s0, s, side="right") - 1, 0, len(segs) - 1))
    h = frac * segs[i].a_max
    lo, hi = max(s - h, 0.0), min(s + h, b.branch.length)
    d = _derivative(b, np.array([lo, hi]))[:, j]
    return bool(d[0] * d[1] < 0 and min(abs(d[0]), abs(d[1])) >= floor)


def _end_tangent(b, end):
    """Unit tangent ``dU/ds`` of a diagram branch at its start (``0``) or end (``1``),
    from the derivative of the first / last segment polynomial (base unknowns)."""
    segs = b.branch.segments
    seg = segs[0] if end == 0 else segs[-1]
    d = seg.derivative(0.0 if end == 0 else seg.a_max)
    if b.columns is not None:
        d = d[b.columns]
    return d / np.linalg.norm(d)


class _Curve:
    """Exact points of the solution curve near a branch point (bordered Newton)."""

    def __init__(self, problem, b, s_ref):
        self.problem = problem
        self.b = b
        self.s_ref = s_ref
        self.U_ref = b.branch(s_ref)
        self.t = b.branch.tangent(s_ref)

    def sigma(self, U):
        """Coordinate of a point ``U`` along the tangent (``t . (U - U_ref)``)."""
        return float(self.t @ (U - self.U_ref))

    def point(self, sigma):
        t = self.t
        U = self.U_ref + sigma * t  # linear predictor, corrected by bordered Newton
        for _ in range(30):
            r, J = self.problem.jacobian_U(U)
            F = np.append(r, t @ (U - self.U_ref) - sigma)
            if np.max(np.abs(F)) <= 1e-15 * (1.0 + np.max(np.abs(U))):
                return U
            dU = np.linalg.solve(np.vstack([J, t]), -F)
            U += dU
            if np.max(np.abs(dU)) <= 4e-16 * (1.0 + np.max(np.abs(U))):
                return U
        if np.max(np.abs(self.problem.residual_U(U))) > 1e-10:
            raise NumericalError(f"could not refine a point at s = {self.s_ref:g}")
        return U


def _locate_sign_changes(b, problem, det_fn, s, U_s, g, ok):
    """Zeros of ``det_fn(U)`` (signed) by sign changes along a diagram branch.

    ``s``, ``U_s``: the samples and their states; ``g``: the determinant there;
    ``ok``: where its sign is trusted (normalised determinant above the
    round-off floor ``_NOISE``: near a degenerate zero, as at a bifurcation
    point where branches end, the computed sign is noise).

    Returns a list of ``(s, U, refined)``."""
    if s.size < 2:
        return []
    out = []
    for i in range(s.size - 1):
        if not (ok[i] and ok[i + 1]) or np.sign(g[i]) == np.sign(g[i + 1]):
            continue
        # first guess: linear interpolation of the determinant between the samples
        w = g[i] / (g[i] - g[i + 1])
        s_star = float(s[i] + w * (s[i + 1] - s[i]))
        refined = False
        U = None
        if problem is not None and b.kind == "regular":
            try:
                cur = _Curve(problem, b, s_star)
                memo: dict = {}  # sigma -> (U, det): brentq re-evaluates its bracket ends

                def at(x, cur=cur, memo=memo):
                    if x not in memo:
                        U_x = cur.point(x)
                        memo[x] = (U_x, float(det_fn(U_x[None])[0]))
                    return memo[x]

                fe = lambda x, at=at: at(x)[1]  # noqa: E731
                half = max(abs(cur.sigma(U_s[i])), abs(cur.sigma(U_s[i + 1])))
                L = b.branch.length
                artifact = True
                for k in (1.0, 3.0, 9.0):  # widen: the polynomial may be off the curve
                    lo = max(-k * half, -s_star)
                    hi = min(k * half, L - s_star)
                    try:
                        flo, fhi = fe(lo), fe(hi)
                    except (NumericalError, np.linalg.LinAlgError):
                        if k == 1.0:
                            raise  # nothing checked: keep the polynomial's root
                        break      # checked on [-half, half] already: no zero there
                    if np.sign(flo) != np.sign(fhi):
                        sig = brentq(fe, lo, hi, xtol=1e-16, rtol=1e-15, maxiter=200)
                        U = at(sig)[0].copy()
                        s_star = s_star + sig
                        refined = True
                        artifact = False
                        break
                if artifact:
                    # no sign change on the exact solution curve: the sign change
                    # came from the polynomial's error (coarse eps near a singular
                    # point), not from the mechanism
                    continue
            except (NumericalError, np.linalg.LinAlgError, ValueError):
                refined = False
        if U is None:  # no exact curve to refine on: the root of the polynomials
            f = lambda x: float(det_fn(b.states(np.array([x])))[0])  # noqa: E731
            s_star = brentq(f, s[i], s[i + 1], xtol=1e-15, rtol=1e-15, maxiter=200)
            U = b.states(s_star)
        out.append((float(s_star), np.asarray(U, float), refined))
    return out


def _group_ends(diagram, found, tol=1e-7):
    """Merge branch-end zeros lying at the same point (the branches through it)."""
    groups = []
    for bid, s, U in found:
        for g in groups:
            if np.max(np.abs(diagram.wrap(U - g[2]))) <= tol:
                g[0].append(bid)
                break
        else:
            groups.append([[bid], s, U])
    return groups


def find_singularities(diagram, mechanism, path, actuation="all", *, serial=True):
    """Parallel (per actuation choice) and serial singularities on every branch.

    Parameters
    ----------
    diagram : continuation.Diagram
        A diagram of ``mechanism.problem(path)`` (its unknowns must be the
        mechanism's joints and the path parameter).
    mechanism : models.Mechanism
    path : models.Path
    actuation : str or sequence
        Choices as in :func:`design.actuation.actuation_choices` (default all).
    serial : bool
        Also locate the serial singularities (zeros of ``det [R_p R_a]``,
        reported once with ``actuation = ""``: they do not depend on the choice).

    Returns
    -------
    list of SingularPoint
        Sorted by kind, actuation, branch and arc-length. Points where several
        branches end are reported once, with all those branches.
    """
    jac = ConstraintJacobians(mechanism, path)
    _check_diagram(diagram, jac)
    acts = actuation_choices(mechanism, actuation)
    problem = diagram.problem if diagram.problem is not None else mechanism.problem(path)
    jobs = [("parallel singularity", a, "parallel") for a in acts]
    if serial:
        jobs.append(("serial singularity", acts[0], "serial"))

    # per branch, once for every job: the samples, their states and [R_u R_X] there
    data = []
    for b in diagram.branches:
        if not b.branch.segments:
            continue
        s_min = _connector_length(diagram, b)
        s_all = _branch_samples(b)
        s_all = s_all[s_all >= s_min]
        U_all = b.states(s_all)
        L = b.branch.length
        U_end = np.stack([b.states(0.0), b.states(L)])
        data.append((b, s_min, s_all, U_all, jac.stacked(U_all), U_end, jac.stacked(U_end)))

    out = []
    for kind, act, which in jobs:
        cols = jac.columns(act, which)

        def det_fn(U):
            return np.linalg.det(jac.stacked(np.atleast_2d(U))[:, :, cols])

        def corank_ratio(U):
            # one [R_u R_X] at U for both (what jac.corank and the ratio read)
            M = jac.stacked(np.atleast_2d(U))[:, :, cols]
            return _corank(M[0]), float(_det_ratio(M)[1][0])

        label = act.label if which == "parallel" else ""
        ends = []
        for b, s_min, s_all, U_all, M_all, U_end, M_end in data:
            det_all, ratio_all = _det_ratio(M_all[:, :, cols])
            if s_all.size and np.max(ratio_all) <= _WHOLE_RATIO:
                # singular along the whole branch (architectural, e.g. a self-motion)
                k = s_all.size // 2
                out.append(SingularPoint(kind, label, (b.id,), float(s_all[k]), U_all[k],
                                         _corank(M_all[k][:, cols]), "whole branch",
                                         info={"ratio": float(np.max(ratio_all)),
                                               "refined": False}))
                continue
            for s, U, refined in _locate_sign_changes(b, problem, det_fn, s_all, U_all,
                                                      det_all, ratio_all >= _NOISE):
                cor, rat = corank_ratio(U)
                out.append(SingularPoint(kind, label, (b.id,), s, U, cor, "sign change",
                                         info={"ratio": rat, "refined": refined}))
            ratio_end = _det_ratio(M_end[:, :, cols])[1]
            for e in (0, 1):
                if ratio_end[e] <= _END_RATIO:
                    ends.append((b.id, 0.0 if e == 0 else b.branch.length, U_end[e]))
        for bids, s, U in _group_ends(diagram, ends):
            P = diagram.find_point(U, 1e-7)
            if P is not None:
                U = P.U.copy()
            cor, rat = corank_ratio(U)
            out.append(SingularPoint(kind, label, tuple(bids), s, U, cor, "branch end",
                                     info={"ratio": rat, "refined": P is not None,
                                           "point": None if P is None else P.id}))
    order = {"serial singularity": 0, "parallel singularity": 1}
    return sorted(out, key=lambda p: (order[p.kind], p.actuation, p.branches[0], p.s))


def actuated_turning_points(diagram, mechanism, actuation="all", *, tol: float = 1e-8):
    """Turning points of actuated joints along the path (``dtheta_a/ds = 0``, ``dlam/ds != 0``).

    Inside branches they are located by
    :meth:`continuation.Branch.turning_points` (refined on re-expanded
    series); at branch ends (bifurcation points, where branches stop) from the
    end tangent of the segment polynomial: ``|dtheta_a/ds| <= tol`` with
    ``|dlam/ds| > sqrt(tol)``.

    Parameters
    ----------
    diagram : continuation.Diagram
    mechanism : models.Mechanism
    actuation : str or sequence
        As in :func:`design.actuation.actuation_choices`.
    tol : float
        Threshold on the unit tangent's actuated component at branch ends.

    Returns
    -------
    list of SingularPoint
        ``kind = "turning point"``, one per (actuation, point), with the
        stationary actuated ``joints``; ``info["all_actuated"]`` is true where
        every actuated joint is stationary, i.e. where the path direction is a
        parallel-singular motion (``[R_p R_X] (dp, dX) = 0`` with ``dX != 0``);
        points where several branches end are reported once with their branches.
    """
    acts = actuation_choices(mechanism, actuation)
    names = tuple(mechanism.joint_names)
    if tuple(diagram.names[:-1]) != names:
        raise InputError(f"the diagram's unknowns {tuple(diagram.names)} are not the joints "
                         f"of {type(mechanism).__name__} {names}")
    # per joint: (branch id, s, U, how) with "how" = "series" (interior) or "branch end"
    per_joint: dict[int, list] = {}
    for j in sorted({j for a in acts for j in a.actuated}):
        found = []
        for b in diagram.branches:
            if not b.branch.segments or b.kind != "regular":
                continue
            s_min = _connector_length(diagram, b)
            for p in b.branch.turning_points(j):
                if p.s > s_min and p.info.get("converged", True) and \
                        abs(p.tangent[-1]) > math.sqrt(tol) and _changes_sign(b, p.s, j):
                    found.append((b.id, float(p.s), p.U, "series"))
            for end in (0, 1):
                t = _end_tangent(b, end)
                if abs(t[j]) <= tol and abs(t[-1]) > math.sqrt(tol):
                    s = 0.0 if end == 0 else b.branch.length
                    found.append((b.id, s, b.states(s), "branch end"))
        per_joint[j] = found
    out = []
    for a in acts:
        # the actuated joints stationary at one point of one branch
        merged: list = []  # [bid, s, U, how, joints]
        for j in a.actuated:
            for bid, s, U, how in per_joint[j]:
                for g in merged:
                    if g[0] == bid and g[3] == how and \
                            np.max(np.abs(diagram.wrap(U - g[2]))) <= 1e-7:
                        g[4].add(names[j])
                        break
                else:
                    merged.append([bid, s, np.asarray(U, float), how, {names[j]}])
        # one row per point and set of joints: branch ends at a diagram point together
        rows: list = []  # [bids, s, U, how, joints]
        for bid, s, U, how, joints in merged:
            joints = tuple(nm for nm in a.joints if nm in joints)
            if how == "branch end":
                P = diagram.find_point(U, 1e-7)
                if P is not None:
                    U = P.U.copy()
                for r in rows:
                    if r[3] == how and r[4] == joints and \
                            np.max(np.abs(diagram.wrap(U - r[2]))) <= 1e-7:
                        r[0].append(bid)
                        break
                else:
                    rows.append([[bid], s, U, how, joints])
            else:
                rows.append([[bid], s, U, how, joints])
        for bids, s, U, how, joints in rows:
            what = "turning point (series)" if how == "series" else "branch end tangent"
            out.append(SingularPoint(
                "turning point", a.label, tuple(bids), float(s), U, 0,
                f"{what}: {','.join(joints)} stationary", joints=joints,
                info={"all_actuated": len(joints) == len(a.joints)}))
    return sorted(out, key=lambda p: (p.actuation, p.branches[0], p.s))


def one_sided_slopes(diagram, U, *, tol: float = 1e-7):
    """``dtheta_j/dlam`` of every joint on every branch leaving the point ``U``.

    The slopes are read from the derivative of the segment polynomial at the
    branch end that lies on ``U`` (``dtheta/dlam = (dtheta/ds) / (dlam/ds)``),
    or on both sides of an interior point of a branch. A fold (``dlam/ds = 0``)
    gives ``inf`` (signed by ``dtheta/ds``).

    Parameters
    ----------
    diagram : continuation.Diagram
    U : array_like, shape (n + 1,)
    tol : float
        Max-norm distance (modulo periods) for a branch end or sample to be at ``U``.

    Returns
    -------
    list of dict
        Keys ``branch``, ``side`` (``"+"`` if ``lam`` increases when leaving
        ``U`` along the branch, ``"-"`` if it decreases, ``"0"`` at a fold),
        ``dlam_ds`` (leaving), and ``slopes``: ``{joint name: dtheta/dlam}``.
    """
    U = np.asarray(U, dtype=float)
    names = diagram.names
    rows = []

    def row(bid, t_leave):
        dl = float(t_leave[-1])
        if abs(dl) <= 1e-14:
            side = "0"
            sl = {nm: (math.copysign(math.inf, t_leave[k]) if t_leave[k] != 0 else math.nan)
                  for k, nm in enumerate(names[:-1])}
        else:
            side = "+" if dl > 0 else "-"
            sl = {nm: float(t_leave[k] / dl) for k, nm in enumerate(names[:-1])}
        rows.append({"branch": bid, "side": side, "dlam_ds": dl, "slopes": sl})

    for b in diagram.branches:
        if not b.branch.segments:
            continue
        L = b.branch.length
        at_start = np.max(np.abs(diagram.wrap(b.states(0.0) - U))) <= tol
        at_end = np.max(np.abs(diagram.wrap(b.states(L) - U))) <= tol
        if at_start:
            row(b.id, _end_tangent(b, 0))
        if at_end:
            row(b.id, -_end_tangent(b, 1))
        if not (at_start or at_end) and b.kind == "regular":
            for p in b.branch.special_points:
                if np.max(np.abs(diagram.wrap(p.U - U))) <= tol:
                    t = p.tangent / np.linalg.norm(p.tangent)
                    row(b.id, t)
                    row(b.id, -t)
                    break
    return rows


def amplification(diagram, branch: int, s, joint: str):
    """Local amplification ``|dlam/dtheta|`` of a joint along a branch.

    Parameters
    ----------
    diagram : continuation.Diagram
    branch : int
        Diagram branch id.
    s : float or array_like
        Arc-length(s) on it.
    joint : str
        Joint name.

    Returns
    -------
    float or ndarray
        ``|dlam/ds| / |dtheta/ds|`` from the segment polynomial's derivative
        (``inf`` where the joint is stationary).
    """
    if joint not in diagram.names[:-1]:
        raise InputError(f"unknown joint {joint!r}: the joints are "
                         f"{', '.join(diagram.names[:-1])}")
    if isinstance(branch, bool) or not isinstance(branch, (int, np.integer)) or \
            not 0 <= branch < len(diagram.branches):
        raise InputError(f"`branch` must be a branch id in [0, {len(diagram.branches) - 1}], "
                         f"got {branch!r}")
    b = diagram.branches[branch]
    j = diagram.names.index(joint)
    s_arr = np.atleast_1d(np.asarray(s, dtype=float))
    L = b.branch.length
    if np.any(~np.isfinite(s_arr)) or np.any(s_arr < 0) or np.any(s_arr > L):
        raise InputError(f"`s` must lie in [0, {L:.6g}] on branch {branch}, got {s}")
    d = _derivative(b, s_arr)
    with np.errstate(divide="ignore"):
        out = np.abs(d[:, -1]) / np.abs(d[:, j])
    return out[0] if np.ndim(s) == 0 else out


def amplification_exponent(diagram, branch: int, end: int, joint: str, *,
                           s_range=None, n: int = 12):
    """Power law of the amplification near a branch end: ``|dlam/dtheta| ~ C |lam - lam*|^p``.

    ``p`` and ``C`` are fitted (least squares in log-log) on ``n`` points at
    geometrically spaced arc-lengths from the end, read from the segment
    polynomials.

    Parameters
    ----------
    diagram : continuation.Diagram
    branch : int
    end : {0, 1}
        The branch start (0) or end (1), where ``lam* = lam(end)``.
    joint : str
    s_range : (float, float), optional
        Distances in arc-length from the end (default: from ``20 delta``
        (``delta`` the diagram's branch-switching distance) or ``1e-3`` of the
        branch length, to ``5 %`` of it).
    n : int
        Number of fitted points (>= 3).

    Returns
    -------
    dict
        ``exponent`` ``p``, ``coefficient`` ``C``, ``residual`` (max
        deviation of the log fit), ``dlam`` and ``amplification`` (the fitted
        samples).
    """
    return _amplification_exponents(diagram, branch, end, [joint], s_range=s_range, n=n)[joint]


def _amplification_exponents(diagram, branch, end, joints, *, s_range=None, n=12):
    """:func:`amplification_exponent` for several joints of one branch end: the fitted
    arc-lengths, ``lam`` and the polynomial derivatives there are computed once.

    Returns ``{joint: dict}``, or the exception (``NumericalError``) raised for
    a joint whose amplification cannot be fitted, in place of its dict, when
    there are several joints (with one joint it is raised)."""
    if end not in (0, 1):
        raise InputError(f"`end` must be 0 (start) or 1 (end), got {end!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 3:
        raise InputError(f"`n` must be an integer >= 3, got {n!r}")
    b = diagram.branches[branch]
    L = b.branch.length
    if s_range is None:
        delta = float(diagram.meta.get("delta", 1e-3) or 1e-3)
        s_range = (max(20.0 * delta, 1e-3 * L), 0.05 * L)
    lo, hi = (float(x) for x in s_range)
    if not 0 < lo < hi <= L:
        raise InputError(f"`s_range` must satisfy 0 < lo < hi <= {L:.6g}, got {s_range}")
    ds = np.geomspace(lo, hi, int(n))
    s = ds if end == 0 else L - ds
    lam_star = float(b.states(0.0 if end == 0 else L)[-1])
    dlam = np.abs(b.states(s)[:, -1] - lam_star)
    for joint in joints:
        if joint not in diagram.names[:-1]:
            raise InputError(f"unknown joint {joint!r}: the joints are "
                             f"{', '.join(diagram.names[:-1])}")
    d = _derivative(b, s)  # what :func:`amplification` reads, once for all the joints
    out = {}
    for joint in joints:
        with np.errstate(divide="ignore"):
            A = np.abs(d[:, -1]) / np.abs(d[:, diagram.names.index(joint)])
        ok = np.isfinite(A) & (A > 0) & (dlam > 0)
        if ok.sum() < 3:
            err = NumericalError(f"the amplification of {joint} near the end of branch "
                                 f"{branch} cannot be fitted (stationary or constant lam)")
            if len(joints) == 1:
                raise err
            out[joint] = err
            continue
        x, y = np.log(dlam[ok]), np.log(A[ok])
        p, c = np.polyfit(x, y, 1)
        res = float(np.max(np.abs(y - (p * x + c))))
        out[joint] = {"exponent": float(p), "coefficient": float(np.exp(c)), "residual": res,
                      "dlam": dlam, "amplification": A}
    return out

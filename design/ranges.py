"""Joint ranges of motion over one gyration of a periodic path, and the factor between them.

On a periodic path (``lam`` with a period ``P``: the 3-US's circle, ``phi``),
the diagram's branches are pieces of closed curves cut at the crossings of
singular curves and at the start point. A *gyration* is one closed curve
followed once round the path: the pieces chained end to start where they join
smoothly (the same tangent, up to orientation, modulo the periods), until
``lam`` has advanced by ``P`` (to the state tolerance). Its range of motion per joint is
``max - min`` of the joint along it (the joints unwrapped across the pieces, so
a joint that turns fully has range ``2 pi``), from the segment polynomials (the
extrema located where ``dU_j/ds`` changes sign).

Section 4.3 of the seed paper compares two situations for one gyration of the
platform on the circle ``(rho, z) = (L2, L1)`` of the 3-US: the self-motion
(the first joints constant, ``t1i = pi/2``, the second ones linear) and the
sinusoidal curve (no joint constant: ``t1i`` sinusoidal, ``t2i`` linear).
:func:`range_factor` picks these two among the gyrations: the one with the
most constant joints (the self-motion) and the one with none; the factor is the
ratio of their total ranges (sum over the joints), reported with the per-joint
breakdown (:class:`RangeFactor`). For the 3-US (``ThreeUS.gyration``): the
self-motion has ``t1i`` constant and ``t2i`` ranging over ``2 pi``, total
``6 pi``; the sinusoidal curve has ``t1i = pi/2 + 2 arctan((L2/L1) sin th_i)``,
range ``4 arctan(L2/L1)`` (``pi`` at ``alpha = pi/2``), and ``t2i`` over
``2 pi``, total ``3 (2 pi + 4 arctan(L2/L1))`` (``9 pi``): the factor is
``1 + (2/pi) arctan(L2/L1)``, ``1.5`` at ``alpha = pi/2``.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field

import numpy as np

from ..continuation import Diagram
from ..errors import InputError, InputTypeError
from .singularities import _derivative

__all__ = ["gyrations", "range_factor", "RangeFactor"]


_CACHES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def diagram_cache(diagram) -> dict:
    """A dict of derived quantities of ``diagram`` shared by the design functions (branch
    ends, joint extrema), dropped with the diagram and renewed when its branches change."""
    key = tuple((b.id, len(b.branch.segments), float(b.branch.length))
                for b in diagram.branches)
    entry = _CACHES.get(diagram)
    if entry is None or entry[0] != key:
        entry = (key, {})
        _CACHES[diagram] = entry
    return entry[1]


def branch_ends(diagram):
    """``(ids, s, U, T)``: every end of every non-empty branch, its arc-length, its state
    and its unit tangent ``dU/ds`` (arrays, two rows per branch), cached."""
    cache = diagram_cache(diagram)
    if "ends" not in cache:
        ids, ss, Us, Ts = [], [], [], []
        for b in diagram.branches:
            if not b.branch.segments or not b.branch.length > 0:
                continue
            U, T = _ends(b)
            ids += [b.id, b.id]
            ss += [0.0, float(b.branch.length)]
            Us.append(U)
            Ts.append(T)
        n = len(diagram.names)
        cache["ends"] = (np.array(ids, dtype=int), np.array(ss),
                         np.vstack(Us) if Us else np.zeros((0, n)),
                         np.vstack(Ts) if Ts else np.zeros((0, n)))
    return cache["ends"]


def _ends(b):
    """States and unit tangents ``dU/ds`` at both ends of a diagram branch."""
    L = float(b.branch.length)
    U = b.states(np.array([0.0, L]))
    T = _derivative(b, np.array([0.0, L]))
    T = T / np.linalg.norm(T, axis=1, keepdims=True)
    return U, T


def minmax(diagram, b, s_lo, s_hi):
    """``(lo, hi)`` of every unknown on ``[s_lo, s_hi]`` of branch ``b`` of ``diagram``
    (see :func:`_minmax`), cached per diagram."""
    cache = diagram_cache(diagram).setdefault("minmax", {})
    key = (b.id, float(s_lo), float(s_hi))
    if key not in cache:
        cache[key] = _minmax(b, s_lo, s_hi)
    lo, hi = cache[key]
    return lo.copy(), hi.copy()


def _minmax(b, s_lo, s_hi, k=12):
    """``(lo, hi)`` of every unknown on ``[s_lo, s_hi]`` of a branch: samples at the
    Chebyshev nodes of each segment, the ends, and the extrema of each unknown (sign
    changes of ``dU_j/ds``, refined by Brent's method)."""
    from scipy.optimize import brentq

    nodes = [seg.s0 + seg.a_max * 0.5 * (1 - np.cos(np.pi * np.arange(k) / (k - 1)))
             for seg in b.branch.segments]
    S = np.concatenate([np.concatenate(nodes), [s_lo, s_hi]])
    S = np.unique(S[(S >= s_lo) & (S <= s_hi)])
    U = b.states(S)
    D = _derivative(b, S)
    lo, hi = U.min(axis=0), U.max(axis=0)
    for j in range(D.shape[1]):
        for i in np.flatnonzero(D[:-1, j] * D[1:, j] < 0):
            x = brentq(lambda t: float(_derivative(b, np.array([t]))[0, j]), S[i], S[i + 1],
                       xtol=1e-15)
            v = float(b.states(x)[j])
            lo[j], hi[j] = min(lo[j], v), max(hi[j], v)
    return lo, hi


def _chain(diagram, start_bid, ends, tol, cos_tol):
    """The pieces ``[(bid, reversed, s_lo, s_hi, offset)]`` of the gyration through branch
    ``start_bid`` followed towards increasing ``lam``, or ``None`` if it does not close
    after one period. ``ends`` is :func:`branch_ends`."""
    from scipy.optimize import brentq

    P = diagram.lam_period
    by_id = {b.id: b for b in diagram.branches}
    ids, _, EU, ET = ends
    row = {int(i): k for k, i in enumerate(ids[::2])}

    def end_of(bid):
        k = 2 * row[bid]
        return EU[k:k + 2], ET[k:k + 2]

    U0, T0 = end_of(start_bid)
    rev = T0[0, -1] < 0 if abs(T0[0, -1]) > 1e-12 else U0[1, -1] < U0[0, -1]
    pieces = []
    bid, offset, advance = start_bid, np.zeros(len(diagram.names)), 0.0
    for _ in range(len(ids) + 2):
        b = by_id[bid]
        U, T = end_of(bid)
        L = float(b.branch.length)
        a, e = (1, 0) if rev else (0, 1)  # index of the entry and exit ends
        d_lam = float(U[e, -1] - U[a, -1])
        if advance + d_lam >= P - tol:
            # the period ends on this piece (a closed curve returns to its start to the
            # accuracy of the branch, ``tol``): cut it where lam has advanced by P
            target = U[a, -1] + (P - advance)
            if abs(U[e, -1] - target) <= tol:
                s_cut = L if not rev else 0.0
            else:
                f = lambda s: float(b.states(s)[-1]) - target  # noqa: E731
                s_cut = brentq(f, 0.0, L, xtol=1e-14)
            pieces.append((bid, rev, *(sorted((s_cut, L)) if rev else (0.0, s_cut)),
                           offset.copy()))
            return pieces
        pieces.append((bid, rev, 0.0, L, offset.copy()))
        advance += d_lam
        if d_lam <= 0.0:
            return None  # lam does not advance monotonically along this curve
        exit_U = U[e] + offset
        exit_T = T[e] * (-1.0 if rev else 1.0)
        # the other branches' ends at the exit state (modulo the periods), leaving along
        # the exit tangent: a start leaving forwards, or an end followed backwards
        dU = diagram.wrap(EU - exit_U)
        sign = np.where(np.arange(len(ids)) % 2 == 0, 1.0, -1.0)
        ok = (np.max(np.abs(dU), axis=1) <= tol) & (ids != bid) & \
            ((ET * sign[:, None]) @ exit_T >= 1.0 - cos_tol)
        if not ok.any():
            return None
        k = int(np.flatnonzero(ok)[0])
        # the shift (whole periods) that puts the next piece's entry on exit_U
        bid, rev, offset = int(ids[k]), bool(k % 2), exit_U - EU[k] + dU[k]
        offset[-1] = 0.0  # lam is followed as traced, not shifted
    return None


def gyrations(diagram, tol: float = 1e-6, cos_tol: float = 1e-6, const_tol: float = 1e-5):
    """The gyrations of a diagram on a periodic path and their joint ranges, as a table.

    Parameters
    ----------
    diagram : continuation.Diagram
        On a path with a period in ``lam`` (``diagram.lam_period``).
    tol : float
        Max-norm distance (modulo the periods) under which a piece's end and the
        next piece's end are the same state.
    cos_tol : float
        Two unit tangents join smoothly when their dot product is >= ``1 - cos_tol``.
    const_tol : float
        A joint whose range over the gyration is <= ``const_tol`` is constant.

    Returns
    -------
    pandas.DataFrame
        One row per gyration: ``gyration`` (0, 1, ...), ``branches`` (the
        pieces, comma-separated branch ids in the order followed),
        ``constant`` (the constant joints, comma-separated), one column per joint
        (its range of motion) and ``total`` (their sum); sorted by ``total``.

    Raises
    ------
    InputTypeError
        If ``diagram`` is not a :class:`continuation.Diagram`.
    InputError
        If ``lam`` is not periodic.
    """
    import pandas as pd

    if not isinstance(diagram, Diagram):
        raise InputTypeError(f"`diagram` must be a continuation.Diagram, got "
                             f"{type(diagram).__name__}")
    P = diagram.lam_period
    if P is None:
        raise InputError(f"gyrations need a periodic path parameter; "
                         f"{diagram.names[-1]!r} has no period")
    names = list(diagram.names[:-1])
    ends = branch_ends(diagram)
    by_id = {b.id: b for b in diagram.branches}
    seen, rows = set(), []
    for bid in (int(i) for i in ends[0][::2]):
        pieces = _chain(diagram, bid, ends, tol, cos_tol)
        if pieces is None:
            continue
        key = frozenset(p[0] for p in pieces)
        if key in seen:
            continue
        seen.add(key)
        lo = np.full(len(names), np.inf)
        hi = np.full(len(names), -np.inf)
        for cid, _, s_lo, s_hi, offset in pieces:
            a, c = minmax(diagram, by_id[cid], s_lo, s_hi)
            lo = np.minimum(lo, (a + offset)[:-1])
            hi = np.maximum(hi, (c + offset)[:-1])
        rng = hi - lo
        r = {"branches": ",".join(str(int(p[0])) for p in pieces),
             "constant": ",".join(nm for nm, v in zip(names, rng) if v <= const_tol)}
        r.update({nm: float(v) for nm, v in zip(names, rng)})
        r["total"] = float(np.sum(rng))
        rows.append(r)
    rows.sort(key=lambda r: r["total"])
    for i, r in enumerate(rows):
        r["gyration"] = i
    return pd.DataFrame(rows, columns=["gyration", "branches", "constant", *names, "total"])


@dataclass(frozen=True)
class RangeFactor:
    """The two situations of Section 4.3 for one gyration, and the factor between them.

    Attributes
    ----------
    self_motion, other : dict
        Rows of :func:`gyrations`: the gyration with the most constant joints
        and the one with no constant joint.
    factor : float
        ``other["total"] / self_motion["total"]``.
    per_joint : dict
        ``{joint: (range in self_motion, range in other)}``.
    by_position : dict
        For mechanisms with ``actuation_groups`` (the 3-US's legs): the summed
        range of the ``k``-th joint of every group, ``{"joint k": (self_motion,
        other)}`` (``k = 1`` the first joints ``t1i``, ``k = 2`` the second ``t2i``).
    """

    self_motion: dict
    other: dict
    factor: float
    per_joint: dict = field(default_factory=dict)
    by_position: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"factor": self.factor, "self_motion": self.self_motion, "other": self.other,
                "per_joint": {k: list(v) for k, v in self.per_joint.items()},
                "by_position": {k: list(v) for k, v in self.by_position.items()}}

    def summary(self) -> str:
        """One line: both totals in multiples of pi, the factor, the per-position split."""
        def pi(x):
            return f"{x / math.pi:.6g} pi"
        parts = [f"self-motion (constant {self.self_motion['constant']}) total "
                 f"{pi(self.self_motion['total'])}, no constant joint total "
                 f"{pi(self.other['total'])}: factor {self.factor:.6g}"]
        for k, (a, b) in self.by_position.items():
            parts.append(f"{k} {pi(a)} vs {pi(b)}")
        return "; ".join(parts)


def range_factor(diagram, mechanism=None, table=None) -> RangeFactor | None:
    """The factor between the total joint ranges of the two situations of Section 4.3.

    Parameters
    ----------
    diagram : continuation.Diagram
        On a periodic path.
    mechanism : models.Mechanism, optional
        For the per-position split (its ``actuation_groups``).
    table : pandas.DataFrame, optional
        :func:`gyrations` of the diagram, if already computed.

    Returns
    -------
    RangeFactor or None
        ``None`` when the diagram has no gyration with constant joints or none
        without (nothing to compare).
    """
    g = gyrations(diagram) if table is None else table
    if not len(g):
        return None
    names = list(diagram.names[:-1])
    n_const = g["constant"].map(lambda s: len([x for x in s.split(",") if x]))
    if n_const.max() == 0 or n_const.min() > 0:
        return None
    rows = g.to_dict("records")
    sm = min((r for r, k in zip(rows, n_const) if k == n_const.max()), key=lambda r: r["total"])
    ot = max((r for r, k in zip(rows, n_const) if k == 0), key=lambda r: r["total"])
    per_joint = {nm: (float(sm[nm]), float(ot[nm])) for nm in names}
    by_pos = {}
    groups = getattr(mechanism, "actuation_groups", None) if mechanism is not None else None
    if groups:
        width = max(len(gr) for gr in groups)
        for k in range(width):
            js = [gr[k] for gr in groups if len(gr) > k]
            by_pos[f"joint {k + 1} ({','.join(js)})"] = (
                float(sum(sm[j] for j in js)), float(sum(ot[j] for j in js)))
    return RangeFactor(sm, ot, float(ot["total"] / sm["total"]), per_joint, by_pos)

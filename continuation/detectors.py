"""Bifurcation detectors of the ANM continuer.

Three detectors watch the steps of :class:`~continuation.anm.ANMContinuer` for
bifurcation points, each an object with the small interface :class:`Detector`
(``observe(StepContext) -> Detection | None``) that the step calls at three
phases (the determinant at the step start, the series before the step is taken,
the end of the last segment):

* :class:`SignChangeDetector`: sign change of the bordered determinant over a
  segment (or a branch end that is itself singular);
* :class:`DipDetector`: even crossings, where the determinant dips without a
  sign change (at a step start or inside a segment);
* :class:`SeriesDetector`: power-series analysis, the last coefficients of the
  series pointing at a singular point just ahead (stepped over on the cleaned
  series, or the branch cut there).

Each locates, classifies and records (in ``continuer.bifurcations``) the points
it confirms and, with ``bifurcations="stop"``, cuts the branch there. The
options select them (:func:`default_detectors`: none with ``bifurcations="off"``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Protocol

import numpy as np

from . import _kernels as K
from ._workspace import _Workspace
from ._pieces import bounded_end_pieces, settle_point
from .bifurcation import (analyze_point, clean_series, jacobian_scale, locate_bifurcation,
                           locate_dip, series_indicator)
from .branch import Segment, SpecialPoint
from .errors import InputError, TaylorDomainError

if TYPE_CHECKING:  # (the continuer imports this module)
    from .anm import ANMContinuer

log = logging.getLogger("flexkin.continuation")

#: The series detector looks at singular points the series points at within this many
#: step lengths ``a*`` ahead.
SERIES_LOOKAHEAD = 2.0
#: The cleaned series is used up to this many times the distance ``a_b`` of the singular
#: point it points at (the step over the point ends there).
SERIES_REACH = 1.5
#: Largest residual max-norm at the end of the cleaned series for it to describe the
#: branch past the point (else a false alarm, e.g. a complex singularity near a fold).
CLEAN_SERIES_RTOL = 1e-6
#: A minimum of the bordered determinant counts as an even crossing (a bifurcation
#: without a sign change) when its log-modulus, relative to the segment start, is below
#: this (a drop by nine orders of magnitude).
DIP_LOGDET_MAX = math.log(1e-9)
#: A located point is kept when its residual max-norm is at most this times ``tol``.
LOCATED_RESIDUAL_FACTOR = 1e3
#: Max-norm distance (modulo the periods) under which a point is one already recorded.
SAME_POINT_TOL = 1e-6
#: Fractions of the last segment at which its interior is probed for a determinant dip.
DIP_SAMPLES = np.array([0.25, 0.5, 0.75])
#: An interior dip: the smallest probed log-modulus is below both ends' by more than this
#: (about log 10: a tenth of the smaller end value).
INTERIOR_DIP_DROP = 2.3
#: Sparse engine: the estimated interior log-moduli (no factorisation) rule a dip out
#: only when they stay above the dip limit by at least this (half of
#: :data:`INTERIOR_DIP_DROP`); nearer than that the samples are factorised.
DIP_ESTIMATE_MARGIN = 1.15
#: How :class:`DipDetector` probes a segment's interior on the sparse engine.
DIP_PROBES = ("estimate", "factor")
#: (private switch: the probe of the detectors :func:`default_detectors` makes; the tests
#: set it to ``"factor"`` for the comparison runs)
_DIP_PROBE = "estimate"
#: A dip at the previous step start: its log-modulus is below the larger of its two
#: neighbours by more than this.
STEP_DIP_DROP = 0.5
#: Slack (in pseudo-arc-length) of the test "this dip was found already by the sign change".
FOUND_S_TOL = 1e-12
#: At a singular branch end the sign change is also looked for this far past the end
#: (as a fraction of the last step)...
END_LOOKAHEAD = 1.02
#: ...and a root found there is the end point when it lies within this times
#: ``max(1, a)`` of it.
END_ROOT_TOL = 1e-3
#: The branch end is itself singular when the determinant's log-modulus there is below
#: the smallest one at the step starts by more than this (about nine orders of magnitude).
SINGULAR_END_DROP = 20.0


@dataclass
class StepContext:
    """What the detectors see of one step.

    ``phase`` says when they are called: ``"start"`` (the bordered matrix of the
    series at the step start is factored; ``sign`` and ``logdet`` are its
    determinant's), ``"series"`` (the series ``coeffs`` and its step length ``a``
    are known, nothing is taken yet) or ``"end"`` (the last segment of the
    branch was taken; ``sign`` and ``logdet`` are the determinant's at its end).
    ``logdet`` is relative to the row norms at the branch start.
    ``sign_changed`` says whether the sign differs from the one recorded at the
    previous step start (over a segment of the branch), ``singular_end``
    (``"end"`` only) whether the determinant collapsed at the branch end.
    """

    phase: str
    sign: int = 0
    logdet: float = math.nan
    sign_changed: bool = False
    singular_end: bool = False
    coeffs: np.ndarray | None = None
    a: float = math.nan


@dataclass(frozen=True)
class Detection:
    """What a detector did with a confirmed bifurcation point: the branch stops there
    (``stop``, the segments already cut at the point), or the step goes over it on the
    series ``step_over = (coeffs, a)``."""

    stop: bool = False
    step_over: tuple | None = None


class Detector(Protocol):
    """A bifurcation detector: :meth:`observe` looks at one phase of a step, locates,
    classifies and records (in ``continuer.bifurcations``) the points it confirms, and
    returns a :class:`Detection` when that changes the step, else ``None``. A
    :class:`~continuation.errors.TaylorDomainError` while probing means nothing is
    confirmed."""

    name: str

    def observe(self, ctx: StepContext) -> Detection | None:
        ...


class _DetectorBase:
    """Access to the continuer whose steps a detector watches."""

    name = ""

    def __init__(self, cont: ANMContinuer):
        self.cont = cont

    def _known(self, U) -> bool:
        wrap = self.cont.problem.wrap
        return any(np.max(np.abs(wrap(p.U - U))) < SAME_POINT_TOL for p in self.cont.bifurcations)


class SeriesDetector(_DetectorBase):
    """Power-series analysis: the last coefficients of the series form a geometric
    progression (ratio ``a_b``) pointing at a singular point within
    :data:`SERIES_LOOKAHEAD` step lengths ahead. Phase ``"series"``."""

    name = "series"

    def observe(self, ctx: StepContext) -> Detection | None:
        if ctx.phase != "series":
            return None
        geo, a_b, _ = series_indicator(ctx.coeffs)
        if not (geo and 0.0 < a_b <= SERIES_LOOKAHEAD * ctx.a):
            return None
        try:
            done = self._series_bifurcation(ctx.coeffs, a_b)
        except TaylorDomainError:  # the cleaned series left the residual's domain
            done = None
        if done is True:
            return Detection(stop=True)
        if done is not None:  # step over the point on the cleaned series
            return Detection(step_over=done)
        return None

    def _series_bifurcation(self, coeffs, a_b):
        """The series point at a singular point at distance ``a_b``: remove the
        geometric part, look for the point on the cleaned series (determinant sign
        change or minimum) and record it. Returns ``True`` if the branch stops
        there, ``(coeffs, a)`` to step over it on the cleaned series, ``None`` if
        nothing is confirmed."""
        cont = self.cont
        st = cont.state
        clean = clean_series(coeffs, a_b)
        seg = Segment(clean, SERIES_REACH * a_b, st.s)
        # cheap test first: the cleaned series must still describe the branch past the
        # point (a false alarm, e.g. a complex singularity near a fold, does not; nor
        # does a residual that is not finite)
        if not cont._probe.residual(seg(seg.a_max)) <= CLEAN_SERIES_RTOL:  # (compiled)
            return None
        ws = _Workspace(cont.problem, cont.options.order)
        found = locate_bifurcation(ws, seg, 0.0, seg.a_max)
        how = "series+determinant sign"
        if found is None:
            a, val = locate_dip(cont.problem, seg)
            if val > DIP_LOGDET_MAX or not 0.0 < a < seg.a_max:
                return None
            found = (seg(a), seg.unit_tangent(a), a, None)
            how = "series+determinant minimum"
        U, t, a, near = found
        U = settle_point(cont.problem, U)  # (onto R = 0: the connectors start there)
        if np.max(np.abs(cont.problem.residual_U(U))) > LOCATED_RESIDUAL_FACTOR * cont.options.tol:
            return None
        if self._known(U):
            return None
        an = analyze_point(cont.problem, U, scale=jacobian_scale(cont.problem, st.U))
        if an.kernel_dim < 2:
            return None
        info = {"kernel_dim": an.kernel_dim, "singular_values": an.singular_values.tolist(),
                "detected_by": how, "series_distance": a_b,
                "residual": float(np.max(np.abs(cont.problem.residual_U(U))))}
        cont.bifurcations.append(SpecialPoint(an.kind, st.s + a, U, t, "", info))
        log.info("%s at %s = %.12g (kernel dim %d, from the series)", an.kind,
                 cont.problem.lam_name, U[-1], an.kernel_dim)
        if cont.options.bifurcations == "stop":
            # (the end pieces held to the residual bound: bounded_end_pieces)
            if near is None:
                pieces, worst = bounded_end_pieces(cont, clean, a, st.s, U, t)
            else:
                a_e, c2, b = near
                s_e = st.s
                if a_e > 0:
                    lead, _ = bounded_end_pieces(cont, clean, a_e, st.s, c2[0].copy(),
                                                 c2[1] / np.linalg.norm(c2[1]))
                    cont.segments.extend(lead)
                    s_e = lead[-1].s1
                pieces, worst = bounded_end_pieces(cont, c2, b, s_e, U, t)
            cont.segments.extend(pieces)
            if len(pieces) > 1 or worst > 0.0:
                info["end_pieces"] = {"pieces": len(pieces), "residual": worst}
            cont.state.step += 1
            cont.counters.steps += 1
            return cont._end_at(U, t, cont.segments[-1].s1)
        return clean, SERIES_REACH * a_b


class SignChangeDetector(_DetectorBase):
    """Sign change of the bordered determinant over the last segment (phase
    ``"start"`` of the next step, or ``"end"`` after the last segment, where an end
    point that is itself singular counts too): located on the segment, classified
    and recorded; with ``bifurcations='stop'`` the branch is cut there."""

    name = "determinant sign"

    def observe(self, ctx: StepContext) -> Detection | None:
        if ctx.phase == "start" and ctx.sign_changed:
            stop = _safe(self._bifurcation_in_last_segment)
        elif ctx.phase == "end" and (ctx.sign_changed or ctx.singular_end):
            stop = _safe(self._bifurcation_in_last_segment, ctx.singular_end)
        else:
            return None
        return Detection(stop=True) if stop else None

    def _bifurcation_in_last_segment(self, singular_end: bool = False) -> bool:
        """The bordered determinant changed sign over the last segment: locate,
        classify and record the point; with ``bifurcations='stop'`` cut the
        branch there. Returns whether the branch stops."""
        cont = self.cont
        seg = cont.segments[-1]
        ws = _Workspace(cont.problem, cont.options.order)
        found = locate_bifurcation(ws, seg, 0.0, seg.a_max)
        if found is None and singular_end:  # look just past the end, on the series
            found = locate_bifurcation(ws, replace(seg, a_max=END_LOOKAHEAD * seg.a_max), 0.0,
                                       END_LOOKAHEAD * seg.a_max)
            if found is not None and \
                    np.max(np.abs(found[0] - seg.end)) > END_ROOT_TOL * max(1.0, seg.a_max):
                found = None  # the root is not at the end point
        if found is None and singular_end:
            found = (seg.end.copy(), seg.unit_tangent(seg.a_max), seg.a_max, None)
        if found is None:  # the sign change is not confirmed on the corrected branch
            return False
        U, t, a, near = found
        U = settle_point(cont.problem, U)  # (onto R = 0: the connectors start there)
        an = analyze_point(cont.problem, U, scale=jacobian_scale(cont.problem, seg.start))
        geo, a_b, _ = series_indicator(seg.coeffs)
        kind = an.kind if an.kernel_dim >= 2 else "bifurcation (unconfirmed rank)"
        info = {"kernel_dim": an.kernel_dim, "singular_values": an.singular_values.tolist(),
                "detected_by": "determinant" + ("+series" if geo and a_b > 0 else ""),
                "series_distance": a_b if geo else math.nan,
                "residual": float(np.max(np.abs(cont.problem.residual_U(U))))}
        pt = SpecialPoint(kind, seg.s0 + a, U, t, "", info)
        known = self._known(U)
        if known and cont.options.bifurcations != "stop":
            return False  # found already (from the series, before the sign change)
        cont.bifurcations.append(pt)
        log.info("%s at %s = %.12g (kernel dim %d)", kind, cont.problem.lam_name, U[-1], an.kernel_dim)
        if cont.options.bifurcations != "stop":
            return False
        if near is None:
            cont.segments[-1] = Segment(seg.coeffs, a, seg.s0, seg.rcond, seg.residual_end,
                                        seg.correction, U.copy())
            s_end = seg.s0 + a
        else:  # cut the step where the re-expansion starts and end on the re-expansion
            a_e, coeffs, b = near
            cont.segments.pop()
            if a_e > 0:
                cont.segments.append(Segment(seg.coeffs, a_e, seg.s0, seg.rcond, seg.residual_end,
                                             seg.correction, coeffs[0].copy()))
            # (held to the residual bound: the series up to where it passes, then a connector)
            pieces, worst = bounded_end_pieces(cont, coeffs, b, seg.s0 + a_e, U, t)
            cont.segments.extend(pieces)
            s_end = pieces[-1].s1
            if len(pieces) > 1 or worst > 0.0:
                info["end_pieces"] = {"pieces": len(pieces), "residual": worst}
        pt = SpecialPoint(kind, s_end, U, t, "", info)
        cont.bifurcations[-1] = pt
        return cont._end_at(U, t, s_end)


class DipDetector(_DetectorBase):
    """Even crossings (a bifurcation without a sign change): the bordered
    determinant dips without changing sign, at the previous step start (phase
    ``"start"``) or inside the last segment (``"start"`` and ``"end"``). Looked for
    only where the sign did not change.

    Inside a segment the determinant is probed at :data:`DIP_SAMPLES`. On the dense
    engine by a compiled LU at each sample (at n = 6 some 60 times cheaper than the
    estimates below: ``python bench/bench_sparse.py --dense-probe``). On the sparse
    engine (``probe="estimate"``, the default) first without any factorisation: from
    the factors the step already made at the segment's ends
    (:meth:`~continuation._sparse._SparseWorkspace.estimated_logdets`, Arnoldi on
    ``I - B_ref^-1 B(a)``, O(fill) per iteration, and the Jacobian's values at the
    samples, O(nnz)); only when these estimates do not rule a dip out by
    :data:`DIP_ESTIMATE_MARGIN`, or are not conclusive, are the samples factorised as
    before, and that exact test decides. So the detection is the factorising probe's
    wherever the conclusive estimates are within the margin of the exact values (the
    tests compare the special points of both on the 3-US, Bratu, beam and a synthetic
    even crossing). ``probe="factor"`` always factorises (the comparison runs).
    :attr:`probe_counts` counts the segments probed (``"segments"``), those settled by
    the estimates alone (``"estimated"``), those that fell back to factorising
    (``"fallback"``: the estimates were inconclusive, e.g. an eigenvalue of
    ``B_ref^-1 B(a)`` below :data:`~continuation._sparse.KRYLOV_OUTLIER`; ``"near"``:
    they were within the margin of a dip) and the sparse factorisations made
    (``"factorisations"``).
    """

    name = "determinant minimum"

    def __init__(self, cont: ANMContinuer, probe: str = "estimate"):
        super().__init__(cont)
        if probe not in DIP_PROBES:
            raise InputError(f"`probe` must be one of {DIP_PROBES}, got {probe!r}")
        self.probe = probe
        self.probe_counts = {"segments": 0, "estimated": 0, "fallback": 0, "near": 0,
                             "factorisations": 0}

    def observe(self, ctx: StepContext) -> Detection | None:
        cont = self.cont
        if ctx.phase == "start" and not ctx.sign_changed:
            if len(cont._logdet) >= 3 and _safe(self._dip):
                return Detection(stop=True)
            if cont.segments and _safe(self._interior_dip, ctx.logdet, ctx.phase):
                return Detection(stop=True)
        elif ctx.phase == "end" and not (ctx.sign_changed or ctx.singular_end):
            if _safe(self._interior_dip, ctx.logdet, ctx.phase):
                return Detection(stop=True)
        return None

    def _references(self, phase: str, seg):
        """The factors the step already made near the last segment, ``(a, lu)``: at the
        phase ``"start"`` those of the previous step start (the segment's start) and of
        this one (its end); at ``"end"`` those of the segment's start and of the
        determinant just taken at the branch end."""
        ws = self.cont.ws
        if phase == "start":
            return [(0.0, ws.lu_prev), (seg.a_max, ws.lu)]
        return [(0.0, ws.lu), (seg.a_max, ws.lu_at)]

    def _interior_dip(self, g_end: float, phase: str = "start") -> bool:
        """The bordered determinant is much smaller inside the last segment than at
        both its ends (an even crossing inside one long step): look for it there."""
        cont = self.cont
        seg = cont.segments[-1]
        g_start = cont._logdet[-2] if len(cont._logdet) >= 2 else g_end
        ws = cont._probe
        limit = min(g_start, g_end) - INTERIOR_DIP_DROP
        vals = np.empty(DIP_SAMPLES.size)
        a_arr = DIP_SAMPLES * seg.a_max
        counts = self.probe_counts
        counts["segments"] += 1
        if ws.sparse and self.probe == "estimate":
            ok = ws.estimated_logdets(seg.coeffs, a_arr, self._references(phase, seg), vals)
            if ok.all():
                if float(np.min(vals)) - cont._rows >= limit + DIP_ESTIMATE_MARGIN:
                    counts["estimated"] += 1
                    return False  # no dip: ruled out without a factorisation
                counts["near"] += 1
            else:
                counts["fallback"] += 1
        if ws.sparse:  # (sparse LUs at the samples)
            counts["factorisations"] += DIP_SAMPLES.size
            ws.bordered_logdets(seg.coeffs, a_arr, vals)
        else:
            K.bordered_logdets(ws.T, ws.G, *ws.args, ws.out, seg.coeffs, a_arr, vals)
        inner = float(np.min(vals)) - cont._rows
        if not inner < limit:  # (a nan, a domain error, is not a dip)
            return False
        return self._dip(candidates=(-1,))

    def _dip(self, candidates=None) -> bool:
        """The bordered determinant dipped at the previous step start without a
        sign change: look for an even crossing in the two segments around it (or
        in the segments ``candidates``)."""
        cont = self.cont
        if candidates is None:
            g0, g1, g2 = cont._logdet[-3:]
            if not (g1 < g0 and g1 <= g2 and g1 < max(g0, g2) - STEP_DIP_DROP) or len(cont.segments) < 2:
                return False
            candidates = (-2, -1)
        if cont.bifurcations and \
                cont.bifurcations[-1].s >= cont.segments[candidates[0]].s0 - FOUND_S_TOL:
            return False  # already found (by the sign change) in these segments
        best = None
        for j in candidates:
            seg = cont.segments[j]
            a, val = locate_dip(cont.problem, seg)
            if best is None or val < best[2]:
                best = (j, a, val)
        j, a, val = best
        if val > DIP_LOGDET_MAX:
            return False
        seg = cont.segments[j]
        U = seg(a)
        t = seg.unit_tangent(a)
        an = analyze_point(cont.problem, U, scale=jacobian_scale(cont.problem, seg.start))
        if an.kernel_dim < 2:
            return False
        info = {"kernel_dim": an.kernel_dim, "singular_values": an.singular_values.tolist(),
                "detected_by": "determinant minimum (even crossing)",
                "residual": float(np.max(np.abs(cont.problem.residual_U(U))))}
        pt = SpecialPoint(an.kind, seg.s0 + a, U, t, "", info)
        cont.bifurcations.append(pt)
        log.info("%s at %s = %.12g (kernel dim %d, even crossing)", an.kind,
                 cont.problem.lam_name, U[-1], an.kernel_dim)
        if cont.options.bifurcations != "stop":
            return False
        if j == -2:
            cont.segments.pop()
        last = cont.segments.pop()
        cont.segments.append(Segment(last.coeffs, a, last.s0, last.rcond, last.residual_end,
                                     last.correction, U.copy()))
        return cont._end_at(U, t, last.s0 + a)


def _safe(fn, *args):
    """Run a locating routine; a domain error while probing (a polynomial point
    outside the residual's domain) means nothing is confirmed."""
    try:
        return fn(*args)
    except TaylorDomainError:
        return False


def default_detectors(cont: ANMContinuer) -> list:
    """The detectors that ``cont.options`` selects, in the order they run."""
    if cont.options.bifurcations == "off":
        return []
    return [SignChangeDetector(cont), DipDetector(cont, probe=_DIP_PROBE), SeriesDetector(cont)]


__all__ = ["Detection", "Detector", "DipDetector", "SeriesDetector", "SignChangeDetector",
           "StepContext", "default_detectors"]

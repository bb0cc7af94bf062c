"""The workspace at alpha and at 2 pi - alpha: the same parts, in both senses.

With ``L1 = R sin(alpha)`` and ``L2 = 2 R sin(alpha/2)^2``, the design 2 pi - alpha has
``L1 -> -L1`` and the same ``L2``, and its leg tip ``P(t1 + pi, -t2)`` is the tip
``P(t1, t2)`` of alpha (checked below from the tip formula, not from the residual code).
So the two designs have the same configuration set up to that isometry of the joint
space, the same reachable set of G and the same connected components: every volume and
every part must agree to rounding. The assembly parts are built from verified
continuations between the curves of neighbouring lines (:func:`_link_pair`); a link that
depends on which state of a curve the continuation starts from (the curves are found from
random seeds, so the states kept differ between the two designs) breaks the symmetry:
before the links were made from every state of a curve at its link heights, the largest
separate assembly part was 0.107 of the volume at 145 deg and 0.031 at 215 deg, and
0.0027 against 0.00027 at 115 / 245 deg, on the grid of the measured scan.
"""

import math

import numpy as np
import pytest

from flexkin.design.reachable import WorkspaceOptions, workspace
from flexkin.design.reachable_scan import _summary
from flexkin.models.three_us import ThreeUS


def _tip(R, alpha, t1, t2):
    L1, L2 = R * math.sin(alpha), 2.0 * R * math.sin(alpha / 2.0) ** 2
    return np.array([R - L2 * math.cos(t2),
                     L1 * math.cos(t1) - L2 * math.sin(t2) * math.sin(t1),
                     L1 * math.sin(t1) + L2 * math.sin(t2) * math.cos(t1)])


def test_the_supplement_has_the_same_leg_tips_up_to_an_isometry():
    rng = np.random.default_rng(3)
    for alpha in np.radians([25.0, 115.0, 145.0]):
        for t1, t2 in rng.uniform(-math.pi, math.pi, (20, 2)):
            a = _tip(10.0, alpha, t1, t2)
            b = _tip(10.0, 2 * math.pi - alpha, t1 + math.pi, -t2)
            assert np.allclose(a, b, atol=1e-12)


def _parts(alpha):
    m = ThreeUS(10.0, alpha)
    # the grid of the measured scan (docs/workspace_scan.md)
    ws = workspace(m, WorkspaceOptions(dphi=math.radians(30.0), n_rho=8, rho_tol=0.015 * m.L))
    s = _summary(ws, alpha, 0.01, 2)
    vols = {sense: sorted((p.volume for p in ws.parts if p.sense == sense), reverse=True)
            for sense in ("G", "assembly")}
    return s, vols


def _check(deg):
    a, va = _parts(math.radians(deg))
    b, vb = _parts(2 * math.pi - math.radians(deg))
    assert a.volume == pytest.approx(b.volume, rel=1e-8)
    for sense in ("G", "assembly"):
        assert abs(a.fraction(sense) - b.fraction(sense)) <= 1e-8, sense
        assert a.exists[sense] == b.exists[sense], sense
        assert len(va[sense]) == len(vb[sense]), sense
        assert np.allclose(va[sense], vb[sense], rtol=1e-8, atol=1e-8 * a.volume), sense


def test_parts_at_145_and_215_deg_agree():
    _check(145.0)


def test_parts_at_115_and_245_deg_agree():
    _check(115.0)

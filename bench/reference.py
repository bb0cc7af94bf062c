r"""The benchmark branch (3-US screw motion, Appendix B) and its closed-form errors.

The 3-US with ``R = 10``, ``alpha = pi/2`` on the vertical path through the axis
(``lam = z``), started at ``z = 5`` on the screw-motion family ``plus_zero``
(all legs identical, ``t2 = arccos(1 - z^2/L^2)``, ``t1`` the root of B.9 with
the minus sign), traced up through the fold at ``z = L`` and down on
``plus_pi`` to the bifurcation point ``(t1, t2) = (pi, 0)`` at ``z = 0``.

Both families are one analytic curve in an angle ``phi``: with ``zeta = cos phi``,

.. math::

    z = L\zeta,\quad t_2 = 2\arcsin(\zeta/\sqrt2),\quad
    c = L_2\zeta\sqrt{2-\zeta^2},\quad
    S = \sin\phi\,\sqrt{L_1^2 + L_2^2\zeta^2}\ (=\pm\sqrt{D}),\quad
    t_1 = 2\,\mathrm{atan2}(L_1 - S,\ z + c),

``phi > 0`` on ``plus_zero`` (before the fold), ``phi = 0`` at the fold,
``phi < 0`` on ``plus_pi`` and ``phi = -pi/2`` at ``z = 0``; this is B.7/B.9
(checked against :func:`models.screw_motion_branches` in :func:`check_curve`).

Two error measures of a sampled point ``P = (u, z)``:

* ``err_z`` (rad): ``max_j |u_j - u_j^closed(z)|`` at the same ``z``, on the
  family given by the point's position along the branch (before or after the
  fold). Near the fold ``du/dz`` is unbounded, so a point at distance ``d`` from
  the curve can have ``err_z ~ sqrt(d)``: this measure is ill-conditioned there
  and its maximum grows with the sampling density near the fold.
* ``dist``: Euclidean distance in ``(u, z)`` (rad and length units, the metric
  of the pseudo-arc-length) from ``P`` to the closed-form curve, the foot point
  found by Gauss-Newton in ``phi``. Well conditioned everywhere.
"""

from __future__ import annotations

import numpy as np

from flexkin.models import ThreeUS, screw_motion_branches, vertical

R = 10.0
ALPHA = np.pi / 2
Z0 = 5.0
LAM_RANGE = (0.0, 20.0)

MECH = ThreeUS(R, ALPHA)
L, L1, L2 = MECH.L, MECH.L1, MECH.L2


def make_problem():
    """The continuation problem ``R(u, z) = 0`` (fresh instance)."""
    return MECH.problem(vertical(rho=0.0, phi=0.0))


def start_state() -> np.ndarray:
    """``u0`` at ``z = Z0`` on ``plus_zero`` (B.9 with the minus sign)."""
    t1, t2 = screw_motion_branches(Z0, R, ALPHA)["plus_zero"]
    return np.array([t1, t2] * 3, dtype=float)


def curve(phi) -> np.ndarray:
    """Closed-form points ``(t1, t2, t1, t2, t1, t2, z)`` at ``phi``, shape ``(..., 7)``."""
    phi = np.asarray(phi, dtype=float)
    zeta = np.cos(phi)
    z = L * zeta
    S = np.sin(phi) * np.sqrt(L1 * L1 + L2 * L2 * zeta * zeta)
    c = L2 * zeta * np.sqrt(2.0 - zeta * zeta)
    t2 = 2.0 * np.arcsin(zeta / np.sqrt(2.0))
    t1 = 2.0 * np.arctan2(L1 - S, z + c)
    return np.stack([t1, t2, t1, t2, t1, t2, z], axis=-1)


def check_curve() -> float:
    """Max difference between :func:`curve` and ``screw_motion_branches`` on a grid."""
    z = np.linspace(0.05, L, 101)
    fam = screw_motion_branches(z, R, ALPHA)
    phi = np.arccos(np.clip(z / L, -1.0, 1.0))
    a = curve(phi)
    b = curve(-phi)
    return float(max(np.max(np.abs(a[:, 0] - fam["plus_zero"][0])),
                     np.max(np.abs(a[:, 1] - fam["plus_zero"][1])),
                     np.max(np.abs(b[:, 0] - fam["plus_pi"][0])),
                     np.max(np.abs(b[:, 1] - fam["plus_pi"][1]))))


def _phi0(V, before_fold):
    sig = np.where(np.asarray(before_fold, dtype=bool), 1.0, -1.0)
    return sig * np.arccos(np.clip(V[:, -1] / L, -1.0, 1.0))


def err_z(V, before_fold) -> np.ndarray:
    """Per-point error (rad) at fixed ``z`` against the tracked family; shape (p,)."""
    V = np.atleast_2d(V)
    C = curve(_phi0(V, before_fold))
    return np.max(np.abs(V[:, :6] - C[:, :6]), axis=1)


def dist(V, before_fold, iterations: int = 12) -> np.ndarray:
    """Per-point Euclidean distance in ``(u, z)`` to the closed-form curve; shape (p,)."""
    V = np.atleast_2d(V)
    phi = _phi0(V, before_fold)
    h = 1e-5
    for _ in range(iterations):
        C = curve(phi)
        dC = (curve(phi + h) - curve(phi - h)) / (2.0 * h)
        phi = phi - np.sum(dC * (C - V), axis=1) / np.sum(dC * dC, axis=1)
    return np.linalg.norm(curve(phi) - V, axis=1)

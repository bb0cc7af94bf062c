"""The models the command line knows, by name, with what the CLI needs about each.

A :class:`ModelSpec` ties a command-line name (``"three-us"``) to a
:class:`models.Mechanism` subclass and adds what the mechanism class itself
does not say: which parameters are angles (so ``alpha=90deg`` is accepted),
how to find a start point on a path when the user gives no ``--guess``, and how
to lay out its projected bifurcation diagram (per-leg shifts and colours).

Adding a model to the CLI is one more entry in :data:`MODELS`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..models import FourBar, ThreeUS, radial, screw_motion_branches, screw_motion_state

__all__ = ["ModelSpec", "MODELS", "NoStartError", "three_us_start"]


class NoStartError(ValueError):
    """No start point could be constructed without a user guess."""


@dataclass(frozen=True)
class ModelSpec:
    """What the command line knows about one mechanism model.

    Attributes
    ----------
    cls : type
        The :class:`models.Mechanism` subclass; constructed as ``cls(**params)``
        with keyword arguments from ``cls.param_names``.
    summary : str
        One line for ``--help``.
    angle_params : frozenset of str
        Parameters given in radians, for which ``deg`` suffixes are accepted.
    angle_joints : bool
        Whether every joint variable is an angle (``--guess`` accepts ``deg``,
        the diagram's y axis is labelled in multiples of pi).
    start : callable, optional
        ``start(mechanism, path, lam0) -> (u0, how)``: a start guess (ndarray of
        shape (n,)) when ``--guess`` is not given and a short text saying how it
        was obtained; raises :class:`NoStartError`.
    groups : tuple of tuple of str
        Joints drawn in the same colour (the legs); the ``k``-th group is
        shifted by ``k * group_shift`` in the diagram.
    group_shift : float
        Vertical shift between consecutive groups (the paper's 2 pi).
    """

    cls: type
    summary: str
    angle_params: frozenset = field(default_factory=frozenset)
    angle_joints: bool = True
    start: Callable | None = None
    groups: tuple = ()
    group_shift: float = 0.0

    def shifts(self) -> dict[str, float]:
        """``{joint: shift}`` for the diagram (empty when there are no groups)."""
        return {name: k * self.group_shift for k, group in enumerate(self.groups)
                for name in group if k}


def three_us_start(mechanism: ThreeUS, path, lam0: float) -> tuple[np.ndarray, str]:
    """A start state of the 3-US at ``path.point(lam0)`` without a user guess.

    * On the vertical path through the axis (``rho = 0``): the Appendix B
      closed form of the screw motion rising from the planar configuration,
      family ``plus_zero`` of :func:`models.screw_motion_branches`, identical
      legs ``u = (t1, t2, t1, t2, t1, t2)``.
    * Elsewhere (documented fallback): with ``(rho0, phi0, z0)`` the cylindrical
      coordinates of the start point, the screw-motion state at height ``z0``
      (families ``plus_zero``, ``plus_pi``, ``minus_zero``, ``minus_pi`` in
      turn) is continued along the radial line ``radial(phi0, z0)`` from
      ``rho = 0`` to ``rho0``; the first state reached at ``rho0`` is returned.
      This fails if ``|z0| > L`` or if every radial branch folds before
      ``rho0`` (the point is not reachable that way): pass ``--guess`` then.

    Returns
    -------
    u0 : ndarray, shape (6,)
    how : str
        How ``u0`` was obtained, for the record.

    Raises
    ------
    NoStartError
    """
    from ..continuation import continue_branch
    from ..errors import InputError, NumericalError

    x, y, z0 = (float(c) for c in path.point(float(lam0)))
    rho0 = float(np.hypot(x, y))
    phi0 = float(np.arctan2(y, x))
    L = mechanism.L
    where = f"{path.lam_name} = {lam0:g} (x, y, z = {x:g}, {y:g}, {z0:g})"
    if abs(z0) > L:
        raise NoStartError(f"no screw-motion start at {where}: |z| must be <= L = {L:.6g}; "
                           f"pass --guess")
    families = screw_motion_branches(z0, mechanism.R, mechanism.alpha)
    if rho0 <= 1e-12 * mechanism.R:
        t1, t2 = families["plus_zero"]
        u0 = screw_motion_state(t1, t2)
        if not np.all(np.isfinite(u0)):
            raise NoStartError(f"no screw-motion start at {where}: the Appendix B closed form "
                               f"is not finite for {mechanism.label()} (overflow); pass --guess")
        return u0, "Appendix B screw motion, family plus_zero"
    problem = mechanism.problem(radial(phi0, z0))
    for name in ("plus_zero", "plus_pi", "minus_zero", "minus_pi"):
        t1, t2 = families[name]
        u0 = screw_motion_state(t1, t2)
        if not np.all(np.isfinite(u0)):
            continue
        try:
            b = continue_branch(problem, u0, 0.0, +1, lam_range=(-1.0, rho0 + 1.0),
                                max_steps=500)
            u = b.at_lam(rho0, refine=True)
        except (NumericalError, InputError):
            continue
        if len(u):
            return u[0], (f"Appendix B screw motion {name} at z = {z0:g}, continued along "
                          f"radial(phi={phi0:g}, z={z0:g}) to rho = {rho0:g}")
    raise NoStartError(f"no start found at {where}: the radial lines from the screw motion "
                       f"do not reach rho = {rho0:g}; pass --guess")


def four_bar_start(mechanism: FourBar, path, lam0: float) -> tuple[np.ndarray, str]:
    """Freudenstein's closed form (assembly mode +1) at the crank angle ``lam0``."""
    from ..errors import InputError
    from ..models import CrankPath

    if not isinstance(path, CrankPath):
        raise NoStartError("the four-bar is driven along its crank path `input` (lam = t2)")
    try:
        t3, t4 = mechanism.freudenstein(float(lam0), mode=1)
    except InputError as e:
        raise NoStartError(str(e)) from None
    return np.array([float(t3), float(t4)]), "Freudenstein closed form, assembly mode +1"


MODELS: dict[str, ModelSpec] = {
    "three-us": ModelSpec(
        cls=ThreeUS,
        summary="3-US parallel mechanism of the seed paper (parameters R, alpha)",
        angle_params=frozenset({"alpha"}),
        angle_joints=True,
        start=three_us_start,
        groups=(("t11", "t21"), ("t12", "t22"), ("t13", "t23")),
        group_shift=2.0 * np.pi,
    ),
    "four-bar": ModelSpec(
        cls=FourBar,
        summary="planar four-bar linkage (parameters a, b, c, d; path input: lam = crank t2)",
        angle_joints=True,
        start=four_bar_start,
    ),
}

r"""The planar four-bar linkage, with its textbook closed forms.

Ground pivots ``O2 = (0, 0)`` and ``O4 = (d, 0)``; the input crank ``O2 A``
(length ``a``, angle ``t2`` from the ground line), the coupler ``A B``
(length ``b``, absolute angle ``t3``) and the output rocker ``O4 B`` (length
``c``, absolute angle ``t4``). The loop closes when

.. math::

    a e^{i t_2} + b e^{i t_3} - c e^{i t_4} - d = 0,

two real equations in the state ``u = (t3, t4)`` for a prescribed crank angle
``X = (t2,)``: the path :func:`crank_path` makes ``lam = t2``.

Eliminating ``t3`` gives Freudenstein's equation

.. math::

    K_1 \cos t_4 - K_2 \cos t_2 + K_3 = \cos(t_2 - t_4), \qquad
    K_1 = \frac{d}{a},\ K_2 = \frac{d}{c},\ K_3 = \frac{a^2 - b^2 + c^2 + d^2}{2 a c},

solved in closed form by :meth:`FourBar.freudenstein` (two assembly modes).

Actuation. The mechanism has one degree of freedom. Along the path the crank
angle is the parameter ``lam`` itself, so "the crank drives" needs no choice:
its amplification is 1 and its dead-centre positions (coupler and rocker
aligned) are the folds of the path, the serial singularities. The one
actuation choice among the joints ``u`` is *the rocker drives*
(``actuation_groups = (("t4",),)``), the output being the crank: its parallel
singularities are the toggle positions where crank and coupler align
(:meth:`FourBar.toggle_positions`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import Mechanism, check_real
from .paths import Path
from ..errors import InputError

__all__ = ["FourBar", "CrankPath", "OutputPath", "crank_path"]


@dataclass(frozen=True)
class _Crank:
    """Path function of the crank-angle path: ``lam -> (lam,)``."""

    def __call__(self, lam):
        return (lam,)


@dataclass(frozen=True)
class OutputPath(Path):
    """A path prescribing any number of output coordinates ``func(lam) -> (X1, ..., Xm)``.

    :class:`models.Path` prescribes three coordinates ``(x, y, z)``; this
    subclass prescribes as many as the mechanism's ``output_names`` has (a
    planar arm: ``(x, y)``; the four-bar: its crank angle, :class:`CrankPath`).
    Build one with :meth:`Path.from_function`, e.g.
    ``OutputPath.from_function(lambda lam: (lam, 0.5), name="line", lam_name="x")``.
    """

    def point(self, lam):
        """Prescribed output coordinates at ``lam`` (float, series or tracer), a tuple."""
        try:
            X = tuple(self.func(lam))
        except TypeError:
            raise InputError(f"path {self.label!r}: `func(lam)` must return a sequence of "
                             f"coordinates") from None
        if not X:
            raise InputError(f"path {self.label!r}: `func(lam)` returned no coordinate")
        return X

    __call__ = point

    def sample(self, lam) -> np.ndarray:
        """The path at float parameter values: shape ``(m, len(point))``."""
        lam = np.asarray(lam, dtype=float)
        return np.stack(np.broadcast_arrays(*self.point(lam)), axis=-1).astype(float)


@dataclass(frozen=True)
class CrankPath(OutputPath):
    """A path prescribing one output coordinate (the four-bar's crank angle).

    Build it with :func:`crank_path`.
    """

    def point(self, lam):
        """Prescribed output ``(t2,)`` at ``lam`` (float, series or tracer)."""
        X = tuple(self.func(lam))
        if len(X) != 1:
            raise InputError(f"path {self.label!r}: `func(lam)` must return 1 coordinate, "
                             f"got {len(X)}")
        return X

    __call__ = point

    def describe(self) -> str:
        return f"{self.label}: crank angle t2 = lam (periodic, period 2 pi)"


def crank_path() -> CrankPath:
    """The path ``input`` of the four-bar: ``lam = t2``, the crank angle (period ``2 pi``).

    Returns
    -------
    CrankPath
        ``point(lam) = (lam,)``, ``lam_name = "t2"``, ``lam_period = 2 pi``.
    """
    return CrankPath("input", "t2", _Crank(), {}, lam_period=2.0 * np.pi)


def _wrap(x):
    return (np.asarray(x, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


class FourBar(Mechanism):
    r"""Planar four-bar linkage with crank ``a``, coupler ``b``, rocker ``c``, ground ``d``.

    Parameters
    ----------
    a, b, c, d : float
        Link lengths, finite and > 0.

    Attributes
    ----------
    joint_names : ``("t3", "t4")``
        Absolute angles of the coupler and of the rocker.
    output_names : ``("t2",)``
        The crank angle, prescribed by :func:`crank_path`.
    actuation_groups : ``(("t4",),)``
        The rocker is the one drivable joint of ``u`` (see the module notes).
    paths : ``{"input": crank_path}``
        The paths the mechanism is driven along (the command line's ``--path``).

    Examples
    --------
    >>> m = FourBar(2.0, 7.0, 9.0, 6.0)
    >>> m.grashof()
    'crank-rocker'
    >>> t3, t4 = m.freudenstein(0.3, mode=+1)
    >>> [abs(float(r)) < 1e-12 for r in m.constraints([t3, t4], (0.3,))]
    [True, True]
    """

    joint_names = ("t3", "t4")
    output_names = ("t2",)
    param_names = ("a", "b", "c", "d")
    actuation_groups = (("t4",),)
    paths = {"input": crank_path}

    def __init__(self, a: float = 2.0, b: float = 7.0, c: float = 9.0, d: float = 6.0):
        for name, v in zip(self.param_names, (a, b, c, d)):
            setattr(self, "_" + name, check_real(name, v, lower=0.0, lower_open=True))

    a = property(lambda self: self._a, doc="Input crank length.")
    b = property(lambda self: self._b, doc="Coupler length.")
    c = property(lambda self: self._c, doc="Output rocker length.")
    d = property(lambda self: self._d, doc="Ground length.")

    # --- the model ---------------------------------------------------------------
    def constraints(self, u, X) -> list:
        r"""Loop closure ``a e^{i t2} + b e^{i t3} - c e^{i t4} - d`` (real, imaginary parts).

        Parameters
        ----------
        u : sequence of 2 scalars
            ``(t3, t4)``.
        X : sequence of 1 scalar
            ``(t2,)``.

        Returns
        -------
        list of 2 scalars
        """
        t3, t4 = u
        (t2,) = X
        return [self._a * np.cos(t2) + self._b * np.cos(t3) - self._c * np.cos(t4) - self._d,
                self._a * np.sin(t2) + self._b * np.sin(t3) - self._c * np.sin(t4)]

    def problem(self, path=None):
        """The continuation problem along ``path`` (default :func:`crank_path`)."""
        return super().problem(crank_path() if path is None else path)

    # --- closed forms ----------------------------------------------------------------
    def freudenstein(self, t2, mode: int = 1):
        r"""Closed-form ``(t3, t4)`` at crank angle(s) ``t2`` in assembly mode ``mode``.

        With ``P = d - a cos t2``, ``Q = -a sin t2`` (the vector ``A -> O4``),
        the rocker satisfies ``P cos t4 + Q sin t4 = (b^2 - c^2 - P^2 - Q^2) / (2 c)``,
        equivalent to Freudenstein's equation, so

        .. math::

            t_4 = \operatorname{atan2}(Q, P) + \text{mode}\,
                  \arccos\frac{b^2 - c^2 - P^2 - Q^2}{2 c \sqrt{P^2 + Q^2}},
            \qquad
            t_3 = \operatorname{atan2}(Q + c \sin t_4,\ P + c \cos t_4).

        Parameters
        ----------
        t2 : array_like of float
        mode : {+1, -1}
            Assembly mode (the sign of the arccos: the two mirror positions of
            ``B`` about the line ``A O4``).

        Returns
        -------
        t3, t4 : ndarrays of the shape of ``t2``, wrapped to ``[-pi, pi)``

        Raises
        ------
        InputError
            If ``mode`` is not +1 or -1, or the linkage cannot be assembled at
            some ``t2`` (beyond a limit position).
        """
        if mode not in (1, -1):
            raise InputError(f"`mode` must be +1 or -1, got {mode!r}")
        t2 = np.asarray(t2, dtype=float)
        a, b, c, d = self._a, self._b, self._c, self._d
        P = d - a * np.cos(t2)
        Q = -a * np.sin(t2)
        r = np.hypot(P, Q)
        with np.errstate(divide="ignore", invalid="ignore"):
            arg = (b * b - c * c - r * r) / (2.0 * c * r)
        if np.any(~np.isfinite(arg)) or np.any(np.abs(arg) > 1.0 + 1e-12):
            raise InputError(f"the four-bar {self.label()} cannot be assembled at every "
                             f"t2 = {t2}: beyond a limit position")
        t4 = np.arctan2(Q, P) + mode * np.arccos(np.clip(arg, -1.0, 1.0))
        t3 = np.arctan2(Q + c * np.sin(t4), P + c * np.cos(t4))
        return _wrap(t3), _wrap(t4)

    def freudenstein_residual(self, t2, t4):
        r"""``K1 cos t4 - K2 cos t2 + K3 - cos(t2 - t4)`` (zero on every assembly)."""
        a, b, c, d = self._a, self._b, self._c, self._d
        K1, K2, K3 = d / a, d / c, (a * a - b * b + c * c + d * d) / (2.0 * a * c)
        t2, t4 = np.asarray(t2, float), np.asarray(t4, float)
        return K1 * np.cos(t4) - K2 * np.cos(t2) + K3 - np.cos(t2 - t4)

    def grashof(self) -> str:
        """Grashof classification, for the crank ``a`` as input and ``d`` as ground.

        With ``s`` and ``l`` the shortest and longest links and ``p, q`` the
        other two:

        * ``s + l < p + q`` (Grashof): ``"double-crank"`` if the ground is
          the shortest, ``"crank-rocker"`` if the input crank is,
          ``"rocker-crank"`` if the output rocker is, ``"double-rocker"`` if
          the coupler is;
        * ``s + l = p + q`` (to 1e-12 relative): ``"change-point"``;
        * ``s + l > p + q``: ``"triple-rocker"`` (non-Grashof: no link turns
          fully; the input crank has limit positions).

        Returns
        -------
        str
        """
        links = {"d": self._d, "a": self._a, "c": self._c, "b": self._b}
        vals = sorted(links.values())
        s, p, q, l = vals
        gap = (s + l) - (p + q)
        if abs(gap) <= 1e-12 * (s + l):
            return "change-point"
        if gap > 0:
            return "triple-rocker"
        shortest = min(links, key=links.get)
        return {"d": "double-crank", "a": "crank-rocker", "c": "rocker-crank",
                "b": "double-rocker"}[shortest]

    def limit_positions(self) -> np.ndarray:
        r"""Crank angles ``t2`` where the input link stops (folds in ``lam``).

        Coupler and rocker are aligned when the distance ``|A O4|`` reaches
        ``b + c`` or ``|b - c|``; with ``|A O4|^2 = a^2 + d^2 - 2 a d cos t2``,

        .. math::

            \cos t_2 = \frac{a^2 + d^2 - (b + c)^2}{2 a d}, \qquad
            \cos t_2 = \frac{a^2 + d^2 - (b - c)^2}{2 a d},

        each giving the two angles ``+- arccos(...)`` when its value lies in
        ``(-1, 1)``.

        Returns
        -------
        ndarray
            Sorted angles in ``(-pi, pi]`` (empty for a crank that turns fully).
        """
        a, b, c, d = self._a, self._b, self._c, self._d
        out = []
        for e in (b + c, abs(b - c)):
            cs = (a * a + d * d - e * e) / (2.0 * a * d)
            if -1.0 < cs < 1.0:
                t = float(np.arccos(cs))
                out += [t, -t]
        return np.sort(np.array(out))

    def toggle_positions(self) -> np.ndarray:
        r"""Crank angles ``t2`` where crank and coupler align (rocker-driven toggles).

        Extended (``t3 = t2``), the rocker tip is ``B = (a + b) e^{i t2}``;
        folded (``t3 = t2 + pi``), ``B = (a - b) e^{i t2}``; with ``|B - O4| = c``:

        .. math::

            \cos t_2 = \frac{(a + b)^2 + d^2 - c^2}{2 (a + b) d}, \qquad
            \cos t_2 = \frac{(a - b)^2 + d^2 - c^2}{2 (a - b) d}\quad(a \ne b),

        each giving ``+- arccos(...)`` when its value lies in ``(-1, 1)``. These
        are the parallel singularities when the rocker drives
        (``det [R_t3 R_t2] = a b sin(t2 - t3) = 0``).

        Returns
        -------
        ndarray
            Sorted angles in ``(-pi, pi]``.
        """
        a, b, c, d = self._a, self._b, self._c, self._d
        out = []
        for e in (a + b, a - b):
            if e == 0.0:
                continue
            cs = (e * e + d * d - c * c) / (2.0 * e * d)
            if -1.0 < cs < 1.0:
                t = float(np.arccos(cs))
                out += [t, -t]
        return np.sort(np.array(out))

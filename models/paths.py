"""End-effector paths ``lam -> X(lam) = (x, y, z)``.

A :class:`Path` prescribes the Cartesian position of the end-effector point
(for the 3-US, the platform centroid G) as a function of the continuation
parameter ``lam``. The standard paths are lines and circles in the cylindrical
coordinates ``(rho, phi, z)`` about the base axis ``(O, z)`` of the seed paper,

    x = rho cos(phi),   y = rho sin(phi),   z = z,

with one of ``rho``, ``phi``, ``z`` continued and the other two fixed:

=================  ============  =====================================
constructor        ``lam``       fixed parameters
=================  ============  =====================================
:func:`vertical`   ``z``         ``rho``, ``phi``
:func:`circle`     ``phi``       ``rho``, ``z``
:func:`radial`     ``rho``       ``phi``, ``z``
=================  ============  =====================================

Path functions are written with operators and numpy ufuncs only, so
:meth:`Path.point` works on floats, Taylor series and tracers alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .base import check_real, format_params
from ..errors import InputError

__all__ = ["Path", "vertical", "circle", "radial"]


# --- the path functions of the standard paths (picklable, compared by value) ---------
@dataclass(frozen=True)
class _Vertical:
    x: float
    y: float

    def __call__(self, lam):
        return (self.x, self.y, lam)


@dataclass(frozen=True)
class _Circle:
    rho: float
    z: float

    def __call__(self, lam):
        return (self.rho * np.cos(lam), self.rho * np.sin(lam), self.z)


@dataclass(frozen=True)
class _Radial:
    cos_phi: float
    sin_phi: float
    z: float

    def __call__(self, lam):
        return (lam * self.cos_phi, lam * self.sin_phi, self.z)


_TEXT = {
    "vertical": "x = rho cos(phi), y = rho sin(phi) fixed, z = lam",
    "circle": "x = rho cos(lam), y = rho sin(lam), z fixed (lam = phi)",
    "radial": "x = lam cos(phi), y = lam sin(phi), z fixed (lam = rho)",
}


@dataclass(frozen=True)
class Path:
    """A prescribed end-effector path ``lam -> (x, y, z)``.

    Parameters
    ----------
    name : str
        Kind of path (``"vertical"``, ``"circle"``, ``"radial"`` or a user name).
    lam_name : str
        Name of the continuation parameter (``"z"``, ``"phi"``, ``"rho"``, ...).
    func : callable
        ``func(lam) -> (x, y, z)``, written with operators and numpy ufuncs.
    params : dict
        The fixed parameters of the path, for the record (copied).
    lam_period : float or None
        Period of the path in ``lam`` (``2 pi`` for a full circle; ``None``:
        not periodic), so that points and closed branches are recognised
        modulo it, the diagram does not depend on a window covering a period
        and its points are reported in one period.

    Notes
    -----
    Use the constructors :func:`vertical`, :func:`circle`, :func:`radial` and
    :meth:`Path.from_function` rather than the class directly.

    Examples
    --------
    >>> p = circle(rho=10.0, z=10.0)
    >>> p.lam_name, p.label
    ('phi', 'circle(rho=10, z=10)')
    >>> [round(float(c), 12) for c in p.point(0.0)]
    [10.0, 0.0, 10.0]
    """

    name: str
    lam_name: str
    func: object
    params: dict = field(default_factory=dict)
    lam_period: float | None = None

    def __post_init__(self):
        if self.lam_period is not None:
            object.__setattr__(self, "lam_period", check_real("lam_period", self.lam_period,
                                                              lower=0.0, lower_open=True))
        for key in ("name", "lam_name"):
            value = getattr(self, key)
            if not isinstance(value, str) or not value:
                raise InputError(f"`{key}` must be a non-empty string, got {value!r}")
        if not callable(self.func):
            raise InputError(f"`func` must be callable lam -> (x, y, z), got {self.func!r}")
        object.__setattr__(self, "params", dict(self.params))

    def __hash__(self):
        return hash((self.name, self.lam_name, self.func, tuple(sorted(self.params.items()))))

    # --- evaluation ----------------------------------------------------------------
    def point(self, lam):
        """Prescribed position ``(x, y, z)`` of the end-effector point at ``lam``.

        Parameters
        ----------
        lam : scalar
            Float, Taylor series or tracer.

        Returns
        -------
        tuple of 3 scalars
            Constant coordinates are returned as Python floats.
        """
        X = self.func(lam)
        try:
            x, y, z = X
        except (TypeError, ValueError):
            raise InputError(f"path {self.label!r}: `func(lam)` must return 3 coordinates "
                             f"(x, y, z), got {X!r}") from None
        return (x, y, z)

    __call__ = point

    def sample(self, lam) -> np.ndarray:
        """The path at an array of float parameter values.

        Parameters
        ----------
        lam : array_like of float, shape (m,)

        Returns
        -------
        ndarray, shape (m, 3)
            Rows ``(x, y, z)``.
        """
        lam = np.asarray(lam, dtype=float)
        x, y, z = self.point(lam)
        return np.stack(np.broadcast_arrays(x, y, z), axis=-1).astype(float)

    # --- description ---------------------------------------------------------------
    @property
    def label(self) -> str:
        """Short text ``"kind(p=v, ...)"``, e.g. ``"vertical(rho=0, phi=0)"``."""
        return f"{self.name}({format_params(self.params)})"

    def describe(self) -> str:
        """One-line description of the path and of its parameter."""
        text = _TEXT.get(self.name) if isinstance(self.func, (_Vertical, _Circle, _Radial)) else None
        if text is None:
            text = f"(x, y, z) = {getattr(self.func, '__name__', type(self.func).__name__)}(lam)"
        return f"{self.label}: {text}; continuation parameter `{self.lam_name}`"

    # --- user paths ----------------------------------------------------------------
    @classmethod
    def from_function(cls, func, name: str = "custom", lam_name: str = "lam",
                      params: dict | None = None, lam_period: float | None = None) -> "Path":
        """A path from any user function ``lam -> (x, y, z)``.

        Parameters
        ----------
        func : callable
            Written with operators and numpy ufuncs so that it runs on series.
        name : str
            Label of the path.
        lam_name : str
            Name of the continuation parameter.
        params : dict, optional
            Fixed parameters to record with the problem.
        lam_period : float, optional
            Period of the path in ``lam`` (``func(lam + lam_period) = func(lam)``),
            for a closed path: the diagram then does not depend on the window
            as long as it covers a period (see :func:`continuation.explore`).
            Checked at a few parameter values.

        Returns
        -------
        Path

        Examples
        --------
        >>> import numpy as np
        >>> helix = Path.from_function(lambda t: (5 * np.cos(t), 5 * np.sin(t), 0.5 * t),
        ...                            name="helix", lam_name="t")
        >>> helix.point(0.0)[2]
        0.0
        """
        path = cls(name=name, lam_name=lam_name, func=func, params=dict(params or {}),
                   lam_period=lam_period)
        if path.lam_period is not None:
            lam = np.array([0.0, 0.37, 1.9, -2.6])
            a, b = path.sample(lam), path.sample(lam + path.lam_period)
            if not np.allclose(a, b, rtol=1e-9, atol=1e-9 * max(1.0, float(np.max(np.abs(a))))):
                raise InputError(f"`lam_period` = {path.lam_period!r} is not a period of the path "
                                 f"{name!r}: func(lam + lam_period) != func(lam)")
        return path


# --- constructors -----------------------------------------------------------------
def vertical(rho: float = 0.0, phi: float = 0.0) -> Path:
    """Vertical line ``(rho, phi, z) = (rho, phi, lam)``, ``lam = z``.

    Parameters
    ----------
    rho : float
        Distance to the base axis (O, z), finite, >= 0.
    phi : float
        Azimuth (rad), finite.

    Returns
    -------
    Path
        ``point(lam) = (rho cos(phi), rho sin(phi), lam)``.
    """
    rho = check_real("rho", rho, lower=0.0)
    phi = check_real("phi", phi)
    return Path("vertical", "z", _Vertical(rho * float(np.cos(phi)), rho * float(np.sin(phi))),
                {"rho": rho, "phi": phi})


def circle(rho: float, z: float) -> Path:
    """Horizontal circle ``(rho, phi, z) = (rho, lam, z)``, ``lam = phi``.

    Parameters
    ----------
    rho : float
        Radius about the base axis (O, z), finite, >= 0.
    z : float
        Height, finite.

    Returns
    -------
    Path
        ``point(lam) = (rho cos(lam), rho sin(lam), z)``.
    """
    rho = check_real("rho", rho, lower=0.0)
    z = check_real("z", z)
    return Path("circle", "phi", _Circle(rho, z), {"rho": rho, "z": z}, lam_period=2 * np.pi)


def radial(phi: float, z: float) -> Path:
    """Horizontal half-line ``(rho, phi, z) = (lam, phi, z)``, ``lam = rho``.

    Parameters
    ----------
    phi : float
        Azimuth (rad), finite.
    z : float
        Height, finite.

    Returns
    -------
    Path
        ``point(lam) = (lam cos(phi), lam sin(phi), z)``.
    """
    phi = check_real("phi", phi)
    z = check_real("z", z)
    return Path("radial", "rho", _Radial(float(np.cos(phi)), float(np.sin(phi)), z),
                {"phi": phi, "z": z})

"""The mechanism base class and parameter validation shared by all models.

A mechanism is described by its validated geometric parameters, the names of
its joint variables ``u`` and one function, :meth:`Mechanism.constraints`, the
closed-loop residual ``C(u, X)`` for a state ``u`` and a prescribed output point
``X``. Combined with an end-effector :class:`~models.paths.Path` ``lam -> X(lam)``
it becomes the continuation problem ``R(u, lam) = C(u, X(lam)) = 0``
(:meth:`Mechanism.problem`).

Adding a mechanism is a short subclass: set ``joint_names`` and
``param_names``, validate the parameters in ``__init__`` (with
:func:`check_real`), store them as attributes of the same names and write
``constraints`` with operators and numpy ufuncs only.
"""

from __future__ import annotations

import abc
import math
import numbers
from dataclasses import dataclass

import numpy as np
from ..errors import InputError, InputTypeError

__all__ = ["Mechanism", "Symmetry", "check_real", "format_params"]


def _show(value) -> str:
    """Text for a rejected value: numbers as they print, anything else by repr."""
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        return str(value)
    return repr(value)


def check_real(name: str, value, *, lower: float | None = None, upper: float | None = None,
               lower_open: bool = False, upper_open: bool = False,
               allowed: str | None = None) -> float:
    """Validate a finite real parameter and return it as a Python float.

    Parameters
    ----------
    name : str
        Parameter name, quoted in the error message.
    value : object
        The value to check. ``bool``, ``str``, ``None``, complex numbers, arrays,
        ``nan`` and ``inf`` are rejected.
    lower, upper : float, optional
        Bounds on the value.
    lower_open, upper_open : bool
        Whether the corresponding bound is excluded (default: included).
    allowed : str, optional
        Text describing the allowed set, replacing the one built from the
        bounds, e.g. ``"in the open interval (0, 2*pi)"``.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        Naming the parameter, what is allowed and the value received, e.g.
        ``"`rho` must be a finite number >= 0, got -1.0"``.

    Examples
    --------
    >>> check_real("R", 10, lower=0.0, lower_open=True)
    10.0
    """
    if allowed is None:
        parts = []
        if lower is not None:
            parts.append(f"{'>' if lower_open else '>='} {lower:g}")
        if upper is not None:
            parts.append(f"{'<' if upper_open else '<='} {upper:g}")
        allowed = " and ".join(parts)
    text = f"`{name}` must be a finite number{' ' + allowed if allowed else ''}, got {_show(value)}"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputError(text)
    x = float(value)
    if not np.isfinite(x):
        raise InputError(text)
    if lower is not None and (x < lower or (lower_open and x == lower)):
        raise InputError(text)
    if upper is not None and (x > upper or (upper_open and x == upper)):
        raise InputError(text)
    return x


def format_params(params) -> str:
    """Short ``"a=1, b=2.5"`` text of a parameter mapping (6 significant digits)."""
    return ", ".join(f"{k}={v:g}" if isinstance(v, numbers.Real) and not isinstance(v, bool)
                     else f"{k}={v!r}" for k, v in params.items())


@dataclass(frozen=True)
class Symmetry:
    """Symmetries of a mechanism's reachable set of the output point, declared by the model.

    The point group ``matrices`` (3 x 3 orthogonal matrices, the identity
    included) maps the reachable set onto itself; the fundamental domain is the
    sector ``phi_range[0] <= phi <= phi_range[1]`` in the azimuth of the output
    point, with ``z >= 0`` if ``z_mirror`` (the base plane ``z -> -z`` is one
    of the symmetries). Every point of space is the image of a point of the
    domain by ``len(matrices)`` elements, counted with multiplicity: a volume
    computed on the domain times :attr:`multiplicity` is the whole volume.

    Attributes
    ----------
    phi_range : (float, float)
        Azimuth sector of the fundamental domain (rad).
    z_mirror : bool
        Whether ``z -> -z`` is a symmetry (the domain is then ``z >= 0``).
    matrices : tuple of ndarray, shape (3, 3)
        The point group.
    """

    phi_range: tuple
    z_mirror: bool
    matrices: tuple

    def __post_init__(self):
        lo, hi = (float(v) for v in self.phi_range)
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi <= lo + 2 * math.pi):
            raise InputError(f"`phi_range` must be (lo, hi) with lo < hi <= lo + 2*pi, "
                             f"got {self.phi_range!r}")
        mats = tuple(np.asarray(M, dtype=float) for M in self.matrices)
        if not mats or any(M.shape != (3, 3) or not np.allclose(M @ M.T, np.eye(3), atol=1e-12)
                           for M in mats):
            raise InputError("`matrices` must be a non-empty sequence of orthogonal 3 x 3 "
                             "matrices")
        object.__setattr__(self, "phi_range", (lo, hi))
        object.__setattr__(self, "matrices", mats)

    @property
    def multiplicity(self) -> int:
        """Number of images of the fundamental domain, ``len(matrices)``."""
        return len(self.matrices)

    def images(self, X) -> np.ndarray:
        """The images ``M X`` of a point, shape ``(multiplicity, 3)``."""
        X = np.asarray(X, dtype=float)
        return np.stack([M @ X for M in self.matrices])


class _PathResidual:
    """``residual(u, lam) = mechanism.constraints(u, path.point(lam))``.

    A small callable object rather than a closure so that problems built from
    picklable mechanisms and paths can be shipped to worker processes.
    """

    def __init__(self, mechanism, path):
        self.mechanism = mechanism
        self.path = path
        self.__name__ = f"{mechanism.label()} / {path.label}"

    def __call__(self, u, lam):
        return list(self.mechanism.constraints(u, self.path.point(lam)))


class Mechanism(abc.ABC):
    """Base class of a closed-loop mechanism model.

    Subclasses define

    * ``joint_names`` : tuple of str, names of the state components ``u``
      (``n = len(joint_names)`` unknowns);
    * ``param_names`` : tuple of str, names of the geometric parameters, each
      readable as an attribute of the instance;
    * ``output_names`` : names of the output coordinates ``X`` prescribed by a
      path (default ``("x", "y", "z")``);
    * :meth:`constraints` ``(u, X) -> list of n scalars``;
    * optionally ``actuation_groups`` : tuple of tuples of joint names, the
      drivable joints grouped so that an actuation choice drives one joint of
      each group (the 3-US: one group per leg); ``None`` (default): any
      ``len(output_names)`` of the joints.

    The constraints must be written only with operators and numpy ufuncs on
    the entries of ``u`` and ``X`` (no ``math.*``, no ``float()``, no branching
    on their values), so that they run unchanged on floats, Taylor series and
    tracers.
    """

    joint_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ("x", "y", "z")
    param_names: tuple[str, ...] = ()
    actuation_groups: tuple[tuple[str, ...], ...] | None = None

    # --- description -------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of state unknowns, ``len(joint_names)``."""
        return len(self.joint_names)

    @property
    def params(self) -> dict[str, float]:
        """The geometric parameters, ``{name: value}`` in ``param_names`` order."""
        return {k: getattr(self, k) for k in self.param_names}

    def label(self) -> str:
        """Short text ``"ClassName(a=1, b=2.5)"`` (values to 6 significant digits)."""
        return f"{type(self).__name__}({format_params(self.params)})"

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}({args})"

    def __eq__(self, other):
        if type(other) is not type(self):
            return NotImplemented
        return self.params == other.params

    def __hash__(self):
        return hash((type(self).__name__, tuple(self.params.items())))

    # --- the model ---------------------------------------------------------------
    @abc.abstractmethod
    def constraints(self, u, X) -> list:
        """Closed-loop residual ``C(u, X)`` (every mechanism defines it).

        Parameters
        ----------
        u : sequence of n scalars
            State (joint variables), in ``joint_names`` order.
        X : sequence of scalars
            Prescribed output coordinates, in ``output_names`` order.

        Returns
        -------
        list of n scalars
        """

    def residual(self, u, X) -> list:
        """Alias of :meth:`constraints`."""
        return self.constraints(u, X)

    def problem(self, path):
        """The continuation problem ``R(u, lam) = constraints(u, path.point(lam))``.

        Parameters
        ----------
        path : models.paths.Path
            End-effector path ``lam -> X(lam)``.

        Returns
        -------
        continuation.Problem
            With ``n = len(joint_names)``, ``lam_name = path.lam_name``,
            ``state_names = joint_names``, ``params = {**self.params,
            **path.params}`` and ``name = "<mechanism label> / <path label>"``.
        """
        from ..continuation import Problem  # lazy: models must import without the engine

        from .paths import Path

        if not isinstance(path, Path):
            raise InputTypeError(f"`path` must be a models.Path, got {type(path).__name__}")
        if self.n < 1:
            raise InputTypeError(f"{type(self).__name__} defines no `joint_names`")
        residual = _PathResidual(self, path)
        periods = list(self.joint_periods()) + [path.lam_period]
        return Problem(residual, self.n, lam_name=path.lam_name, state_names=self.joint_names,
                       params={**self.params, **path.params}, name=residual.__name__,
                       periods=periods)

    def lam_bounds(self, path):
        """Bounds of the path parameter outside which the mechanism cannot be on ``path``.

        Subclasses that know their reach return ``(lo, hi)`` (e.g. the 3-US:
        ``|z| <= L`` on a vertical path); the default knows nothing and returns
        ``None``.

        Parameters
        ----------
        path : models.paths.Path

        Returns
        -------
        (float, float) or None
        """
        return None

    def default_lam_range(self, path, margin: float = math.sqrt(2.0)):
        """The default window of the path parameter, scaled with the mechanism.

        On a periodic path (``path.lam_period``) one period ``(0, period)``;
        otherwise the bounds of :meth:`lam_bounds` widened about their middle by
        the factor ``margin`` (so that the turning points at the reach lie
        inside the window); ``None`` when the bounds are unknown.

        Parameters
        ----------
        path : models.paths.Path
        margin : float
            Widening factor, >= 1 (default ``sqrt(2)``: for the 3-US of the
            seed paper, R = 10 and alpha = 90 deg, the vertical window is
            ``[-20, 20]`` around the reach ``|z| <= L = 10 sqrt(2)``).

        Returns
        -------
        (float, float) or None

        Examples
        --------
        >>> from flexkin.models import ThreeUS, vertical
        >>> [round(x, 9) for x in ThreeUS(R=20.0).default_lam_range(vertical())]
        [-40.0, 40.0]
        """
        margin = check_real("margin", margin, lower=1.0)
        if path.lam_period is not None:
            return (0.0, float(path.lam_period))
        bounds = self.lam_bounds(path)
        if bounds is None:
            return None
        lo, hi = (float(b) for b in bounds)
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * margin
        return (mid - half, mid + half)

    def symmetry(self) -> Symmetry | None:
        """The symmetries of the reachable set of the output point (:class:`Symmetry`).

        The default declares none (``None``): a workspace computation then needs
        the full domain from its caller.
        """
        return None

    def joint_periods(self) -> tuple:
        """Period of each joint variable (``2 pi`` for revolute joints, ``None`` for
        prismatic ones). The default takes every joint as revolute."""
        return (2 * np.pi,) * self.n

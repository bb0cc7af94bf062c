r"""The Bratu problems in one and two dimensions: test problems with hundreds to thousands of unknowns.

``Delta u + lam exp(u) = 0`` with ``u = 0`` on the boundary: on ``(0, 1)``
(:class:`Bratu1D`, ``u'' + lam e^u = 0``, second differences on ``n`` interior
points) and on the unit square (:class:`Bratu2D`, the 5-point stencil on
``N x N`` interior points, ``n = N^2`` unknowns). From ``u = 0, lam = 0`` the
branch of minimal solutions rises to a fold (a limit point in ``lam``) and
returns along the upper branch towards ``lam -> 0``, ``u -> infinity``.

The discrete problem
--------------------
With the grid step ``h = 1 / (n + 1)`` (1-D) or ``h = 1 / (N + 1)`` (2-D) the
residual is the equation multiplied by ``h^2``,

.. math::

    R(u, \lambda) = L u + h^2 \lambda e^{u}, \qquad
    (L u)_i = u_{i-1} - 2 u_i + u_{i+1} \quad\text{(1-D)}, \qquad
    (L u)_{ij} = u_{i-1,j} + u_{i+1,j} + u_{i,j-1} + u_{i,j+1} - 4 u_{ij} \quad\text{(2-D)},

(zero boundary values), so that its entries stay of order one and its rounding
floor does not grow as ``h -> 0`` (the unscaled ``L u / h^2`` has entries
``~ 1 / h^2``). The scaling changes neither the solutions nor the fold. The 2-D
unknowns are the grid values in row-major order, ``u[i * N + j] = u(x_i, y_j)``.

Three ways of writing the same residual (``form``), for the benchmarks and for
users who want to see what each costs:

* ``"stencil"`` (default): array code, ``np.diff(np.pad(u, 1), 2)`` in 1-D,
  four shifted slices of ``np.pad(u.reshape(N, N), 1)`` in 2-D;
* ``"matrix"``: the Laplacian as a constant ``scipy.sparse`` CSR matrix ``L``,
  ``u @ L.T`` (the form the tape accepts for a sparse matrix);
* ``"loop"``: scalar code, a Python loop over ``u[i]`` (``u[i * N + j]``).

Continuum fold values
---------------------
1-D: the exact solutions are ``u(x) = 2 ln(cosh(t) / cosh(2 t (x - 1/2)))``
with ``lam = 8 t^2 / cosh^2 t``; ``lam`` is largest where ``t tanh t = 1``,
i.e. ``t = a`` the fixed point of ``coth`` (``a = 1.19967864...``), hence
``lam_c = 8 (a^2 - 1) = 3.513830719125161`` (Bratu 1914; the closed form as in
J. P. Boyd, "One-point pseudospectral collocation for the one-dimensional Bratu
equation", *Appl. Math. Comput.* 217 (2011) 5553-5565, and many others;
:meth:`Bratu1D.continuum_fold` returns the value, the tests recompute it from
``a = coth a``).

2-D: no closed form; ``lam_c = 6.80812442`` is the value computed by Chebyshev
spectral methods (J. P. Boyd, "An analytical and numerical study of the
two-dimensional Bratu equation", *J. Sci. Comput.* 1 (1986) 183-206; quoted
again e.g. by J. Karkowski, "Numerical experiments with the Bratu equation in
one, two and three dimensions", *Comp. Appl. Math.* 32 (2013) 231-244). The
tests check it independently: the Richardson extrapolation of this module's
discrete folds for ``N = 50, 100`` agrees with it to the tolerance stated there.

The independent fold
--------------------
:meth:`Bratu1D.extended_fold` / :meth:`Bratu2D.extended_fold` solve the
extended system of the fold

.. math::

    R(u, \lambda) = 0, \qquad R_u(u, \lambda)\, v = 0, \qquad l^T v - 1 = 0

for ``(u, v, lam)`` (``2 n + 1`` unknowns) by Newton's method with the exact
sparse Jacobian and SuperLU (:func:`scipy.sparse.linalg.splu`), started from the
continuum fold shape; no flexkin continuation code is involved, so it is the
reference the engine's folds are compared with.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from ..errors import ConvergenceError, InputError, InputTypeError

__all__ = ["Bratu1D", "Bratu2D"]

_FORMS = ("stencil", "matrix", "loop")

#: lam_c of u'' + lam e^u = 0 on (0, 1), u(0) = u(1) = 0: 8 (a^2 - 1), a = coth a.
BRATU1D_FOLD = 3.513830719125161
#: lam_c of Delta u + lam e^u = 0 on the unit square, zero Dirichlet (Boyd 1986).
BRATU2D_FOLD = 6.80812442


def _check_size(name: str, value, limit: int = 10 ** 8) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1 \
            or value > limit:
        raise InputError(f"`{name}` must be an integer in [1, {limit}], got {value!r}")
    return int(value)


def _check_form(form) -> str:
    if not isinstance(form, str):
        raise InputTypeError(f"`form` must be a string, one of {_FORMS}, got {form!r}")
    if form not in _FORMS:
        raise InputError(f"`form` must be one of {_FORMS}, got {form!r}")
    return form


def _laplacian_1d(n: int):
    """The scaled second-difference matrix ``L`` (tridiagonal 1, -2, 1), CSR, shape (n, n)."""
    import scipy.sparse as sp

    return sp.diags([np.ones(n - 1), -2.0 * np.ones(n), np.ones(n - 1)], [-1, 0, 1],
                    shape=(n, n), format="csr")


def _laplacian_2d(N: int):
    """The scaled 5-point matrix ``L`` on N x N row-major grid values, CSR, shape (N^2, N^2)."""
    import scipy.sparse as sp

    T = _laplacian_1d(N)
    eye = sp.identity(N, format="csr")
    return (sp.kron(T, eye) + sp.kron(eye, T)).tocsr()


class _Bratu1DResidual:
    """``R(u, lam) = L u + h^2 lam e^u`` in 1-D (picklable)."""

    def __init__(self, n: int, form: str):
        self.n, self.form = n, form
        self.h2 = 1.0 / (n + 1) ** 2
        self.L = _laplacian_1d(n) if form == "matrix" else None
        self.__name__ = f"bratu1d_{form}"

    def __call__(self, u, lam):
        if self.form == "stencil":
            return np.diff(np.pad(u, 1), 2) + (self.h2 * lam) * np.exp(u)
        if self.form == "matrix":
            return u @ self.L.T + (self.h2 * lam) * np.exp(u)
        n, c = self.n, self.h2 * lam
        out = []
        for i in range(n):
            left = u[i - 1] if i > 0 else 0.0
            right = u[i + 1] if i < n - 1 else 0.0
            out.append(left - 2.0 * u[i] + right + c * np.exp(u[i]))
        return out


class _Bratu2DResidual:
    """``R(u, lam) = L u + h^2 lam e^u`` on the N x N grid (picklable)."""

    def __init__(self, N: int, form: str):
        self.N, self.form = N, form
        self.h2 = 1.0 / (N + 1) ** 2
        self.L = _laplacian_2d(N) if form == "matrix" else None
        self.__name__ = f"bratu2d_{form}"

    def __call__(self, u, lam):
        N = self.N
        if self.form == "stencil":
            U = u.reshape(N, N)
            P = np.pad(U, 1)
            lap = P[:-2, 1:-1] + P[2:, 1:-1] + P[1:-1, :-2] + P[1:-1, 2:] - 4.0 * U
            return lap.reshape(N * N) + (self.h2 * lam) * np.exp(u)
        if self.form == "matrix":
            return u @ self.L.T + (self.h2 * lam) * np.exp(u)
        c = self.h2 * lam
        out = []
        for i in range(N):
            for j in range(N):
                k = i * N + j
                s = -4.0 * u[k]
                if i > 0:
                    s = s + u[k - N]
                if i < N - 1:
                    s = s + u[k + N]
                if j > 0:
                    s = s + u[k - 1]
                if j < N - 1:
                    s = s + u[k + 1]
                out.append(s + c * np.exp(u[k]))
        return out


def _extended_newton(L, h2: float, u, v, lam: float, *, tol: float, maxiter: int, where: str,
                     permc_spec: str):
    """Newton's method on ``[L u + h2 lam e^u; (L + h2 lam diag e^u) v; l^T v - 1] = 0``.

    ``l`` is the start ``v`` scaled to unit length. The iteration stops one
    iteration after the max-norm of the extended residual first falls below
    ``tol`` (that last, quadratically convergent, iteration takes ``lam`` to
    rounding). Each linear system is solved by SuperLU with the
    column ordering ``permc_spec`` and threshold partial pivoting
    (:func:`scipy.sparse.linalg.splu`). Returns
    ``(u, lam, v)``, ``v`` of unit Euclidean norm with positive sum.
    """
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    n = L.shape[0]
    ell = v / np.linalg.norm(v)
    v = ell.copy()
    zero_row = sp.csr_matrix((1, n))
    # unknowns and equations interleaved, (u_1, v_1, u_2, v_2, ..., lam): the block
    # [[J, 0], [B, J]] becomes banded (bandwidth 2 in 1-D), the border last
    order = np.empty(2 * n + 1, dtype=np.intp)
    order[0:2 * n:2] = np.arange(n)
    order[1:2 * n:2] = n + np.arange(n)
    order[-1] = 2 * n
    step = np.inf
    polish = 0
    for it in range(maxiter + 1):
        e = np.exp(u)
        J = (L + sp.diags(h2 * lam * e)).tocsr()
        G = np.concatenate([L @ u + h2 * lam * e, J @ v, [ell @ v - 1.0]])
        gmax = float(np.max(np.abs(G)))
        if not np.isfinite(gmax):
            raise ConvergenceError(where, gmax, it, step, reason="diverged (not finite)")
        if gmax <= tol:  # one more (quadratically convergent) iteration takes lam to rounding
            polish += 1
            if polish > 1:
                break
        if it == maxiter:
            raise ConvergenceError(where, gmax, it, step)
        M = sp.bmat([[J, None, sp.csr_matrix((h2 * e)[:, None])],
                     [sp.diags(h2 * lam * e * v), J, sp.csr_matrix((h2 * e * v)[:, None])],
                     [zero_row, sp.csr_matrix(ell[None, :]), None]], format="csr")
        d = np.empty(2 * n + 1)
        d[order] = splu(M[order][:, order].tocsc(), permc_spec=permc_spec,
                        diag_pivot_thresh=0.01).solve(-G[order])
        if not np.all(np.isfinite(d)):
            raise ConvergenceError(where, gmax, it + 1, np.inf, reason="hit a singular matrix")
        u = u + d[:n]
        v = v + d[n:2 * n]
        lam = lam + float(d[-1])
        step = float(np.max(np.abs(d)))
    v = v / np.linalg.norm(v)
    if v.sum() < 0:
        v = -v
    return u, float(lam), v


@dataclass(frozen=True)
class Bratu1D:
    r"""The 1-D Bratu problem ``u'' + lam e^u = 0`` on (0, 1), ``u(0) = u(1) = 0``.

    Second differences on ``n`` interior points ``x_i = i h``, ``h = 1 / (n + 1)``;
    the residual is the equation times ``h^2`` (see the module notes).

    Parameters
    ----------
    n : int
        Number of interior grid points (unknowns), 1 ... 10^8.
    form : {"stencil", "matrix", "loop"}
        How the residual is written: array code (``np.diff(np.pad(u, 1), 2)``,
        the default), a ``scipy.sparse`` Laplacian (``u @ L.T``), or a scalar
        Python loop over ``u[i]``. The same function in each case.

    Examples
    --------
    >>> b = Bratu1D(20)
    >>> p = b.problem()
    >>> p.n, p.lam_name
    (20, 'lam')
    >>> u, lam, v = b.extended_fold()
    >>> abs(lam - Bratu1D.continuum_fold()) < 5e-3
    True
    """

    n: int = 100
    form: str = "stencil"

    def __post_init__(self):
        object.__setattr__(self, "n", _check_size("n", self.n))
        object.__setattr__(self, "form", _check_form(self.form))

    @property
    def h(self) -> float:
        """Grid step ``1 / (n + 1)``."""
        return 1.0 / (self.n + 1)

    def grid(self) -> np.ndarray:
        """The interior grid points ``x_i = i h``, shape (n,)."""
        return np.arange(1, self.n + 1) * self.h

    def laplacian(self):
        """The scaled second-difference matrix ``L`` (``h^2`` times ``d^2/dx^2``), CSR (n, n)."""
        return _laplacian_1d(self.n)

    @staticmethod
    def continuum_fold() -> float:
        """``lam_c = 8 (a^2 - 1)``, ``a = coth a``: 3.513830719125161 (see the module notes)."""
        return BRATU1D_FOLD

    def problem(self, **kw):
        """The continuation problem ``R(u, lam) = 0``.

        Parameters
        ----------
        **kw
            Passed to :class:`continuation.Problem` (e.g. ``lam_name``, or the
            engine's options such as ``jacobian=`` where they exist).

        Returns
        -------
        continuation.Problem
            ``n`` unknowns ``u1 .. un`` (the grid values), parameter ``"lam"``.
        """
        from ..continuation import Problem  # (lazily: importing models stays light)

        kw.setdefault("lam_name", "lam")
        kw.setdefault("state_names", [f"u{i + 1}" for i in range(self.n)])
        kw.setdefault("params", {"n": self.n, "form": self.form})
        kw.setdefault("name", f"bratu1d(n={self.n})")
        return Problem(_Bratu1DResidual(self.n, self.form), self.n, **kw)

    def extended_fold(self, *, tol: float = 1e-12, maxiter: int = 30) -> tuple:
        """The discrete fold by Newton's method on the extended system (no flexkin engine).

        Solves ``[R; R_u v; l^T v - 1] = 0`` for ``(u, v, lam)`` with the exact
        sparse Jacobian and SuperLU (:func:`scipy.sparse.linalg.splu`), started from the
        continuum fold ``u = 2 ln(cosh a / cosh(2 a (x - 1/2)))``, ``lam = lam_c``,
        ``v = l = sin(pi x)`` normalised.

        Parameters
        ----------
        tol : float
            Threshold on the max-norm of the extended residual (of
            ``R = L u + h^2 lam e^u``, entries of order one); one more Newton
            iteration follows the first iterate below it.
        maxiter : int
            Newton iterations before :class:`~flexkin.errors.ConvergenceError`.

        Returns
        -------
        u : (n,) ndarray
        lam : float
        v : (n,) ndarray
            The null vector of ``R_u`` at the fold, unit length, positive sum.
        """
        from scipy.optimize import brentq

        a = brentq(lambda t: t * math.tanh(t) - 1.0, 1.0, 1.5, xtol=1e-15)
        x = self.grid()
        u0 = 2.0 * np.log(math.cosh(a) / np.cosh(2.0 * a * (x - 0.5)))
        return _extended_newton(self.laplacian(), self.h ** 2, u0, np.sin(np.pi * x),
                                self.continuum_fold(), tol=tol, maxiter=maxiter,
                                where=f"Bratu1D(n={self.n}).extended_fold",
                                permc_spec="NATURAL")


@dataclass(frozen=True)
class Bratu2D:
    r"""The 2-D Bratu problem ``Delta u + lam e^u = 0`` on the unit square, ``u = 0`` on its boundary.

    The 5-point stencil on the ``N x N`` interior points ``(x_i, y_j) = (i h, j h)``,
    ``h = 1 / (N + 1)``; ``n = N^2`` unknowns in row-major order
    (``u[i * N + j]``); the residual is the equation times ``h^2``.

    Parameters
    ----------
    N : int
        Interior points per side, 1 ... 10^4.
    form : {"stencil", "matrix", "loop"}
        As for :class:`Bratu1D` (the stencil: four shifted slices of
        ``np.pad(u.reshape(N, N), 1)``).

    Examples
    --------
    >>> b = Bratu2D(8)
    >>> b.n, b.problem().n
    (64, 64)
    """

    N: int = 10
    form: str = "stencil"

    def __post_init__(self):
        object.__setattr__(self, "N", _check_size("N", self.N, 10 ** 4))
        object.__setattr__(self, "form", _check_form(self.form))

    @property
    def n(self) -> int:
        """Number of unknowns ``N^2``."""
        return self.N * self.N

    @property
    def h(self) -> float:
        """Grid step ``1 / (N + 1)``."""
        return 1.0 / (self.N + 1)

    def grid(self) -> tuple:
        """``(X, Y)``, each (n,): the coordinates of the unknowns in row-major order."""
        x = np.arange(1, self.N + 1) * self.h
        X, Y = np.meshgrid(x, x, indexing="ij")
        return X.reshape(-1), Y.reshape(-1)

    def laplacian(self):
        """The scaled 5-point matrix ``L`` (``h^2`` times the Laplacian), CSR (n, n)."""
        return _laplacian_2d(self.N)

    @staticmethod
    def continuum_fold() -> float:
        """``lam_c = 6.80812442`` (Boyd 1986, see the module notes)."""
        return BRATU2D_FOLD

    def problem(self, **kw):
        """The continuation problem ``R(u, lam) = 0`` (``**kw`` as :meth:`Bratu1D.problem`).

        Returns
        -------
        continuation.Problem
            ``n = N^2`` unknowns ``u(i,j)``, parameter ``"lam"``.
        """
        from ..continuation import Problem

        N = self.N
        kw.setdefault("lam_name", "lam")
        kw.setdefault("state_names", [f"u({i + 1},{j + 1})" for i in range(N) for j in range(N)])
        kw.setdefault("params", {"N": N, "form": self.form})
        kw.setdefault("name", f"bratu2d(N={N})")
        return Problem(_Bratu2DResidual(N, self.form), self.n, **kw)

    def extended_fold(self, *, tol: float = 1e-12, maxiter: int = 30) -> tuple:
        """The discrete fold by Newton's method on the extended system (no flexkin engine).

        As :meth:`Bratu1D.extended_fold`, started from
        ``u = 1.39 sin(pi x) sin(pi y)`` (the continuum fold's peak is about 1.39),
        ``lam = 6.81``, ``v = l = sin(pi x) sin(pi y)`` normalised.

        Returns
        -------
        u : (n,) ndarray
        lam : float
        v : (n,) ndarray
        """
        X, Y = self.grid()
        shape = np.sin(np.pi * X) * np.sin(np.pi * Y)
        return _extended_newton(self.laplacian(), self.h ** 2, 1.39 * shape, shape,
                                self.continuum_fold(), tol=tol, maxiter=maxiter,
                                where=f"Bratu2D(N={self.N}).extended_fold",
                                permc_spec="MMD_AT_PLUS_A")

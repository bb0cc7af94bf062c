"""Residuals written with numpy array code (slices, np.concatenate, np.pad, A @ u, ...).

The same residual -- the 1-D Bratu problem ``u'' + lam exp(u) = 0``, ``u(0) = u(1) = 0``,
second differences on ``n = 10`` interior points -- is written in every supported style.
Each style must

* give the same values on plain floats as a closed form (``A u + lam exp(u)``, ``A`` the
  tridiagonal second-difference matrix), to 1e-12;
* run unchanged on eager :class:`Taylor` arrays and on tracers (through :class:`Problem`),
  with the same Taylor coefficients (to 1e-12) as the tape of the explicit loop;
* give the same branch from ``u = 0, lam = 0``: the fold at the same ``lam`` (to 1e-10),
  which matches an independent solve of the extended system ``[R; J v; v.v - 1] = 0`` by
  ``scipy.optimize.fsolve`` (``J = A + lam diag(exp(u))`` in closed form) to 1e-10.

Property tests (hypothesis): every supported structural/linear numpy function applied to an
array of series gives the coefficients of the function applied coefficient by coefficient
(they are linear), on Taylor arrays and on traced tapes, exactly up to rounding (1e-13
relative); unsupported functions raise an error that names the function.
"""

from __future__ import annotations

import doctest
import pickle

import numpy as np
import pytest
import scipy.optimize
import scipy.sparse
import scipy.special
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexkin.continuation import Problem, Taylor, continue_branch, trace
from flexkin.continuation.tape import SUPPORTED_NAMES, SeriesArray, UnsupportedFunctionError
from flexkin.continuation.dual import jvp_tape
from flexkin.continuation.singular import SingularCurveProblem
from flexkin.continuation.taylor import coefficients
from flexkin.errors import InputTypeError

N = 10
H = 1.0 / (N + 1)
A = (np.diag(-2.0 * np.ones(N)) + np.diag(np.ones(N - 1), 1) + np.diag(np.ones(N - 1), -1)) / H**2
IDX = np.arange(N)
FOLD_LAM = 3.4986839365868  # the issue's value for n = 10 (checked against fsolve below)


# --- the same residual, in every supported style ----------------------------------------
def loop(u, lam):
    r = []
    for i in range(N):
        left = u[i - 1] if i > 0 else 0.0
        right = u[i + 1] if i < N - 1 else 0.0
        r.append((left - 2.0 * u[i] + right) / H**2 + lam * np.exp(u[i]))
    return r


def diff_pad(u, lam):
    return np.diff(np.pad(u, 1), 2) / H**2 + lam * np.exp(u)


def concatenate(u, lam):
    w = np.concatenate([[0.0], u, [0.0]])
    return (w[:-2] - 2 * w[1:-1] + w[2:]) / H**2 + lam * np.exp(u)


def hstack(u, lam):
    w = np.hstack([0.0, u, 0.0])
    return (w[:-2] - 2 * w[1:-1] + w[2:]) / H**2 + lam * np.exp(u)


def slice_assign(u, lam):
    r = np.zeros_like(u)
    r = r - 2 * u
    r[1:] = r[1:] + u[:-1]
    r[:-1] += u[1:]
    return r / H**2 + lam * np.exp(u)


def slice_assign_object(u, lam):
    r = np.empty(N, dtype=object)
    r[:] = -2 * u
    r[1:] += u[:-1]
    r[:-1] = r[:-1] + u[1:]
    for i in range(N):
        r[i] = r[i] / H**2 + lam * np.exp(u[i])
    return r


def roll_where(u, lam):
    left = np.where(IDX > 0, np.roll(u, 1), 0.0)
    right = np.where(IDX < N - 1, np.roll(u, -1), 0.0)
    return (left - 2 * u + right) / H**2 + lam * np.exp(u)


def matmul(u, lam):
    return A @ u + lam * np.exp(u)


def dot(u, lam):
    return np.dot(A, u) + lam * np.exp(u)


S_T = scipy.sparse.csr_array(A).T  # scipy.sparse: u @ A.T (A @ u is scipy's own operator)


def sparse_matmul(u, lam):
    return u @ S_T + lam * np.exp(u)


def row_sum(u, lam):
    return np.sum(A * u, axis=1) + lam * np.exp(u)


def stack_rows(u, lam):
    w = np.pad(u, 1)
    return np.stack([w[:-2], w[1:-1], w[2:]], axis=1) @ np.array([1.0, -2.0, 1.0]) / H**2 \
        + lam * np.exp(u)


STYLES = [loop, diff_pad, concatenate, hstack, slice_assign, slice_assign_object, roll_where,
          matmul, dot, sparse_matmul, row_sum, stack_rows]


def closed_form(u, lam):
    return A @ u + lam * np.exp(u)


@pytest.fixture(scope="module")
def fold_reference():
    """The fold by scipy's fsolve on ``[R(u, lam); J v; v.v - 1]`` with the closed-form
    Jacobian ``J = A + lam diag(exp(u))``, started near the fold."""
    x0 = np.concatenate([1.4 * np.sin(np.pi * (IDX + 1) * H), np.sin(np.pi * (IDX + 1) * H),
                         [3.5]])

    def F(x):
        u, v, lam = x[:N], x[N:2 * N], x[-1]
        J = A + lam * np.diag(np.exp(u))
        return np.concatenate([closed_form(u, lam), J @ v, [v @ v - 1.0]])

    x, info, ier, msg = scipy.optimize.fsolve(F, x0, xtol=1e-13, full_output=True)
    # ier 3: xtol is at the rounding level, no further improvement possible
    assert ier in (1, 3), msg
    assert np.max(np.abs(F(x))) < 1e-10
    return x[:N], x[-1]


def test_fold_reference_matches_the_issue(fold_reference):
    assert abs(fold_reference[1] - FOLD_LAM) < 1e-10


@pytest.mark.parametrize("style", STYLES, ids=lambda f: f.__name__)
def test_style_on_floats(style):
    rng = np.random.default_rng(3)
    for _ in range(3):
        u, lam = rng.normal(size=N), float(rng.normal())
        ref = closed_form(u, lam)
        got = np.asarray(style(u, lam), dtype=float)
        assert np.allclose(got, ref, rtol=1e-12, atol=1e-12 * np.max(np.abs(ref)))


@pytest.mark.parametrize("style", STYLES, ids=lambda f: f.__name__)
def test_style_on_taylor_and_tracers(style):
    """The function itself on eager Taylor arrays, and its tape (tracers), give the
    coefficients of the explicit loop's tape."""
    rng = np.random.default_rng(4)
    K = 6
    C = rng.normal(size=(K + 1, N + 1)) / np.arange(1, K + 2)[:, None]
    ref = Problem(loop, N).series(C)
    scale = np.max(np.abs(ref))
    # eager Taylor series
    u = Taylor.array(C[:, :N])
    assert isinstance(u, SeriesArray) and u.shape == (N,)
    r = style(u, Taylor(C[:, N]))
    got = coefficients(np.asarray(r, dtype=object), K)
    assert np.max(np.abs(got - ref)) <= 1e-12 * scale
    # tracers (the tape the engine runs)
    p = Problem(style, N)
    assert np.max(np.abs(p.series(C) - ref)) <= 1e-12 * scale
    # values and Jacobian against the closed form
    U = C[0]
    J = np.hstack([A + U[-1] * np.diag(np.exp(U[:N])), np.exp(U[:N])[:, None]])
    assert np.allclose(p.jacobian(U[:N], U[-1]), J, rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("style", STYLES, ids=lambda f: f.__name__)
def test_style_directional_derivative_through_duals(style):
    """jvp_tape re-traces the user residual on duals of tracers (singular curves)."""
    p = Problem(style, N)
    tape = jvp_tape(p)
    rng = np.random.default_rng(5)
    u, lam, v, dlam = rng.normal(size=N), 0.7, rng.normal(size=N), 0.3
    out = tape.values(np.concatenate([u, [lam], v, [dlam]]))
    J = A + lam * np.diag(np.exp(u))
    assert np.allclose(out[:N], closed_form(u, lam), rtol=1e-12, atol=1e-9)
    assert np.allclose(out[N:], J @ v + dlam * np.exp(u), rtol=1e-12, atol=1e-9)


@pytest.fixture(scope="module")
def branches():
    out = {}
    for style in STYLES:
        out[style.__name__] = continue_branch(Problem(style, N), np.zeros(N), 0.0,
                                              lam_range=(-1.0, 4.0), max_steps=200)
    return out


def _fold(branch):
    folds = [f for f in branch.folds if 1.0 < f.lam < 4.0]
    assert len(folds) == 1, [(f.lam, f.info) for f in branch.folds]
    return folds[0]


@pytest.mark.parametrize("style", STYLES, ids=lambda f: f.__name__)
def test_style_same_branch_and_fold(style, branches, fold_reference):
    b, ref = branches[style.__name__], branches["loop"]
    f, f_ref = _fold(b), _fold(ref)
    u_star, lam_star = fold_reference
    assert abs(f.lam - lam_star) < 1e-10
    assert abs(f.lam - f_ref.lam) < 1e-10
    assert np.max(np.abs(f.U[:N] - u_star)) < 1e-7
    # the same curve from the start to the fold
    for s in np.linspace(0.0, min(f.s, f_ref.s), 7):
        assert np.max(np.abs(b(s) - ref(s))) < 1e-8


def test_singular_curve_problem_from_an_array_residual(fold_reference):
    """The minimally extended system built from an array-style residual vanishes at the
    fold (v the null vector, mu = 0): ``base.func`` is called with a list of duals."""
    u_star, lam_star = fold_reference
    J = A + lam_star * np.diag(np.exp(u_star))
    w, V = np.linalg.eigh(J)
    v = V[:, np.argmin(np.abs(w))]
    for style in (slice_assign, diff_pad, matmul):
        sp = SingularCurveProblem(Problem(style, N), v, v)
        c = sp.c
        X = np.concatenate([u_star, v / (c @ v), [0.0]])
        assert np.max(np.abs(sp.residual(X, lam_star))) < 1e-7


# --- the functions, coefficient by coefficient ---------------------------------------------
M = 6
B = np.random.default_rng(7).normal(size=(4, M))
B[np.abs(B) < 0.5] = 0.0  # zeros in the constant matrix (they are skipped)
MASK = np.array([True, False, True, True, False, False])

# linear maps of an array x of shape (M,) (constants only zero: linear, not affine)
LINEAR = {
    "slice": lambda x: x[1:] - 2.0 * x[:-1],
    "concatenate": lambda x: np.concatenate([x[3:], [0.0], x[:3]]),
    "stack": lambda x: np.stack([x, -x]),
    "hstack": lambda x: np.hstack([x, x[::-1]]),
    "vstack": lambda x: np.vstack([x, 3.0 * x]),
    "column_stack": lambda x: np.column_stack([x, x]),
    "append": lambda x: np.append(x, x[:2]),
    "pad": lambda x: np.pad(x, (2, 1)),
    "pad_edge": lambda x: np.pad(x, 2, mode="edge"),
    "pad_wrap": lambda x: np.pad(x, 3, mode="wrap"),
    "pad_reflect": lambda x: np.pad(x, 2, mode="reflect"),
    "pad_symmetric": lambda x: np.pad(x, 2, mode="symmetric"),
    "roll": lambda x: np.roll(x, 2),
    "roll_back": lambda x: np.roll(x, -1),
    "flip": lambda x: np.flip(x),
    "diff": lambda x: np.diff(x),
    "diff2": lambda x: np.diff(x, 2),
    "sum": lambda x: np.sum(x),
    "sum_axis": lambda x: np.sum(np.reshape(x, (2, 3)), axis=0),
    "method_sum": lambda x: x.sum(),
    "cumsum": lambda x: np.cumsum(x),
    "mean": lambda x: np.mean(x),
    "matmul": lambda x: B @ x,
    "rmatmul": lambda x: x[:4] @ B,
    "dot": lambda x: np.dot(B, x),
    "dot_vector": lambda x: np.dot(B[0], x),
    "sparse_rmatmul": lambda x: x @ scipy.sparse.csr_array(B).T,
    "inner": lambda x: np.inner(B[1], x),
    "outer": lambda x: np.outer(B[:, 0], x),
    "trace": lambda x: np.trace(np.reshape(x[:4], (2, 2))),
    "where": lambda x: np.where(MASK, x, 0.0),
    "where_roll": lambda x: np.where(MASK, np.roll(x, 1), -x),
    "reshape_T": lambda x: np.transpose(np.reshape(x, (2, 3))),
    "take": lambda x: np.take(x, [0, 0, 5, 2]),
    "tile": lambda x: np.tile(x, 2),
    "repeat": lambda x: np.repeat(x, 2),
    "insert": lambda x: np.insert(x, 2, 0.0),
    "delete": lambda x: np.delete(x, [1, 3]),
    "diag": lambda x: np.diag(x),
    "split": lambda x: np.split(x, 2)[1],
    "zeros_like_assign": lambda x: _assign(x),
    "atleast": lambda x: np.atleast_2d(np.atleast_1d(x)),
    "copy_ravel": lambda x: np.ravel(np.copy(np.reshape(x, (3, 2)))),
    "squeeze": lambda x: np.squeeze(np.expand_dims(x, 0)),
    "axes": lambda x: np.swapaxes(np.moveaxis(np.reshape(x, (1, 2, 3)), 0, 2), 0, 1),
    "fliplr_ud": lambda x: np.flipud(np.fliplr(np.reshape(x, (2, 3)))),
    "array_split": lambda x: np.array_split(x, 4)[0],
    "broadcast_to": lambda x: np.broadcast_to(x, (2, M)),
    "diagonal": lambda x: np.diagonal(np.reshape(x, (2, 3))),
    "block": lambda x: np.block([[np.reshape(x[:4], (2, 2)), np.zeros((2, 1))], [x[4:5], x[:2]]]),
    "triu_tril": lambda x: np.triu(np.outer(B[:, 1], x)) - np.tril(np.outer(x[:4], B[0])),
    "average": lambda x: np.average(x, weights=np.arange(1.0, M + 1)),
    "tensordot": lambda x: np.tensordot(B, np.reshape(x, (M, 1)), axes=1),
    "kron": lambda x: np.kron(B[0, :2], x),
    "einsum": lambda x: np.einsum("ij,j->i", B, x),
    "convolve": lambda x: np.convolve(x, [1.0, -2.0, 1.0], "same"),
    "correlate": lambda x: np.correlate(x, [0.5, 0.0, 2.0], "full"),
    "deg2rad": lambda x: np.deg2rad(x) + np.radians(x[::-1]),
    "rad2deg": lambda x: np.rad2deg(x) - np.degrees(x[::-1]),
}


def _assign(x):
    r = np.zeros_like(x)
    r[1:] = r[1:] + x[:-1]
    r[::2] -= x[::2]
    return r


def _coeffwise(f, C):
    """``f`` applied to each coefficient row of ``C`` (K+1, M)."""
    return np.stack([np.asarray(f(c), dtype=float) for c in C])


def test_every_supported_function_is_exercised_here():
    src = open(__file__).read()
    missing = sorted(name for name in SUPPORTED_NAMES if f"np.{name}(" not in src)
    assert not missing


coeff_arrays = st.integers(0, 2**32 - 1).map(
    lambda seed: np.random.default_rng(seed).normal(size=(5, M)))


@pytest.mark.parametrize("name", sorted(LINEAR))
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(C=coeff_arrays)
def test_linear_functions_act_coefficientwise(name, C):
    f = LINEAR[name]
    ref = _coeffwise(f, C)
    scale = max(1.0, float(np.max(np.abs(ref))))
    # eager Taylor series
    got = coefficients(np.asarray(f(Taylor.array(C)), dtype=object), C.shape[0] - 1)
    assert got.shape == ref.shape
    assert np.max(np.abs(got - ref)) <= 1e-13 * scale
    # the traced tape
    tape = trace(lambda *x: f(np.asarray(x, dtype=object).view(SeriesArray)), M)
    got_t = tape.series(C).reshape(ref.shape)
    assert np.max(np.abs(got_t - ref)) <= 1e-13 * scale


@settings(max_examples=20, deadline=None)
@given(C=coeff_arrays)
def test_products_with_constant_matrices_skip_zeros(C):
    """A @ x records one product per nonzero (unit entries none) and equals the dense sum."""
    Bz = B.copy()
    Bz[0, 0] = 1.0
    Bz[1, 1] = -1.0
    tape = trace(lambda *x: Bz @ np.asarray(x, dtype=object).view(SeriesArray), M)
    from flexkin.continuation import _kernels as KN
    n_mulc = int(np.sum(tape.ops == KN.MULC))
    assert n_mulc == int(np.sum((Bz != 0) & (np.abs(Bz) != 1.0)))
    assert np.allclose(tape.series(C), C @ Bz.T, rtol=1e-13, atol=1e-13)


# --- what is not supported says so, naming the function --------------------------------------
UNSUPPORTED = [
    ("np.linalg.solve", lambda u, lam: np.linalg.solve(np.eye(4) + 1.0, u * lam)),
    ("np.linalg.inv", lambda u, lam: np.linalg.inv(np.outer(u, u)) @ u),
    ("np.sort", lambda u, lam: np.sort(u) - lam),
    ("np.argmax", lambda u, lam: u * np.argmax(u) - lam),
    ("np.max", lambda u, lam: u - np.max(u) * lam),
    ("np.maximum", lambda u, lam: np.maximum(u, 0.0) - lam),
    ("np.maximum.reduce", lambda u, lam: u - u.max() * lam),
    ("np.clip", lambda u, lam: np.clip(u, 0, 1) - lam),
    ("np.floor", lambda u, lam: np.floor(u) - lam),
    ("np.greater", lambda u, lam: np.where(u > 0, u, 0.0) - lam),
    ("np.gradient", lambda u, lam: np.gradient(u, 0.1) - lam),
    ("np.linspace", lambda u, lam: np.linspace(0.0, lam, 4) - u),
    ("expit (a ufunc)", lambda u, lam: scipy.special.expit(u) - lam),
    ("np.pad", lambda u, lam: np.pad(u, 1, mode="linear_ramp")[1:-1] - lam),
]


@pytest.mark.parametrize("name,f", UNSUPPORTED, ids=[u[0] for u in UNSUPPORTED])
def test_unsupported_functions_name_themselves(name, f):
    # on tracers (Problem) ...
    with pytest.raises(UnsupportedFunctionError) as e:
        Problem(f, 4)
    assert e.value.function == name and f"`{name}`" in str(e.value)
    assert isinstance(e.value, InputTypeError) and e.value.hint
    back = pickle.loads(pickle.dumps(e.value))  # errors cross process boundaries in studies
    assert type(back) is UnsupportedFunctionError and str(back) == str(e.value)
    # ... and on eager Taylor arrays
    C = np.random.default_rng(1).normal(size=(3, 5))
    with pytest.raises(UnsupportedFunctionError) as e:
        f(Taylor.array(C[:, :4]), Taylor(C[:, 4]))
    assert e.value.function == name


def test_unsupported_on_a_scalar_series_names_the_function():
    with pytest.raises(UnsupportedFunctionError, match="np.sort"):
        Problem(lambda u, lam: [np.sort(lam) + u[0]], 1)
    with pytest.raises(UnsupportedFunctionError, match="np.sign"):
        np.sign(Taylor([1.0, 2.0]))


def test_storing_series_into_a_float_array_says_how_to_create_it():
    def into_zeros(u, lam):
        r = np.zeros(3)
        r += u
        return r - lam

    def into_zeros_setitem(u, lam):
        r = np.zeros(3)
        r[:] = u
        return r - lam

    for f in (into_zeros, into_zeros_setitem):
        with pytest.raises(InputTypeError, match=r"np\.zeros_like\(u\)"):
            Problem(f, 3)


def test_sparse_matmul_operator_points_to_the_reflected_product():
    S = scipy.sparse.csr_array(np.eye(3))
    with pytest.raises(InputTypeError, match=r"u @ A\.T"):
        Problem(lambda u, lam: S @ u - lam, 3)


def test_norm_is_the_square_root_of_the_sum_of_squares():
    p = Problem(lambda u, lam: [np.linalg.norm(u[:2] - lam) - 1.0, np.linalg.norm(u) - 3.0], 2)
    u, lam = np.array([1.0, 2.0]), 0.5
    assert np.allclose(p.residual(u, lam), [np.hypot(0.5, 1.5) - 1.0, np.hypot(1.0, 2.0) - 3.0],
                       rtol=1e-14)
    with pytest.raises(UnsupportedFunctionError, match="ord=1"):
        Problem(lambda u, lam: [np.linalg.norm(u, 1) - lam], 2)


def test_scalar_residuals_keep_their_list_form():
    """A residual that treats u as a sequence of scalars (unpacking, indexing) records the
    same tape as before the arrays: unpacking, a list result, a tuple result."""
    def f(u, lam):
        x, y = u
        return [x * x + y * y - 1.0, x - lam]

    def g(u, lam):
        return (u[0] * u[0] + u[1] * u[1] - 1.0, u[0] - lam)

    for h in (f, g):
        new = Problem(h, 2).tape
        old = trace(h, 3, call=lambda x: h(list(x[:-1]), x[-1]))  # u as a list of tracers
        for a in ("ops", "ia", "ib", "ic", "pc", "out"):
            assert np.array_equal(getattr(new, a), getattr(old, a))


@settings(max_examples=10, deadline=None)
@given(C=coeff_arrays)
def test_nonlinear_array_functions_match_series_products(C):
    """np.prod, np.cumprod, np.polyval, np.cross and the like-constructors against
    products of Taylor series."""
    x = Taylor.array(C)
    p = np.prod(x[:3])
    assert np.allclose(p.coeffs, (x[0] * x[1] * x[2]).coeffs, rtol=1e-13, atol=1e-13)
    cp = np.cumprod(x[:3])
    assert np.allclose(cp[2].coeffs, p.coeffs, rtol=1e-13, atol=1e-13)
    pv = np.polyval([2.0, -1.0, 0.5], x[0])
    assert np.allclose(pv.coeffs, (2.0 * x[0] * x[0] - x[0] + 0.5).coeffs, rtol=1e-13,
                       atol=1e-13)
    c = np.cross(x[:3], x[3:])
    ref = [x[1] * x[5] - x[2] * x[4], x[2] * x[3] - x[0] * x[5], x[0] * x[4] - x[1] * x[3]]
    for a, b in zip(c, ref):
        assert np.allclose(a.coeffs, b.coeffs, rtol=1e-13, atol=1e-13)
    for like, value in ((np.ones_like(x), 1), (np.full_like(x, 2.5), 2.5)):
        assert isinstance(like, SeriesArray) and all(e == value for e in like)
    e = np.empty_like(x)
    assert e.shape == x.shape and e.dtype == object
    assert (np.shape(x), np.ndim(x), np.size(x)) == ((M,), 1, M)


def test_docstring_examples_run():
    import flexkin.continuation.problem as problem_module
    import flexkin.continuation.taylor as taylor_module
    for mod in (problem_module, taylor_module):
        result = doctest.testmod(mod)
        assert result.attempted > 0 and result.failed == 0

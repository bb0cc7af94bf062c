"""The array-level tape (continuation.arraytape) against the scalar tape (continuation.tape).

Both trace the same residuals. The scalar tape is the independent reference:
it records one node per scalar operation and evaluates them with the dense
compiled kernels (values, dense forward-mode Jacobian, series), while the
array tape records one node per numpy operation and evaluates rows, linear
nodes and a sparse row-level Jacobian with its own kernels. Stated tolerances:
values and Jacobian entries 1e-12 relative to the largest magnitude of the
quantity compared (in practice they are bit-identical), Taylor coefficients
1e-12 relative per order (normwise over the outputs) up to order 20. The
Jacobian pattern is compared with the structural pattern of the scalar tape
computed here by propagating dependency sets through its nodes in Python.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from flexkin.continuation import TaylorDomainError, trace
from flexkin.continuation import _kernels as KN
from flexkin.continuation.arraytape import ArrayTape, trace_array
from flexkin.continuation.tape import UnsupportedFunctionError

RTOL = 1e-12
N = 9
H = 1.0 / (N + 1)
A = (np.diag(-2.0 * np.ones(N)) + np.diag(np.ones(N - 1), 1) + np.diag(np.ones(N - 1), -1)) / H**2
AS = scipy.sparse.csr_matrix(A)
IDX = np.arange(N)
G = 3                      # 2-D grid G x G
HG = 1.0 / (G + 1)


# --- residuals, each with the same call on both tapes --------------------------------------
def bratu_loop(u, lam):
    r = []
    for i in range(N):
        left = u[i - 1] if i > 0 else 0.0
        right = u[i + 1] if i < N - 1 else 0.0
        r.append((left - 2.0 * u[i] + right) / H**2 + lam * np.exp(u[i]))
    return r


def bratu_loop_assign(u, lam):
    r = np.zeros_like(u)
    for i in range(N):
        r[i] = -2.0 * u[i] / H**2 + lam * np.exp(u[i])
        if i > 0:
            r[i] = r[i] + u[i - 1] / H**2
        if i < N - 1:
            r[i] += u[i + 1] / H**2
    return r


def bratu_diff_pad(u, lam):
    return np.diff(np.pad(u, 1), 2) / H**2 + lam * np.exp(u)


def bratu_dense(u, lam):
    return A @ u + lam * np.exp(u)


def bratu_dot(u, lam):
    return np.dot(A, u) + lam * np.exp(u)


def bratu_sparse(u, lam):
    return u @ AS.T + lam * np.exp(u)


def bratu_concatenate(u, lam):
    w = np.concatenate([[0.0], u, [0.0]])
    return (w[:-2] - 2 * w[1:-1] + w[2:]) / H**2 + lam * np.exp(u)


def bratu_roll_where(u, lam):
    left = np.where(IDX > 0, np.roll(u, 1), 0.0)
    right = np.where(IDX < N - 1, np.roll(u, -1), 0.0)
    return (left - 2 * u + right) / H**2 + lam * np.exp(u)


def bratu_slices(u, lam):
    r = np.zeros_like(u)
    r = r - 2 * u
    r[1:] = r[1:] + u[:-1]
    r[:-1] += u[1:]
    return r / H**2 + lam * np.exp(u)


def bratu_hstack(u, lam):
    w = np.hstack([0.0, u, 0.0])
    return (w[:-2] - 2 * w[1:-1] + w[2:]) / H**2 + lam * np.exp(u)


def bratu_row_sum(u, lam):
    return np.sum(A * u, axis=1) + lam * np.exp(u)


def bratu_stack_rows(u, lam):
    w = np.pad(u, 1)
    return np.stack([w[:-2], w[1:-1], w[2:]], axis=1) @ np.array([1.0, -2.0, 1.0]) / H**2 \
        + lam * np.exp(u)


def bratu_2d(u, lam):
    U = np.pad(u.reshape(G, G), 1)
    lap = (U[:-2, 1:-1] + U[2:, 1:-1] + U[1:-1, :-2] + U[1:-1, 2:] - 4 * U[1:-1, 1:-1]) / HG**2
    return (lap + lam * np.exp(U[1:-1, 1:-1])).ravel()


D1 = (np.diag(-2.0 * np.ones(G)) + np.diag(np.ones(G - 1), 1) + np.diag(np.ones(G - 1), -1)) / HG**2


def bratu_2d_matrices(u, lam):
    U = u.reshape(G, G)
    return (D1 @ U + U @ D1.T + lam * np.exp(U)).ravel()


WEIGHTS = np.linspace(0.5, 2.0, N)


def mixture(u, lam):
    a = np.sin(u) * np.cos(lam * u) + np.tanh(u - lam) + np.arctan(WEIGHTS * u)
    b = np.sqrt(2.0 + u**2) + np.log1p(u * u) - np.expm1(0.3 * u) + np.cbrt(u + 3.0)
    c = np.sinh(0.5 * u) * np.cosh(lam) + np.hypot(u, 1.0) + np.arctan2(u, lam + 2.0)
    d = (1.0 + u) ** 2.5 / (3.0 + lam) + 1.0 / (4.0 + u) + np.reciprocal(2.0 + u ** 2)
    e = np.arcsin(0.3 * u) + np.arccos(0.2 * u) + np.tan(0.4 * u) + np.abs(u + 5.0)
    s = np.sum(u * WEIGHTS) + np.mean(u ** 3) - np.linalg.norm(u + 1.0)
    return a + b - c * d + e + s * lam + np.cumsum(u) - u @ AS.T + np.log10(3.0 + u)


def sums_2d(u, lam):
    U = u.reshape(G, G)
    rows = np.sum(U * U, axis=1)
    cols = np.mean(np.exp(U), axis=0)
    return np.concatenate([rows + lam * cols, np.ravel(U.T)[:G * G - 2 * G] * lam])


def three_us_residual():
    from flexkin.models import ThreeUS
    from flexkin.models.paths import vertical
    return ThreeUS().problem(vertical()).func.residual


CASES = {f.__name__: (f, N) for f in (
    bratu_loop, bratu_loop_assign, bratu_diff_pad, bratu_dense, bratu_dot, bratu_sparse,
    bratu_concatenate, bratu_roll_where, bratu_slices, bratu_hstack, bratu_row_sum,
    bratu_stack_rows, mixture)}
CASES.update({f.__name__: (f, G * G) for f in (bratu_2d, bratu_2d_matrices, sums_2d)})
CASES["three_us"] = (three_us_residual(), 6)


def _both(f, n):
    call = lambda x: f(x[:-1], x[-1])  # noqa: E731
    return trace_array(f, n + 1, call=call), trace(f, n + 1, call=call)


@pytest.fixture(scope="module", params=sorted(CASES))
def tapes(request):
    f, n = CASES[request.param]
    at, st_ = _both(f, n)
    return request.param, f, n, at, st_


def _point(name, n, rng):
    if name == "three_us":
        # a point of the 3-US branch from the home configuration (angles near 0)
        return np.concatenate([rng.uniform(-0.3, 0.3, n), rng.uniform(-0.5, 0.5, 1)])
    return rng.uniform(-0.5, 0.8, n + 1)


def scalar_pattern(tape):
    """Structural d out / d in of a scalar Tape: dependency sets through its nodes."""
    deps = []
    uses_b = {KN.ADD, KN.SUB, KN.MUL, KN.DIV, KN.ASIN, KN.ACOS, KN.ATAN, KN.ATAN2}
    for i in range(tape.n_nodes):
        op = int(tape.ops[i])
        if op == KN.INPUT:
            deps.append({i})
        elif op == KN.CONST:
            deps.append(set())
        else:
            s = set(deps[int(tape.ia[i])])
            if op in uses_b:
                s |= deps[int(tape.ib[i])]
            if op == KN.ATAN2:
                s |= deps[int(tape.ic[i])]
            deps.append(s)
    return [sorted(deps[int(o)]) for o in tape.out]


def _rel(a, b):
    scale = max(1.0, float(np.max(np.abs(b)))) if np.size(b) else 1.0
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) / scale if np.size(b) else 0.0


def test_values_and_float_evaluation(tapes):
    name, f, n, at, st_ = tapes
    rng = np.random.default_rng(1)
    for _ in range(3):
        x = _point(name, n, rng)
        r = at.values(x)
        assert _rel(r, st_.values(x)) <= RTOL
        assert _rel(r, np.ravel(np.asarray(f(x[:-1], x[-1]), dtype=float))) <= 1e-12


def test_pattern_is_the_scalar_tapes_structure(tapes):
    name, f, n, at, st_ = tapes
    indptr, indices = at.jac_pattern()
    assert indptr.dtype == np.int64 and indices.dtype == np.int64
    assert indptr.shape == (at.n_out + 1,)
    mine = [indices[indptr[i]:indptr[i + 1]].tolist() for i in range(at.n_out)]
    assert mine == scalar_pattern(st_)
    assert at.jac_pattern()[1] is indices  # cached


def test_jacobian_sparse_against_the_dense_scalar_jacobian(tapes):
    name, f, n, at, st_ = tapes
    rng = np.random.default_rng(2)
    indptr, indices = at.jac_pattern()
    for _ in range(3):
        x = _point(name, n, rng)
        r, data = at.jacobian_sparse(x)
        rs, Js = st_.jacobian(x)
        J = scipy.sparse.csr_matrix((data, indices, indptr), shape=(at.n_out, n + 1)).toarray()
        assert _rel(r, rs) <= RTOL
        assert _rel(J, Js) <= RTOL
        assert _rel(at.jacobian(x)[1], Js) <= RTOL


@settings(max_examples=15, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), order=st.integers(0, 20))
def test_series_against_the_scalar_tape(tapes, seed, order):
    name, f, n, at, st_ = tapes
    rng = np.random.default_rng(seed)
    C = rng.normal(size=(order + 1, n + 1)) * 0.3
    C[0] = _point(name, n, rng)
    try:
        ref = st_.series(C)
    except TaylorDomainError as e:
        with pytest.raises(TaylorDomainError) as got:
            at.series(C)
        assert got.value.operation == e.operation
        return
    mine = at.series(C)
    for k in range(order + 1):
        assert _rel(mine[k], ref[k]) <= RTOL, k


def test_sweep_builds_the_series_order_by_order(tapes):
    # the ANM recurrence: rhs(k) with input order k zero, then set_input(k, Uk):
    # the output coefficients are those of series() with the same inputs
    name, f, n, at, st_ = tapes
    rng = np.random.default_rng(5)
    K = 8
    U0 = _point(name, n, rng)
    sw = at.sweep(K)
    r0, data = sw.begin(U0)
    r_ref, data_ref = at.jacobian_sparse(U0)
    np.testing.assert_array_equal(r0, r_ref)
    np.testing.assert_array_equal(data, data_ref)
    C = np.zeros((K + 1, n + 1))
    C[0] = U0
    for k in range(1, K + 1):
        w = sw.rhs(k)
        ref = st_.series(C[:k + 1])[k]  # order-k input still zero
        assert _rel(w, ref) <= RTOL
        C[k] = rng.normal(size=n + 1) * 0.3
        sw.set_input(k, C[k])
    out = st_.series(C)
    assert _rel(sw.T[at.out].T, out) <= 1e-11


def test_to_tape_is_the_same_function(tapes):
    name, f, n, at, st_ = tapes
    tt = at.to_tape()
    rng = np.random.default_rng(7)
    C = rng.normal(size=(6, n + 1)) * 0.3
    C[0] = _point(name, n, rng)
    assert _rel(tt.series(C), st_.series(C)) <= RTOL
    assert _rel(tt.jacobian(C[0])[1], st_.jacobian(C[0])[1]) <= RTOL


# --- hypothesis: random elementwise expressions on vectors with lam broadcast ------------
UNARY = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "log": np.log,
    "sqrt": np.sqrt, "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh, "arcsin": np.arcsin,
    "arccos": np.arccos, "arctan": np.arctan, "abs": np.abs, "log10": np.log10,
    "expm1": np.expm1, "log1p": np.log1p, "cbrt": np.cbrt, "square": np.square,
    "reciprocal": np.reciprocal, "neg": lambda a: -a, "pow3": lambda a: a ** 3,
    "pow-2": lambda a: a ** -2, "pow2.5": lambda a: a ** 2.5, "addc": lambda a: a + 1.5,
    "rsubc": lambda a: 2.0 - a, "divc": lambda a: a / 4.0, "rdivc": lambda a: 3.0 / a,
    "2**a": lambda a: 2.0 ** a, "mulw": lambda a: a * WEIGHTS[:a.shape[0]] if np.ndim(
        a) else a * 0.7, "shift": lambda a: np.roll(a, 1) if np.ndim(a) else a,
    "sum": lambda a: np.sum(a) if np.ndim(a) else a,
}
BINARY = {
    "+": lambda a, b: a + b, "-": lambda a, b: a - b, "*": lambda a, b: a * b,
    "/": lambda a, b: a / b, "arctan2": np.arctan2, "hypot": np.hypot, "**": lambda a, b: a ** b,
}
leaves = st.one_of(st.just(("u",)), st.just(("lam",)),
                   st.tuples(st.just("c"), st.sampled_from([0.5, -1.25, 2.0])))
trees = st.recursive(
    leaves, lambda ch: st.one_of(st.tuples(st.just("f"), st.sampled_from(sorted(UNARY)), ch),
                                 st.tuples(st.just("g"), st.sampled_from(sorted(BINARY)), ch,
                                           ch)), max_leaves=7)


def _eval(tree, u, lam):
    if tree[0] == "u":
        return u
    if tree[0] == "lam":
        return lam
    if tree[0] == "c":
        return tree[1]
    if tree[0] == "f":
        return UNARY[tree[1]](_eval(tree[2], u, lam))
    return BINARY[tree[1]](_eval(tree[2], u, lam), _eval(tree[3], u, lam))


M = 4


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # constant subtrees on floats
@settings(max_examples=120, deadline=None)
@given(tree=trees, seed=st.integers(0, 2**32 - 1))
def test_random_expressions_agree_with_the_scalar_tape(tree, seed):
    def f(u, lam):
        return u + _eval(tree, u, lam)  # a vector output even for a scalar tree

    call = lambda x: f(x[:-1], x[-1])  # noqa: E731
    try:
        st_ = trace(f, M + 1, call=call)
    except (ZeroDivisionError, TaylorDomainError) as e:
        with pytest.raises(type(e)):
            trace_array(f, M + 1, call=call)
        return
    except TypeError:  # a constant subtree that is complex ((-1.25) ** 0.5): not a residual
        assume(False)
    at = trace_array(f, M + 1, call=call)
    rng = np.random.default_rng(seed)
    C = rng.normal(size=(9, M + 1)) * 0.25
    C[0] = rng.uniform(0.2, 0.9, M + 1)
    try:
        ref = st_.series(C)
    except TaylorDomainError as e:
        with pytest.raises(TaylorDomainError) as got:
            at.series(C)
        assert got.value.operation == e.operation
        return
    mine = at.series(C)
    for k in range(C.shape[0]):
        assert _rel(mine[k], ref[k]) <= 1e-11, k
    try:
        rs, Js = st_.jacobian(C[0])
    except TaylorDomainError as e:
        with pytest.raises(TaylorDomainError) as got:
            at.jacobian_sparse(C[0])
        assert got.value.operation == e.operation
        return
    r, J = at.jacobian(C[0])
    assert _rel(r, rs) <= RTOL and _rel(J, Js) <= 1e-11
    indptr, indices = at.jac_pattern()
    assert [indices[indptr[i]:indptr[i + 1]].tolist() for i in range(M)] == scalar_pattern(st_)


# --- domain errors ---------------------------------------------------------------------------
@pytest.mark.parametrize("f, x, operation", [
    (lambda u, lam: np.log(u) + lam, [-1.0, 0.5, 0.0], "log"),
    (lambda u, lam: np.sqrt(u) * lam, [0.3, -0.5, 1.0], "sqrt"),
    (lambda u, lam: np.arcsin(u) + lam, [0.3, 1.5, 1.0], "arcsin"),
    (lambda u, lam: np.exp(1000.0 * u) + lam, [1.0, 0.5, 1.0], "exp"),
    (lambda u, lam: 1.0 / u + lam, [1.0, 0.0, 1.0], "divide"),
    (lambda u, lam: np.hypot(u, 0.0) + lam, [0.0, 1.0, 1.0], "hypot"),
])
def test_domain_errors_name_the_function_as_the_scalar_tape(f, x, operation):
    call = lambda X: f(X[:-1], X[-1])  # noqa: E731
    at, st_ = trace_array(f, 3, call=call), trace(f, 3, call=call)
    x = np.asarray(x)

    def run(tape, method):
        if method == "series":
            return tape.series(np.stack([x, np.ones(3), np.zeros(3)]))
        if method == "sweep":  # the protocol's begin: order 0 and the Jacobian
            return tape.sweep(3).begin(x) if tape is at else tape.jacobian(x)
        return getattr(tape, method)(x)

    raised = 0
    for method in ("values", "jacobian", "series", "sweep"):
        try:
            run(st_, method)
        except TaylorDomainError as e:
            raised += 1
            with pytest.raises(TaylorDomainError) as got:
                run(at, method)
            assert got.value.operation == e.operation
            assert str(got.value) == str(e)
            if method != "series":
                assert e.operation == operation
            if method in ("values", "jacobian"):  # the converted tape names it too
                with pytest.raises(TaylorDomainError) as got:
                    run(at.to_tape(), method)
                assert str(got.value) == str(e)
        else:
            run(at, method)  # no error on the array tape either
    assert raised >= 2  # the Jacobian at least (and the sweep's begin)


def test_sweep_rhs_raises_where_a_higher_order_is_not_analytic():
    # sqrt(u^2) at u = 0: the value 0 exists, the order-1 coefficient does not
    f = lambda u, lam: np.sqrt(u * u + lam)  # noqa: E731
    at = trace_array(f, 2, call=lambda x: f(x[:-1], x[-1]))
    with pytest.raises(TaylorDomainError, match="sqrt"):
        at.sweep(4).begin(np.array([0.0, 0.0]))


# --- what the array tape records ------------------------------------------------------------
def test_array_style_is_one_node_per_operation_and_linear_in_n():
    def diff_style(u, lam):
        return np.diff(np.pad(u, 1), 2) + lam * np.exp(u)

    sizes = {}
    for n in (100, 200, 400):
        Ad = scipy.sparse.diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(n, n), format="csr")
        t1 = trace_array(diff_style, n + 1, call=lambda x: diff_style(x[:-1], x[-1]))
        t2 = trace_array(lambda u, lam: Ad @ u + lam * np.exp(u), n + 1,
                         call=lambda x: Ad @ x[:-1] + x[-1] * np.exp(x[:-1]))
        sizes[n] = (t1.n_array_nodes, t1.n_rows, t2.n_array_nodes, t2.n_rows,
                    t2.n_linear_entries)
    # the same nodes at every n; rows affine in n (each doubling of n adds twice as many)
    assert sizes[100][0] == sizes[400][0] and sizes[100][2] == sizes[400][2]
    for j in (1, 3):
        assert sizes[400][j] - sizes[200][j] == 2 * (sizes[200][j] - sizes[100][j])
    for n in (100, 200, 400):
        assert sizes[n][4] == 3 * n - 2
    # a product with a constant matrix is one linear node, its nonzeros its entries
    Ad = scipy.sparse.random(50, 50, density=0.05, random_state=3, format="csr")
    t = trace_array(lambda x: Ad @ x, 50, call=lambda x: Ad @ x)
    assert t.n_array_nodes == 2 and t.n_linear_entries == Ad.nnz


def test_sparse_matrix_on_the_left_works_and_equals_the_reflected_product():
    def left(u, lam):
        return AS @ u + lam * u

    def right(u, lam):
        return u @ AS.T + lam * u

    call_l = lambda x: left(x[:-1], x[-1])  # noqa: E731
    call_r = lambda x: right(x[:-1], x[-1])  # noqa: E731
    tl, tr = trace_array(left, N + 1, call=call_l), trace_array(right, N + 1, call=call_r)
    x = np.random.default_rng(0).normal(size=N + 1)
    np.testing.assert_array_equal(tl.values(x), tr.values(x))
    np.testing.assert_array_equal(tl.jacobian(x)[1], tr.jacobian(x)[1])


def test_slice_assignment_repoints_rows_and_copies_are_independent():
    def f(u, lam):
        r = u + 0.0          # a copy: writing into r must not change u
        r[0] = lam
        v = r[1:]            # a view: sees later writes into r
        r[1] = 2.0 * lam
        return np.concatenate([u, v])

    at = trace_array(f, 4, call=lambda x: f(x[:-1], x[-1]))
    x = np.array([1.0, 2.0, 3.0, 5.0])
    np.testing.assert_array_equal(at.values(x), [1.0, 2.0, 3.0, 10.0, 3.0])


@pytest.mark.parametrize("f, name", [
    (lambda u, lam: np.prod(u) + lam, "np.prod"),
    (lambda u, lam: np.maximum(u, 0.0) + lam, "np.maximum"),
    (lambda u, lam: np.sort(u) + lam, "np.sort"),
    (lambda u, lam: np.convolve(u, [1.0, -1.0])[:3] + lam, "np.convolve"),
    (lambda u, lam: np.multiply.accumulate(u) + lam, "np.multiply.accumulate"),
])
def test_unsupported_functions_raise_naming_themselves(f, name):
    with pytest.raises(UnsupportedFunctionError) as e:
        trace_array(f, 4, call=lambda x: f(x[:-1], x[-1]))
    assert e.value.function == name


def test_comparisons_and_float_conversion_are_refused():
    from flexkin.errors import InputTypeError
    with pytest.raises(InputTypeError):
        trace_array(lambda x: x[0] if x[1] > 0 else x[2], 3, call=lambda x: [
            x[0] if x[1] > 0 else x[2]])
    with pytest.raises(InputTypeError):
        trace_array(None, 2, call=lambda x: [float(x[0])])


def test_protocol_input_validation():
    at = trace_array(None, 3, call=lambda x: np.exp(x))
    assert isinstance(at, ArrayTape) and at.n_in == 3 and at.n_out == 3
    from flexkin.errors import InputError
    with pytest.raises(InputError):
        at.values(np.zeros(2))
    with pytest.raises(InputError):
        at.values(np.array([0.0, np.nan, 1.0]))
    sw = at.sweep(3)
    with pytest.raises(InputError):
        sw.rhs(1)  # before begin
    sw.begin(np.zeros(3))
    with pytest.raises(InputError):
        sw.rhs(2)  # order 1 not set
    with pytest.raises(InputError):
        sw.rhs(4)
    with pytest.raises(InputError):
        at.sweep(-1)


# --- Problem(tape=...) -----------------------------------------------------------------------
NB = 10
HB = 1.0 / (NB + 1)
AB = scipy.sparse.diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(NB, NB), format="csr") / HB**2


def bratu_b_diff(u, lam):
    return np.diff(np.pad(u, 1), 2) / HB**2 + lam * np.exp(u)


def bratu_b_sparse_left(u, lam):
    return AB @ u + lam * np.exp(u)   # scipy.sparse on the left: the array tape only


def bratu_b_loop(u, lam):
    r = []
    for i in range(NB):
        left = u[i - 1] if i > 0 else 0.0
        right = u[i + 1] if i < NB - 1 else 0.0
        r.append((left - 2.0 * u[i] + right) / HB**2 + lam * np.exp(u[i]))
    return r


def _one_fold(branch):
    folds = [f for f in branch.folds if 1.0 < f.lam < 4.0]
    assert len(folds) == 1, [(f.lam, f.info) for f in branch.folds]
    return folds[0]


@pytest.fixture(scope="module")
def scalar_bratu_fold():
    from flexkin.continuation import Problem, continue_branch
    p = Problem(bratu_b_diff, NB, tape="scalar", jacobian="dense")
    assert p.tape_kind == "scalar"
    return _one_fold(continue_branch(p, np.zeros(NB), 0.0, lam_range=(-1.0, 4.0),
                                     max_steps=200))


@pytest.mark.parametrize("jacobian", ["dense", "sparse"])
@pytest.mark.parametrize("f", [bratu_b_diff, bratu_b_loop, bratu_b_sparse_left],
                         ids=lambda f: f.__name__)
def test_problem_with_the_array_tape_finds_the_same_fold(f, jacobian, scalar_bratu_fold):
    from flexkin.continuation import Problem, continue_branch
    p = Problem(f, NB, tape="array", jacobian=jacobian)
    assert p.tape_kind == "array" and p.sparse == (jacobian == "sparse")
    # the sparse engine runs the array tape itself, the dense one its scalar conversion
    assert isinstance(p.tape, ArrayTape) == (jacobian == "sparse")
    fold = _one_fold(continue_branch(p, np.zeros(NB), 0.0, lam_range=(-1.0, 4.0),
                                     max_steps=200))
    assert abs(fold.lam - scalar_bratu_fold.lam) < 1e-10
    assert np.max(np.abs(fold.U - scalar_bratu_fold.U)) < 1e-7
    # the value of the fold at n = 10 (an extended-system solve, test_array_residuals)
    assert abs(fold.lam - 3.4986839365868) < 1e-10


@pytest.mark.parametrize("jacobian", ["dense", "sparse"])
def test_explore_runs_on_an_array_tape_problem(jacobian, scalar_bratu_fold):
    from flexkin.continuation import Problem, explore
    d = explore(Problem(bratu_b_diff, NB, tape="array", jacobian=jacobian), np.zeros(NB), 0.0,
                lam_range=(-1.0, 4.0))
    folds = [p for b in d.branches for p in b.branch.folds if 1.0 < p.lam < 4.0]
    assert folds and all(abs(p.lam - scalar_bratu_fold.lam) < 1e-10 for p in folds)


def test_problem_tape_option_is_validated_and_auto_follows_the_engine():
    from flexkin.continuation import Problem
    from flexkin.errors import InputError
    with pytest.raises(InputError, match="`tape` must be one of"):
        Problem(bratu_b_diff, NB, tape="fast")
    # small problems: the scalar tape, as before
    assert Problem(bratu_b_diff, NB).tape_kind == "scalar"
    assert Problem(bratu_b_diff, NB, jacobian="sparse").tape_kind == "array"
    n = 250
    h = 1.0 / (n + 1)

    def big(u, lam):
        return np.diff(np.pad(u, 1), 2) / h**2 + lam * np.exp(u)

    p = Problem(big, n)
    assert p.sparse and p.tape_kind == "array" and isinstance(p.tape, ArrayTape)
    assert Problem(big, n, jacobian="dense").tape_kind == "scalar"

    def with_prod(u, lam):  # np.prod: the scalar tape only
        return big(u, lam) + 1e-3 * np.prod(u[:2])

    q = Problem(with_prod, n)
    assert q.tape_kind == "scalar" and q.sparse
    with pytest.raises(UnsupportedFunctionError, match="np.prod"):
        Problem(with_prod, n, tape="array")
    u = np.linspace(0.0, 0.3, n)
    np.testing.assert_allclose(q.residual(u, 1.0), with_prod(u, 1.0), rtol=1e-13, atol=1e-9)
    # a dense copy of an array-tape problem runs the converted scalar tape
    d = p.with_jacobian("dense")
    assert not d.sparse and not isinstance(d.tape, ArrayTape)
    np.testing.assert_array_equal(d.residual(u, 1.0), p.residual(u, 1.0))


def test_sweep_set_input_without_rhs_or_twice_is_consistent():
    f = CASES["mixture"][0]
    at, st_ = _both(f, N)
    rng = np.random.default_rng(11)
    C = rng.normal(size=(5, N + 1)) * 0.3
    C[0] = rng.uniform(-0.5, 0.8, N + 1)
    sw = at.sweep(4)
    sw.begin(C[0])
    sw.set_input(1, rng.normal(size=N + 1))  # a first choice, replaced
    sw.set_input(1, C[1])
    sw.set_input(2, C[2])                    # no rhs(2) before
    sw.rhs(3)
    sw.set_input(3, C[3] + 1.0)
    sw.set_input(3, C[3])
    sw.set_input(4, C[4])
    assert _rel(sw.T[at.out].T, st_.series(C)) <= 1e-11
    # a second begin on the same sweep starts afresh
    sw.begin(C[0] * 0.5)
    sw.set_input(1, C[1])
    C2 = np.stack([C[0] * 0.5, C[1]])
    assert _rel(sw.T[at.out, :2].T, st_.series(C2)) <= 1e-11


def test_beam_explore_on_the_array_tape_and_the_sparse_engine():
    """The beam's pitchfork and both post-buckled branches: array tape on the sparse
    engine against the scalar tape on the dense engine."""
    from flexkin.continuation import Problem, explore
    from flexkin.models import Beam
    N = 40
    base = Beam(N=N).problem()
    arr = Problem(base.func, N, lam_name="P", tape="array", jacobian="sparse")
    assert isinstance(arr.tape, ArrayTape)
    dgs = [explore(p, np.zeros(N), 0.0, lam_range=(0.0, 4.0))
           for p in (base.with_jacobian("dense"), arr)]
    pts = [[q for q in dg.points if "bifurcation" in q.kind] for dg in dgs]
    assert len(pts[0]) == len(pts[1]) == 1
    assert pts[0][0].kind == pts[1][0].kind == "simple bifurcation"
    assert abs(pts[0][0].U[-1] - pts[1][0].U[-1]) <= 1e-10
    assert len(dgs[0].branches) == len(dgs[1].branches) == 4

    def ends(dg):
        return sorted((round(float(b.branch.segments[-1].end[-1]), 8),
                       round(float(b.branch.segments[-1].end[-2]), 6)) for b in dg.branches)
    assert ends(dgs[0]) == ends(dgs[1])


# --- every numpy function of the array tape, against the scalar tape ---------------------------
W4 = np.array([0.5, -1.0, 2.0, 0.25])
FUNCTIONS = {
    "reshape_transpose": lambda u, lam: np.transpose(np.reshape(u, (2, 3))) * lam,
    "expand_squeeze": lambda u, lam: np.squeeze(np.expand_dims(u, 0)) + lam,
    "atleast": lambda u, lam: np.atleast_2d(u)[0] * np.atleast_1d(lam),
    "take_tile_repeat": lambda u, lam: np.concatenate(
        [np.take(u, [4, 0, 2]), np.tile(u[:2], 2), np.repeat(u[1:3], 2) * lam]),
    "split": lambda u, lam: np.concatenate([a * (i + 1) for i, a in enumerate(
        np.split(u, 3) + np.array_split(u, 4))]) + lam,
    "broadcast_delete_insert": lambda u, lam: np.concatenate(
        [np.broadcast_to(lam, (2,)), np.delete(u, [1, 3]), np.insert(u, 2, lam)]),
    "flips_moveaxis": lambda u, lam: np.concatenate(
        [np.flip(u), np.fliplr(u.reshape(2, 3)).ravel(), np.flipud(u.reshape(3, 2)).ravel(),
         np.moveaxis(u.reshape(2, 3), 0, 1).ravel(), np.swapaxes(u.reshape(3, 2), 0, 1).ravel()]),
    "diag_triu_tril": lambda u, lam: np.concatenate(
        [np.diag(u[:3]).ravel(), np.diagonal(u.reshape(2, 3)), np.triu(u.reshape(2, 3)).ravel(),
         np.tril(u.reshape(3, 2), -1).ravel() * lam, np.diag(u.reshape(2, 3), 1)]),
    "stacks": lambda u, lam: np.concatenate(
        [np.vstack([u[:3], u[3:]]).ravel(), np.column_stack([u[:3], u[3:]]).ravel(),
         np.block([u[:2], lam, u[4:]]), np.append(u[:2], [lam, 1.0])]),
    "where_like": lambda u, lam: np.concatenate(
        [np.where(np.arange(6) % 2 == 0, u, lam), np.ones_like(u) * lam, np.full_like(u, 2.0) + u]),
    "pads": lambda u, lam: np.concatenate(
        [np.pad(u, (1, 2), constant_values=1.5) * lam, np.pad(u, 2, mode="edge"),
         np.pad(u, 2, mode="wrap"), np.pad(u, 2, mode="reflect"),
         np.pad(u, 2, mode="symmetric"), np.pad(u.reshape(2, 3), 1).ravel()]),
    "reductions": lambda u, lam: np.stack(
        [np.sum(u), np.mean(u * lam), np.trace(u[:4].reshape(2, 2)),
         np.average(u, weights=np.arange(1.0, 7.0)), np.linalg.norm(u + 2.0), np.add.reduce(u),
         u.sum(), u.mean(),
         u.reshape(2, 3).sum(axis=0)[1], u.reshape(2, 3).mean(axis=1, keepdims=True)[1, 0],
         u.reshape(2, 3).trace(), np.sum(u.reshape(3, 2), axis=-1, keepdims=True)[2, 0]]),
    "cumsum_diff": lambda u, lam: np.concatenate(
        [np.cumsum(u), np.cumsum(u.reshape(2, 3), axis=1).ravel(), u.cumsum(),
         np.diff(u, prepend=lam), np.diff(u.reshape(2, 3), axis=0).ravel(),
         np.diff(u, n=3, append=[1.0, lam])]),
    "products": lambda u, lam: np.concatenate(
        [np.outer(u[:2], u[2:4]).ravel(), np.outer(W4, u[:2]).ravel(), [np.inner(u[:4], W4)],
         [np.dot(u[:4], u[2:])], [u[:4] @ W4], [W4 @ u[:4]], u.reshape(2, 3) @ u[:3],
         u[:2] @ u.reshape(2, 3), (u.reshape(2, 3) @ u.reshape(3, 2)).ravel(),
         (W4.reshape(2, 2) @ u[:4].reshape(2, 2)).ravel(), u[:4].reshape(2, 2) @ W4[:2],
         [u.dot(np.arange(1.0, 7.0))], np.matmul(np.ones((2, 6)), u)]),
    "object_arrays": lambda u, lam: np.array([u[0] * u[1], lam, 2.0], dtype=object) + u[:3],
    "ufunc_out": lambda u, lam: np.multiply(u, lam, out=np.zeros_like(u)),
    "scipy_sparse_left_2d": lambda u, lam: (scipy.sparse.csr_matrix(W4.reshape(2, 2)) @ u[
        :4].reshape(2, 2)).ravel() * lam,
}


@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_numpy_functions_against_the_scalar_tape(name):
    # (constant vectors without zeros: the array tape skips the zero entries of every
    # constant operand, the scalar tape those of a matrix only, so its pattern of
    # u.dot(c) keeps a column where c is 0)
    f = FUNCTIONS[name]
    call = lambda x: f(x[:-1], x[-1])  # noqa: E731
    at = trace_array(f, 7, call=call)
    st_call = call
    if name == "scipy_sparse_left_2d":  # scipy's own A @ U rejects object arrays
        def st_call(x):
            return (x[:4].reshape(2, 2).T @ scipy.sparse.csr_matrix(W4.reshape(2, 2)).T).T \
                .ravel() * x[-1]
    st_ = trace(f, 7, call=st_call)
    rng = np.random.default_rng(3)
    x = rng.uniform(0.2, 0.9, 7)
    assert at.n_out == st_.n_out
    assert _rel(at.values(x), st_.values(x)) <= RTOL
    assert _rel(at.values(x), np.ravel(np.asarray(f(x[:-1], x[-1]), dtype=float))) <= 1e-12
    assert _rel(at.jacobian(x)[1], st_.jacobian(x)[1]) <= RTOL
    C = rng.normal(size=(6, 7)) * 0.3
    C[0] = x
    assert _rel(at.series(C), st_.series(C)) <= RTOL
    indptr, indices = at.jac_pattern()
    assert [indices[indptr[i]:indptr[i + 1]].tolist() for i in range(at.n_out)] == \
        scalar_pattern(st_)


def test_empty_like_is_zero_and_constant_zeros_are_not_structural():
    at = trace_array(None, 3, call=lambda x: np.empty_like(x) + x.dot(np.array([0.0, 1.0, 2.0])))
    np.testing.assert_array_equal(at.values(np.array([1.0, 2.0, 3.0])), [8.0, 8.0, 8.0])
    indptr, indices = at.jac_pattern()
    assert indices.tolist() == [1, 2] * 3


def test_extended_system_of_a_large_problem_traces_on_the_array_tape():
    """The minimally extended system (2n + 1 >= 200 unknowns: tape='auto' picks the array
    tape) calls the base residual on parts of the traced array; it is the same function
    as on the scalar tape."""
    from flexkin.continuation import Problem
    from flexkin.continuation.singular_system import SingularCurveProblem, _ExtendedResidual
    n = 100
    h = 1.0 / (n + 1)

    def bratu(u, lam):
        return np.diff(np.pad(u, 1), 2) / h**2 + lam * np.exp(u)

    base = Problem(bratu, n)
    rng = np.random.default_rng(0)
    psi, c = rng.normal(size=n), rng.normal(size=n)
    ext = SingularCurveProblem(base, psi, c)
    assert ext.tape_kind == "array" and isinstance(ext.tape, ArrayTape)
    res = _ExtendedResidual(base.func, n, psi / np.linalg.norm(psi), c / np.linalg.norm(c))
    ref = Problem(res, 2 * n + 1, tape="scalar", jacobian="dense")
    C = rng.normal(size=(6, 2 * n + 2)) * 0.3
    C[0] = rng.uniform(0.0, 0.5, 2 * n + 2)
    assert _rel(ext.jacobian_U(C[0])[1], ref.jacobian_U(C[0])[1]) <= RTOL
    assert _rel(ext.series(C), ref.series(C)) <= RTOL

"""Benchmark: the array-level tape against the scalar tape (issue 10).

Part 1, ``tape``: the 1-D Bratu residual ``u'' + lam exp(u)`` (second differences
on ``n`` interior points) written in four styles,

* ``loop``: scalar code, ``u[i - 1] - 2 u[i] + u[i + 1]`` in a Python loop;
* ``diff``: ``np.diff(np.pad(u, 1), 2) / h**2 + lam * np.exp(u)``;
* ``sparse``: ``u @ A.T + lam * np.exp(u)`` with ``A`` a ``scipy.sparse`` CSR matrix;
* ``dense``: ``A @ u + lam * np.exp(u)`` with ``A`` a dense float array,

traced into the scalar :class:`~continuation.tape.Tape` (``trace``) and the
:class:`~continuation.arraytape.ArrayTape` (``trace_array``). Per ``n`` and style:
the trace time, the time of one Taylor order (``series`` to order 20, divided
by 21) and of one Jacobian (scalar: dense forward mode ``Tape.jacobian``;
array: ``jacobian_sparse``), with the ratio scalar / array. The scalar tape is
skipped where it would take minutes (dense ``A`` beyond n = 300, the dense
Jacobian beyond n = 3000).

Part 2, ``step``: time per ANM step of the Bratu branch from (0, 0) through its
fold (stopped one step after it; ``tol = residual_tol = 1e-14 / h**2``),
``loop`` and ``diff`` styles, on each tape kind and engine
``Problem(..., tape=..., jacobian=...)`` accepts; see ``--part``.

Part 3, ``order``: the Taylor recurrences themselves, for elementwise-heavy
residuals (``bratu``: ``np.diff`` and ``lam * exp(u)``; ``beam``: the flexure's
``sin``/``cos`` energy form, ``models.beam``; ``chain``: products of shifted
slices; ``loop``: the Bratu residual as scalar code, a loop over ``u[i]``, whose
nodes have one row each) and linear ones (``linear``: ``u @ A_sparse.T + lam``; ``sparse``: the
Bratu residual with a ``scipy.sparse`` matrix), at each ``n`` of ``--order-ns``:
one whole series to order K = 20 (``series``) and the ANM recurrence
(``sweep``: ``rhs(k)`` and ``set_input(k, U_k)`` for k = 1..20 after
``begin``, the work of one ANM step's series), on

* ``array``: the array tape (node-level kernels, one row per order);
* ``old``: the array tape's previous kernel (row by row, each row dispatched
  into the scalar ``_kernels.node_order``, coefficients ``(n_rows, K + 1)``),
  kept in this file only (:func:`old_series`, :class:`OldSweep`);
* ``scalar``: the scalar tape.

Ratios ``old / array`` and ``scalar / array`` are within one process, the cases
alternating round by round.

Run from the repository root::

    python bench/bench_arraytape.py [--part tape|step|order|compile|all] [--nmax N] [--rounds R]
    python bench/bench_arraytape.py --part step --baseline-rev 41f35e6   # also in main's tree

Part 4, ``compile`` (not in ``all``): the cold-cache compile time of the new kernels
against the previous ones, each set in fresh processes with an empty
``NUMBA_CACHE_DIR``.

``--baseline-rev REV`` runs part 2 a second time in a fresh process on the tree
of commit ``REV`` (``git archive``, imported as ``flexkin``; its numba cache is
cold, so that run starts with a compile), for the whole ANM step before and after.

Times are CPU seconds (``time.process_time``, best of ``--rounds``; one round
above n = 2000; in part 2 the cases alternate round by round) measured in one
process; compare the ratios, not the absolute times (a shared machine).
Nothing here asserts on time.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import scipy.sparse  # noqa: E402

from numba import njit  # noqa: E402

from flexkin.continuation import _kernels as KN  # noqa: E402
from flexkin.continuation import trace  # noqa: E402
from flexkin.continuation.arraytape import trace_array  # noqa: E402


def bratu_styles(n):
    """The four styles of the same residual at size ``n``."""
    h = 1.0 / (n + 1)
    A_sp = scipy.sparse.diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(n, n), format="csr") / h**2
    A_sp_T = A_sp.T.tocsr()

    def loop(u, lam):
        r = []
        for i in range(n):
            left = u[i - 1] if i > 0 else 0.0
            right = u[i + 1] if i < n - 1 else 0.0
            r.append((left - 2.0 * u[i] + right) / h**2 + lam * np.exp(u[i]))
        return r

    def diff(u, lam):
        return np.diff(np.pad(u, 1), 2) / h**2 + lam * np.exp(u)

    def sparse(u, lam):
        return u @ A_sp_T + lam * np.exp(u)

    styles = {"loop": loop, "diff": diff, "sparse": sparse}
    if n <= 3000:
        A = A_sp.toarray()

        def dense(u, lam):
            return A @ u + lam * np.exp(u)

        styles["dense"] = dense
    return styles


def _best(fn, rounds):
    best = np.inf
    out = None
    for _ in range(rounds):
        t0 = time.process_time()
        out = fn()
        best = min(best, time.process_time() - t0)
    return best, out


def part_tape(ns, rounds):
    K = 20
    rows = []
    for n in ns:
        for style, f in bratu_styles(n).items():
            call = lambda x, f=f: f(x[:-1], x[-1])  # noqa: E731
            t_at, at = _best(lambda: trace_array(f, n + 1, call=call), rounds)
            scalar_ok = not (style == "dense" and n > 300)
            if scalar_ok:
                t_st, st = _best(lambda: trace(f, n + 1, call=call), 1 if n > 1000 else rounds)
            rng = np.random.default_rng(0)
            C = rng.normal(size=(K + 1, n + 1)) * 0.1
            x = C[0]
            o_at, _ = _best(lambda: at.series(C), rounds)
            j_at, _ = _best(lambda: at.jacobian_sparse(x), rounds)
            at.jac_pattern()
            row = dict(n=n, style=style, trace_a=t_at, order_a=o_at / (K + 1), jac_a=j_at,
                       nodes_a=at.n_array_nodes, rows_a=at.n_rows)
            if scalar_ok:
                o_st, _ = _best(lambda: st.series(C), rounds)
                row.update(trace_s=t_st, order_s=o_st / (K + 1), nodes_s=st.n_nodes)
                if n <= 3000:
                    j_st, _ = _best(lambda: st.jacobian(x), 1 if n > 1000 else rounds)
                    row["jac_s"] = j_st
            rows.append(row)
            _print_row(row)
    return rows


def _engines():
    """The engine options ``Problem`` accepts here: ``jacobian="dense"/"sparse"`` when
    the sparse engine is present, else the one dense engine."""
    import inspect

    from flexkin.continuation import Problem
    if "jacobian" in inspect.signature(Problem).parameters:
        return {"dense": {"jacobian": "dense"}, "sparse": {"jacobian": "sparse"}}
    return {"dense": {}}


#: At most this many steps of the timed branch; it stops one step after the fold
#: (:class:`PastFold`): beyond the fold the branch runs to large u, where the
#: corrections of the loop style fail first (n = 100: step 7), the rounding of its
#: residual being different.
STEPS = 60
#: ``tol = residual_tol = TOL_H2 / h**2``: the residual is scaled by ``1 / h**2``, and so
#: is its rounding floor (with the default 1e-10 the corrections fail from n ~ 200 on,
#: and the branch stops before the fold on both tapes and both engines).
TOL_H2 = 1e-14


class PastFold:
    """``continue_branch`` callback: stop at the first step ending with ``lam`` below
    the largest ``lam`` reached (the fold has been passed)."""

    def __init__(self):
        self.lam_max = -np.inf

    def __call__(self, segment, continuer):
        lam = float(segment(segment.a_max)[-1])
        if lam < self.lam_max:
            return False
        self.lam_max = lam
        return True


def part_step(args):
    """Time per ANM step of the Bratu branch from (0, 0) through its fold, for the
    loop and diff styles on each tape kind and engine."""
    from flexkin.continuation import Problem, continue_branch
    for engine, opts in _engines().items():  # compile and warm every path once
        for f in bratu_styles(10).values():
            for tape in ("array", "scalar"):
                continue_branch(Problem(f, 10, tape=tape, **opts), np.zeros(10), 0.0,
                                lam_range=(-1.0, 4.0), max_steps=STEPS, callback=PastFold())
    ns = [n for n in (50, 100, 200, 500, 1000, 2000, 5000, 10000) if n <= args.nmax]
    engines = _engines()
    print("Part 2: time per ANM step (ms), Bratu from (0, 0) through the fold; trace = "
          "Problem construction (ms); ratio = this case / (diff style, array tape) at the "
          "same n and engine")
    print(f"{'n':>6} {'engine':>7} {'style':>6} {'tape':>7} | {'trace':>9} {'per step':>9} "
          f"{'steps':>6} {'fold lam':>18} {'ratio':>7}")
    fits = {}
    for n in ns:
        styles = bratu_styles(n)
        for engine, opts in engines.items():
            if engine == "dense" and n > 200:
                continue  # the dense engine is O(n^3) a step
            cases = [(style, tape) for style in ("diff", "loop") for tape in ("array", "scalar")]
            best = {c: [np.inf, np.inf, 0, np.nan] for c in cases}
            tol = TOL_H2 / (1.0 / (n + 1)) ** 2
            for _ in range(args.rounds if n <= 2000 else 1):
                for style, tape in cases:  # the cases alternate round by round
                    rec = best[(style, tape)]
                    t0 = time.process_time()
                    p = Problem(styles[style], n, tape=tape, **opts)
                    t1 = time.process_time()
                    b = continue_branch(p, np.zeros(n), 0.0, lam_range=(-1.0, 4.0),
                                        max_steps=STEPS, callback=PastFold(), tol=tol,
                                        residual_tol=tol)
                    t2 = time.process_time()
                    rec[2] = b.counters.steps
                    rec[0] = min(rec[0], t1 - t0)
                    rec[1] = min(rec[1], (t2 - t1) / max(rec[2], 1))
                    folds = [q.lam for q in b.folds if 1.0 < q.lam < 4.0]
                    rec[3] = folds[0] if folds else np.nan
            base = best[cases[0]][1]
            results = [(style, tape, *best[(style, tape)]) for style, tape in cases]
            for style, tape, tr, st_, steps, fold in results:
                fits.setdefault((engine, style, tape), []).append((n, st_))
                print(f"{n:>6} {engine:>7} {style:>6} {tape:>7} | {tr * 1e3:9.2f} "
                      f"{st_ * 1e3:9.3f} {steps:>6} {fold:18.13f} {st_ / base:7.2f}", flush=True)
    print("fitted exponents of the time per step (time ~ n^p, least squares on log-log):")
    for (engine, style, tape), pts in sorted(fits.items()):
        if len(pts) >= 2:
            x, y = np.log([q[0] for q in pts]), np.log([q[1] for q in pts])
            print(f"  {engine:>7} {style:>6} {tape:>7}: p = {np.polyfit(x, y, 1)[0]:.2f} "
                  f"(n = {pts[0][0]} ... {pts[-1][0]})")


# --- part 3: the recurrences themselves, against the previous kernel ---------------------
_OLD_LINEAR = 64  # the array tape's LINEAR opcode


@njit(cache=True)
def _old_sweep_order(T, ops, ia, ib, ic, pc, lptr, lidx, lval, start, k):
    """The previous array-tape kernel (bench only): rows ``start..`` at order ``k``,
    one scalar ``node_order`` call per row, ``T`` of shape ``(n_rows, K + 1)``."""
    n = ops.shape[0]
    for r in range(start, n):
        op = ops[r]
        if op == _OLD_LINEAR:
            s = 0.0
            for e in range(lptr[r], lptr[r + 1]):
                s += lval[e] * T[lidx[e], k]
            T[r, k] = s
        elif KN.node_order(T, r, op, ia[r], ib[r], ic[r], pc[r], k) != 0:
            return r
    return -1


@njit(cache=True)
def _old_first_nonfinite(T, start, k):
    for r in range(start, T.shape[0]):
        if not math.isfinite(T[r, k]):
            return r
    return -1


@njit(cache=True)
def _old_sweep_orders(T, ops, ia, ib, ic, pc, lptr, lidx, lval, n_in, k0, k1):
    for k in range(k0, k1 + 1):
        f = _old_sweep_order(T, ops, ia, ib, ic, pc, lptr, lidx, lval, n_in, k)
        if f >= 0:
            return f
        f = _old_first_nonfinite(T, n_in, k)
        if f >= 0:
            return f
    return -1


@njit(cache=True)
def _old_add_gradient_order(T, ops, gptr, gidx, gval, n_in, k, Uk):
    for j in range(n_in):
        T[j, k] = Uk[j]
    for r in range(n_in, ops.shape[0]):
        if ops[r] == 1:  # CONST
            continue
        s = 0.0
        for q in range(gptr[r], gptr[r + 1]):
            s += gval[q] * Uk[gidx[q]]
        T[r, k] += s


def old_series(tape, coeffs):
    """``tape.series(coeffs)`` with the previous kernel."""
    order = coeffs.shape[0] - 1
    T = np.zeros((tape.n_rows, order + 1))
    T[: tape.n_in] = coeffs.T
    f = _old_sweep_orders(T, *tape._kargs(), np.int64(tape.n_in), np.int64(0),
                          np.int64(order))
    if f >= 0:
        raise tape.domain_error(f)
    return T[tape.out].T.copy()


class OldSweep:
    """The ANM recurrence (``rhs``/``set_input``) with the previous kernel; ``begin``
    takes the row gradients from the current tape (the same values)."""

    def __init__(self, tape, K):
        self.tape = tape
        self.T = np.zeros((tape.n_rows, K + 1))

    def begin(self, U0):
        sw = self.tape.sweep(1)
        sw.begin(U0)
        self.gval = sw.gval
        self.T[:, 0] = sw.C[0, : self.tape.n_rows]

    def rhs(self, k):
        t = self.tape
        self.T[: t.n_in, k] = 0.0
        f = _old_sweep_order(self.T, *t._kargs(), np.int64(t.n_in), np.int64(k))
        if f < 0:
            f = _old_first_nonfinite(self.T, np.int64(t.n_in), np.int64(k))
        if f >= 0:
            raise t.domain_error(f)
        return self.T[t.out, k].copy()

    def set_input(self, k, Uk):
        t = self.tape
        gptr, gidx, _, _ = t._row_pattern()
        _old_add_gradient_order(self.T, t.ops, gptr, gidx, self.gval, np.int64(t.n_in),
                                np.int64(k), Uk)


def order_residuals(n):
    """Elementwise-heavy and linear residuals of size ``n`` (inputs ``u``, ``lam``)."""
    from flexkin.models.beam import Beam, _BeamResidual
    h = 1.0 / (n + 1)
    # u @ A.T: the scalar tape takes a scipy.sparse product only in this order
    A_T = scipy.sparse.diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(n, n), format="csr").T.tocsr()
    beam = _BeamResidual(Beam(N=n, Q=1e-3))

    def bratu(u, lam):
        return np.diff(np.pad(u, 1), 2) + h * h * lam * np.exp(u)

    def chain(u, lam):
        w = np.pad(u, 1)
        a, b, c = w[:-2], w[1:-1], w[2:]
        return a * b * c + lam * a * c - b * b * b + (a - c) * (b + lam) * u

    def loop(u, lam):  # scalar code: nodes of one row each
        r = []
        for i in range(n):
            left = u[i - 1] if i > 0 else 0.0
            right = u[i + 1] if i < n - 1 else 0.0
            r.append(left - 2.0 * u[i] + right + h * h * lam * np.exp(u[i]))
        return r

    def linear(u, lam):
        return u @ A_T + lam

    def sparse(u, lam):
        return u @ A_T + h * h * lam * np.exp(u)

    return {"bratu": bratu, "beam": beam, "chain": chain, "loop": loop, "linear": linear,
            "sparse": sparse}


def part_order(ns, rounds, K=20):
    """One series to order ``K`` and the ANM recurrence to order ``K``: array tape,
    previous kernel and scalar tape, for each residual of :func:`order_residuals`."""
    # compile every path once
    for f in order_residuals(10).values():
        call = lambda x, f=f: f(x[:-1], x[-1])  # noqa: E731
        at, st_ = trace_array(f, 11, call=call), trace(f, 11, call=call)
        C = np.full((3, 11), 0.2)
        at.series(C), st_.series(C), old_series(at, C)
        for sw in (at.sweep(2), st_.sweep(2), OldSweep(at, 2)):
            sw.begin(C[0])
            sw.rhs(1)
            sw.set_input(1, C[1])
    print(f"Part 3: the Taylor recurrences to order K = {K} (ms, CPU, best of {rounds}); "
          "ratio = case / array")
    print(f"{'n':>6} {'residual':>8} {'rows':>7} {'gather':>7} | {'series':>6} {'array':>8} "
          f"{'old':>8} {'scalar':>8} {'old/a':>6} {'scal/a':>6} | {'sweep':>5} {'array':>8} "
          f"{'old':>8} {'scalar':>8} {'old/a':>6} {'scal/a':>6}")
    for n in ns:
        for name, f in order_residuals(n).items():
            call = lambda x, f=f: f(x[:-1], x[-1])  # noqa: E731
            at, st_ = trace_array(f, n + 1, call=call), trace(f, n + 1, call=call)
            rng = np.random.default_rng(0)
            C = rng.normal(size=(K + 1, n + 1)) * 0.05
            C[0] = rng.uniform(0.1, 0.5, n + 1)
            ref = st_.series(C)
            for out in (at.series(C), old_series(at, C)):
                err = np.max(np.abs(out - ref)) / max(1.0, np.max(np.abs(ref)))
                if not err <= 1e-12:
                    raise RuntimeError(f"{name}, n = {n}: series differ by {err:.2e}")
            series = {"array": lambda: at.series(C), "old": lambda: old_series(at, C),
                      "scalar": lambda: st_.series(C)}
            sweeps = {"array": lambda: at.sweep(K), "old": lambda: OldSweep(at, K),
                      "scalar": lambda: st_.sweep(K)}
            t_se = dict.fromkeys(series, np.inf)
            t_sw = dict.fromkeys(series, np.inf)
            for _ in range(rounds):
                for case in series:  # the cases alternate round by round
                    t0 = time.process_time()
                    series[case]()
                    t_se[case] = min(t_se[case], time.process_time() - t0)
                    sw = sweeps[case]()
                    sw.begin(C[0])
                    t0 = time.process_time()
                    for k in range(1, K + 1):
                        sw.rhs(k)
                        sw.set_input(k, C[k])
                    t_sw[case] = min(t_sw[case], time.process_time() - t0)
            gather = at.n_cols - at.n_rows
            print(f"{n:>6} {name:>8} {at.n_rows:>7} {gather:>7} | {'':>6} "
                  f"{t_se['array'] * 1e3:8.3f} {t_se['old'] * 1e3:8.3f} "
                  f"{t_se['scalar'] * 1e3:8.3f} {t_se['old'] / t_se['array']:6.2f} "
                  f"{t_se['scalar'] / t_se['array']:6.2f} | {'':>5} "
                  f"{t_sw['array'] * 1e3:8.3f} {t_sw['old'] * 1e3:8.3f} "
                  f"{t_sw['scalar'] * 1e3:8.3f} {t_sw['old'] / t_sw['array']:6.2f} "
                  f"{t_sw['scalar'] / t_sw['array']:6.2f}", flush=True)


def baseline_step(args):
    """Part 2 again, in a fresh process on the tree of ``args.baseline_rev``."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with tempfile.TemporaryDirectory() as tmp:
        pkg = os.path.join(tmp, "flexkin")
        os.mkdir(pkg)
        archive = subprocess.run(["git", "-C", root, "archive", args.baseline_rev],
                                 check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", pkg], input=archive, check=True)
        env = dict(os.environ, PYTHONPATH=tmp)
        cmd = [sys.executable, os.path.abspath(__file__), "--part", "step", "--nmax",
               str(args.nmax), "--rounds", str(args.rounds)]
        print(f"Part 2 on the tree of {args.baseline_rev} (fresh process):", flush=True)
        probe = subprocess.run([sys.executable, "-c", "import flexkin; print(flexkin.__file__)"],
                               env=env, capture_output=True, text=True, check=True)
        if not probe.stdout.strip().startswith(tmp):
            raise RuntimeError(f"the baseline tree is not the one imported: {probe.stdout}")
        subprocess.run(cmd, env=env, check=True)


# --- part 4: compile time of the kernels, cold cache ----------------------------------------
def _compile_set(which):
    """Compile one set of kernels (in a process with an empty numba cache); seconds."""
    from flexkin.continuation import _array_kernels as AK
    i64 = np.int64
    C = np.zeros((3, 8))
    z = np.zeros(2, i64)
    ops = np.array([0, 12], i64)
    t0 = time.process_time()
    if which == "new":
        AK.sweep_nodes(C, z, z, z, z, z, z, np.zeros(3, i64), z, i64(2), np.zeros(2), z, z,
                       np.zeros(2), i64(0))
        AK.first_nonfinite(C, i64(0), i64(2), i64(0))
        AK.add_gradient_order(C, ops, np.zeros(3, i64), z, np.zeros(2), i64(1), i64(1),
                              np.zeros(1), z)
    elif which == "old":
        T = np.zeros((8, 3))
        args = (ops, z, z, z, np.zeros(2), np.zeros(3, i64), z, np.zeros(2))
        _old_sweep_order(T, *args, i64(1), i64(0))
        _old_sweep_orders(T, *args, i64(1), i64(0), i64(1))
        _old_first_nonfinite(T, i64(0), i64(0))
        _old_add_gradient_order(T, ops, np.zeros(3, i64), z, np.zeros(2), i64(1), i64(1),
                                np.zeros(1))
    else:  # the scalar kernel that the old set calls (the scalar tape compiles it anyway)
        KN.node_order(np.zeros((8, 3)), i64(1), i64(12), i64(0), i64(0), i64(0), 0.0, i64(0))
    return time.process_time() - t0


def part_compile(rounds):
    """Cold-cache compile time of the new kernels, the previous ones and the scalar
    ``node_order`` that the previous ones call, each in fresh processes."""
    print("Part 4: compile time, cold numba cache (s, CPU, a fresh process each; "
          f"best of {rounds})")
    print("  new = sweep_nodes (with node_block, _conv and node_order on C.T), "
          "first_nonfinite, add_gradient_order (plan_nodes is numpy)")
    print("  old = the previous sweep_order, sweep_orders, first_nonfinite, "
          "add_gradient_order, with the scalar node_order they call")
    print("  node_order = the scalar kernel alone (compiled for the scalar tape in any case)")
    best = {}
    for _ in range(rounds):
        for which in ("new", "old", "node_order"):
            with tempfile.TemporaryDirectory() as cache:
                env = dict(os.environ, NUMBA_CACHE_DIR=cache)
                out = subprocess.run([sys.executable, os.path.abspath(__file__),
                                      "--compile-set", which], env=env, check=True,
                                     capture_output=True, text=True).stdout
            best[which] = min(best.get(which, np.inf), float(out.split()[-1]))
    for which, t in best.items():
        print(f"  {which:>10}: {t:6.2f} s")
    print(f"  new / old = {best['new'] / best['old']:.2f}; new - (old - node_order) = "
          f"{best['new'] - (best['old'] - best['node_order']):+.2f} s")


def _fmt(v, unit=1e3):
    return "-" if v is None else f"{v * unit:9.3f}"


def _ratio(a, b):
    return "-" if a is None or b is None or b == 0 else f"{a / b:8.1f}"


HEADER = (f"{'n':>6} {'style':>7} | {'trace s':>9} {'trace a':>9} {'ratio':>8} | "
          f"{'order s':>9} {'order a':>9} {'ratio':>8} | {'jac s':>9} {'jac a':>9} {'ratio':>8} |"
          f" {'nodes s':>9} {'nodes a':>7} {'rows a':>8}")


def _print_row(r):
    g = r.get
    print(f"{r['n']:>6} {r['style']:>7} | {_fmt(g('trace_s'))} {_fmt(g('trace_a'))} "
          f"{_ratio(g('trace_s'), g('trace_a'))} | {_fmt(g('order_s'))} {_fmt(g('order_a'))} "
          f"{_ratio(g('order_s'), g('order_a'))} | {_fmt(g('jac_s'))} {_fmt(g('jac_a'))} "
          f"{_ratio(g('jac_s'), g('jac_a'))} | {g('nodes_s', '-'):>9} {r['nodes_a']:>7} "
          f"{r['rows_a']:>8}", flush=True)


def _fit(rows, key, style):
    pts = [(r["n"], r[key]) for r in rows if r["style"] == style and r.get(key)]
    if len(pts) < 2:
        return None
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", choices=("tape", "step", "order", "compile", "all"),
                    default="all")
    ap.add_argument("--compile-set", choices=("new", "old", "node_order"), default=None,
                    help=argparse.SUPPRESS)  # part 4's child processes
    ap.add_argument("--nmax", type=int, default=10000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--order-ns", default="1000,10000",
                    help="sizes n of part 3 (comma-separated)")
    ap.add_argument("--baseline-rev", default=None,
                    help="also run part 2 in a fresh process on this commit's tree")
    args = ap.parse_args(argv)
    if args.compile_set:
        print(_compile_set(args.compile_set))
        return
    if args.part == "compile":
        part_compile(args.rounds)
        return
    if args.part in ("order", "all"):
        part_order([int(v) for v in args.order_ns.split(",")], args.rounds)
        if args.part == "order":
            return
    ns = [n for n in (100, 300, 1000, 3000, 10000) if n <= args.nmax]
    # compile every kernel once before timing
    for f in bratu_styles(10).values():
        call = lambda x, f=f: f(x[:-1], x[-1])  # noqa: E731
        t = trace_array(f, 11, call=call)
        t.series(np.zeros((3, 11)))
        t.jacobian_sparse(np.zeros(11))
        s = trace(f, 11, call=call)
        s.series(np.zeros((3, 11)))
        s.jacobian(np.zeros(11))
    if args.part in ("tape", "all"):
        print("Part 1: tracing and evaluation, scalar tape (s) vs array tape (a); times in ms, "
              "ratio = s / a")
        print(HEADER)
        rows = part_tape(ns, args.rounds)
        print("fitted exponents (time ~ n^p) of the array tape:")
        for style in ("loop", "diff", "sparse", "dense"):
            fits = {k: _fit(rows, k, style) for k in ("trace_a", "order_a", "jac_a")}
            print(f"  {style:>7}: " + ", ".join(
                f"{k} p = {v:.2f}" for k, v in fits.items() if v is not None))
    if args.part in ("step", "all"):
        part_step(args)
        if args.baseline_rev:
            baseline_step(args)


if __name__ == "__main__":
    main()

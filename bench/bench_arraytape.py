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

Run from the repository root::

    python bench/bench_arraytape.py [--part tape|step|all] [--nmax N] [--rounds R]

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
import time  # noqa: E402

import numpy as np  # noqa: E402
import scipy.sparse  # noqa: E402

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
    ap.add_argument("--part", choices=("tape", "step", "all"), default="all")
    ap.add_argument("--nmax", type=int, default=10000)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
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


if __name__ == "__main__":
    main()

"""Benchmark: rigidity nullity + the 12 lowest eigenpairs of K for helix chains, N = 10 … 4000.

Run: ``python bench/bench_analysis.py [--sizes 10 100 1000] [--dense-max 200] [--repeat 3]``.

For each N (the paper's 14-per-turn helix, side 57.5 mm, k_edge 1e5 N/m, k_joint 140 N/m):

- ``null`` — :func:`analysis.rigidity_null_space` (shift-invert on the augmented matrix
  [[0, A], [Aᵀ, 0]], dense SVD below ``DENSE_LIMIT``): the nullity;
- ``eig`` — :func:`analysis.stiffness_modes` with that null basis (k = 12): deflated shift-invert
  + square-root Rayleigh–Ritz; reports K's zero count and the 10th eigenvalue λ₁₀ (the softest
  bending mode, ∝ N⁻⁴);
- baseline, same process, N ≤ ``--dense-max``: dense numpy — ``svd`` of A for the nullity and
  ``eigh`` of K for the eigenvalues; the table checks both against the sparse results.

BLAS runs single-threaded by default (``--threads``): on a shared 2-core machine multithreaded
OpenBLAS turns a 10 ms SVD into 0.1–1 s. Times are the best of ``--repeat`` wall-clock runs (``cpu``: that run's process CPU time, less
sensitive to other load on the machine). Growth exponents are least-squares slopes of
log(time) against log(N) over N ≥ 100.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from trussbot_core import analysis, geometry, topology
from trussbot_core.params import ModelParams

SIDE = topology.HARDWARE_SIDE
P = ModelParams()
DEFAULT_SIZES = (10, 20, 50, 100, 200, 500, 1000, 2000, 4000)


def timed(fn: Callable[[], Any], repeat: int) -> tuple[Any, float, float]:
    """(result, best wall time, CPU time of that call; s) over ``repeat`` calls."""
    best, cpu, result = np.inf, np.inf, None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        result = fn()
        wall = time.perf_counter() - t0
        if wall < best:
            best, cpu = wall, time.process_time() - c0
    return result, best, cpu


def dense_reference(truss: topology.Truss, q: np.ndarray) -> tuple[int, np.ndarray]:
    """Nullity from numpy's SVD of A and the 12 lowest eigenvalues from numpy's eigh of K."""
    qw = analysis.welded(truss, q)
    a = analysis.adjacency_matrix(truss, qw).toarray()
    sv = np.linalg.svd(a, compute_uv=False)
    nullity = int(a.shape[1] - np.sum(sv > 1e-9))
    k = analysis.stiffness_matrix(truss, qw, P.k_edge, P.k_joint).toarray()
    return nullity, np.linalg.eigvalsh(k)[:12]


def slope(ns: list[int], ts: list[float]) -> float | None:
    pts = [(n, t) for n, t in zip(ns, ts, strict=True) if n >= 100 and t > 0]
    if len(pts) < 2:
        return None
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=list(DEFAULT_SIZES))
    ap.add_argument("--dense-max", type=int, default=200, help="largest N with the dense baseline")
    ap.add_argument("--repeat", type=int, default=3, help="best of R runs (sparse path)")
    ap.add_argument("--threads", type=int, default=1, help="BLAS threads (threadpoolctl; 0 = library default)")
    args = ap.parse_args(argv)
    if args.threads > 0:
        threadpool_limits(args.threads)
    print(f"BLAS threads: {args.threads or 'default'}")

    print(f"{'N':>5} {'dof':>6} {'build s':>8} {'null s':>7} {'eig s':>7} {'total s':>8} {'cpu s':>7} {'nullity':>7} "
          f"{'K zeros':>7} {'lambda10 N/m':>13} {'dense s':>8} {'speedup':>7} {'check':>6}")
    warm_truss, warm_q = topology.chain(6, SIDE), geometry.helix_chain_vertices(6, SIDE)
    analysis.stiffness_modes(warm_truss, warm_q, P.k_edge, P.k_joint)  # imports, caches
    rows: list[dict[str, Any]] = []
    for n in args.sizes:
        truss = topology.chain(n, SIDE)
        t0 = time.perf_counter()
        q = geometry.helix_chain_vertices(n, SIDE)
        t_build = time.perf_counter() - t0

        def nullspace(truss: topology.Truss = truss, q: np.ndarray = q) -> np.ndarray:
            return analysis.rigidity_null_space(truss, q)

        null, t_null, c_null = timed(nullspace, args.repeat)

        def eigen(truss: topology.Truss = truss, q: np.ndarray = q, null: np.ndarray = null) -> analysis.ModeAnalysis:
            return analysis.stiffness_modes(truss, q, P.k_edge, P.k_joint, k=12, null_basis=null)

        modes, t_eig, c_eig = timed(eigen, args.repeat)
        row: dict[str, Any] = {"n": n, "null": t_null, "eig": t_eig, "total": t_null + t_eig, "cpu": c_null + c_eig}
        dense_txt, speed_txt, check = "-", "-", "-"
        if n <= args.dense_max:
            (d_nullity, d_w), t_dense, _ = timed(partial(dense_reference, truss, q), 1)
            row["dense"] = t_dense
            tol = 10 * np.finfo(float).eps * float(abs(analysis.stiffness_matrix(truss, q, P.k_edge, P.k_joint)).sum(axis=1).max())
            ok = d_nullity == null.shape[1] and np.abs(d_w - modes.eigenvalues).max() < tol
            dense_txt, speed_txt, check = f"{t_dense:8.3f}", f"{t_dense / row['total']:7.1f}", "ok" if ok else "DIFF"
        rows.append(row)
        print(f"{n:5d} {12 * n:6d} {t_build:8.3f} {t_null:7.3f} {t_eig:7.3f} {row['total']:8.3f} {row['cpu']:7.3f} {null.shape[1]:7d} "
              f"{modes.n_zero:7d} {modes.eigenvalues[9]:13.4e} {dense_txt:>8} {speed_txt:>7} {check:>6}", flush=True)

    ns = [r["n"] for r in rows]
    print("\ngrowth exponent (time ~ N^p, N >= 100):")
    for key in ("null", "eig", "total", "cpu"):
        p = slope(ns, [r[key] for r in rows])
        print(f"  {key:<6} p = {p:.2f}" if p is not None else f"  {key:<6} (too few sizes)")
    dense_rows = [r for r in rows if "dense" in r]
    p = slope([r["n"] for r in dense_rows], [r["dense"] for r in dense_rows])
    if p is not None:
        print(f"  dense  p = {p:.2f}  (baseline, N <= {args.dense_max})")
    print(f"\nK's zero tolerance 10 eps ||K||_inf = {modes.zero_tolerance:.3g} N/m; the rigidity nullity is the DoF count "
          "(K's count exceeds 9 once lambda10 ~ N^-4 drops below the tolerance)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

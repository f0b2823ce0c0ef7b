"""Benchmark: the row-wise kernels of ``trussbot_core.kernels`` against the numpy forms whose
bits they give, on the simulation's array sizes (one process; each pair checked equal first).

Run: ``python bench/bench_kernels.py [--repeat 7] [--number 20000]``.

Rows: ``norms`` vs ``np.linalg.norm(a, axis=-1)``, ``cross`` vs ``np.cross`` (rows of 3-vectors,
and the (K, 6, 36) edge-pair broadcast of the exact tetrahedron distance). Times are the best of
``--repeat`` runs of ``--number`` calls; ratio = numpy time / kernel time (> 1: the kernel is
cheaper).
"""

from __future__ import annotations

import argparse
import sys
import timeit
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from trussbot_core.kernels import cross, norms


def best_us(fn: Callable[[], object], repeat: int, number: int) -> float:
    """Best time of one call of ``fn`` over ``repeat`` runs of ``number`` calls, µs."""
    return min(timeit.repeat(fn, repeat=repeat, number=number)) / number * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--number", type=int, default=20000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    cases: list[tuple[str, str, Callable[[], Any], Callable[[], Any]]] = []  # the norm is typed as a scalar
    for k in (5, 35, 124, 1000):  # pairs within d_max, broad-phase candidates, ring vertices, a large truss
        a, b = rng.normal(size=(k, 3)), rng.normal(size=(k, 3))
        cases.append(("norms", f"({k}, 3)", partial(norms, a), partial(np.linalg.norm, a, axis=-1)))
        cases.append(("cross", f"({k}, 3)", partial(cross, a, b), partial(np.cross, a, b)))
    ea, eb = rng.normal(size=(35, 6, 1, 3)), rng.normal(size=(35, 1, 6, 3))
    cases.append(("cross", "(35, 6, 1, 3) x (35, 1, 6, 3)", lambda: cross(ea, eb), lambda: np.cross(ea, eb)))
    print(f"{'kernel':>6} {'shape':>30} {'kernel us':>10} {'numpy us':>9} {'ratio':>6}")
    for name, shape, kernel, reference in cases:
        assert np.array_equal(kernel(), reference()), f"{name} {shape}: not the numpy form's bits"
        t_kernel = best_us(kernel, args.repeat, args.number)
        t_numpy = best_us(reference, args.repeat, args.number)
        print(f"{name:>6} {shape:>30} {t_kernel:>10.2f} {t_numpy:>9.2f} {t_numpy / t_kernel:>6.1f}")


if __name__ == "__main__":
    main()

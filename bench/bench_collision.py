"""Benchmark: time per ``SelfCollision.forces()`` call vs number of modules, coal vs fcl
(python-fcl: the narrow phase of test/collision_backends.py, injected as ``backend=``).

Run: ``python bench/bench_collision.py [--sizes 31 100 300 1000] [--repeat 5]``.

Configuration: a self-avoiding random walk of regular tetrahedra (side 57.5 mm, random
orientations, centroid step 0.75 s, corners kept ≥ 0.2 mm apart) — compact and irregular, with
many broad-phase candidates and some pairs inside d_max. Consecutive and next-but-one modules are
treated as connected (excluded), as in the truss. Also, if ``trussbot_core.geometry`` is
available, the rigid helix chain at 14 (the paper's) and 12 modules per turn (successive turns
~13 mm apart: broad-phase candidates, no force).

Baseline (same process): brute-force all-pairs O(N²) exact numpy reference (no broad phase), for
N ≤ 300. Ratios in the table are baseline time / backend time.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))  # the python-fcl narrow phase

from collision_backends import narrow

from trussbot_core.barrier import barrier
from trussbot_core.collision import SelfCollision, tetra_distance_reference

SIDE = 0.0575
D_MIN = 0.0
D_MAX = 2.0e-3


def regular_tetrahedron(side: float = SIDE) -> np.ndarray:
    """(4, 3) corners of a regular tetrahedron centred at the origin, m."""
    corners = np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    return np.asarray(side / np.sqrt(8.0) * corners)


def chain_exclusions(n: int) -> np.ndarray:
    """(P, 2) pairs (i, i+1), (i, i+2): the truss's connected pairs."""
    i = np.arange(n)
    pairs = [np.stack([i[:-1], i[:-1] + 1], 1), np.stack([i[:-2], i[:-2] + 2], 1)]
    return np.concatenate(pairs).astype(np.int64)


def random_walk(
    n: int, seed: int = 0, step: float = 0.75 * SIDE, clearance: float = 2e-4, packing: float = 0.8
) -> np.ndarray:
    """(4n, 3) vertices, m: a self-avoiding random walk of randomly oriented tetrahedra confined to
    a ball of radius ``packing``·s·n^(1/3) (compact: each module has several close neighbours)."""
    rng = np.random.default_rng(seed)
    base = regular_tetrahedron()
    ball = packing * SIDE * n ** (1.0 / 3.0)
    mods = np.empty((n, 4, 3))
    cent = np.zeros(3)
    for k in range(n):
        for _ in range(2000):
            u = rng.normal(size=3)
            c = cent + (step if k else 0.0) * u / np.linalg.norm(u)
            if np.linalg.norm(c) > ball:
                continue
            tet = base @ Rotation.random(random_state=rng).as_matrix().T + c
            near = np.linalg.norm(mods[:k].mean(axis=1) - c, axis=1) < 1.3 * SIDE
            if not near.any():
                break
            d, _, _ = tetra_distance_reference(
                mods[:k][near], np.broadcast_to(tet, (int(near.sum()), 4, 3))
            )
            if d.min() >= clearance:
                break
        else:
            raise RuntimeError(f"random walk got stuck at module {k}")
        mods[k] = tet
        cent = c
    return mods.reshape(-1, 3)


def helix(n: int, modules_per_turn: float = 14.0) -> np.ndarray | None:
    """The rigid helix chain from ``trussbot_core.geometry`` (None if unavailable)."""
    try:
        from trussbot_core.geometry import helix_chain_vertices

        return np.asarray(helix_chain_vertices(n, SIDE, modules_per_turn=modules_per_turn))
    except Exception:
        return None


def brute_force_forces(q: np.ndarray) -> np.ndarray:
    """All non-excluded pairs through the numpy reference, centroid-direction barrier forces."""
    n = q.shape[0] // 4
    mods = q.reshape(n, 4, 3)
    i, j = np.triu_indices(n, 1)
    keep = j - i > 2
    i, j = i[keep], j[keep]
    d, _, _ = tetra_distance_reference(mods[i], mods[j])
    cent = mods.mean(axis=1)
    u = cent[i] - cent[j]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    f = barrier(d, D_MIN, D_MAX)[:, None] * u
    out = np.zeros((n, 3))
    np.add.at(out, i, f)
    np.add.at(out, j, -f)
    return np.repeat(out / 4.0, 4, axis=0)


def best_time(fn: Callable[[], object], repeat: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[31, 100, 300, 1000])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    header = (
        f"{'config':>8} {'N':>5} {'pairs':>6} {'active':>6} {'min d mm':>9} "
        f"{'brute ms':>9} {'numpy ms':>9} {'fcl ms':>8} {'coal ms':>8} {'coal-reg':>8} {'coal/np':>8} "
        f"{'coal x fcl':>10} {'coal x brute':>12}"
    )
    print(header)
    print("-" * len(header))
    configs: tuple[tuple[str, Callable[[int], np.ndarray | None]], ...] = (
        ("walk", random_walk),
        ("helix14", helix),
        ("helix12", partial(helix, modules_per_turn=12.0)),
    )
    for name, make in configs:
        for n in args.sizes:
            q = make(n)
            if q is None:
                continue
            ex = chain_exclusions(n)
            sc = {
                b: SelfCollision(n, ex, D_MIN, D_MAX, 1.0, backend=narrow(b))
                for b in ("coal", "fcl", "numpy")
            }
            sc["coal-reg"] = SelfCollision(n, ex, D_MIN, D_MAX, 1.0, backend="coal", regular_side=SIDE)
            t = {b: best_time(partial(s.forces, q), args.repeat) for b, s in sc.items()}
            ref = sc["numpy"].forces(q)
            for b in ("coal", "fcl", "coal-reg"):
                err = np.abs(sc[b].forces(q) - ref).max()
                assert err < 1e-9, f"{b} disagrees with the numpy reference: {err}"
            t_brute = float("nan")
            if n <= 300:
                t_brute = best_time(partial(brute_force_forces, q), max(1, args.repeat // 2))
            r = sc["coal"].result
            assert r is not None
            print(
                f"{name:>8} {n:>5} {len(r.pairs):>6} {int(r.active.sum()):>6} "
                f"{r.min_distance * 1e3:>9.3f} {t_brute * 1e3:>9.2f} {t['numpy'] * 1e3:>9.2f} "
                f"{t['fcl'] * 1e3:>8.2f} {t['coal'] * 1e3:>8.2f} {t['coal-reg'] * 1e3:>8.2f} {t['numpy'] / t['coal']:>8.1f} "
                f"{t['fcl'] / t['coal']:>10.1f} {t_brute / t['coal']:>12.1f}"
            )
    print(
        "\npairs: broad-phase candidates (narrow-phase calls); active: pairs within d_max; "
        "times: best of --repeat forces() calls; numpy = exact reference on the candidates; "
        "coal-reg = coal with regular_side (closed-form closest features); "
        "brute = O(N^2) numpy on all pairs."
    )


if __name__ == "__main__":
    main()

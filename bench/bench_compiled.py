"""Benchmark: the compiled kernels of ``trussbot_core.compiled`` against the numpy forms they
replaced, on an iterate of the everting ring's gait (one process; each pair checked to agree
first, as test/test_compiled.py does).

Run: ``python bench/bench_compiled.py [--repeat 5] [--number 2000] [--steps 300]``.

The state is ``ring-mm-gravity`` after ``--steps`` steps of its gait (124 vertices, 31 modules,
its tendons, ground contacts and friction anchors). Times are the best of ``--repeat`` runs of
``--number`` calls, µs a call, including numba's dispatch; ratio = numpy / compiled. The
projected rigid move's numpy row is the exact move plus the batched Kabsch projection (an SVD
per module), which it equals; the numpy Newton–Schulz form it replaced is gone (it cost
~360 µs a call in the simulator, docs/performance.md).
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
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_sim import run_gait

from trussbot_core import compiled
from trussbot_core.barrier import DEFAULT_BETA_MAX, barrier_potential
from trussbot_core.config import load_scenario
from trussbot_core.forces import anchored_friction, ground_contact, tendon_forces
from trussbot_core.forcing import STICK_STIFFNESS
from trussbot_core.integrator import Simulator
from trussbot_core.reduced import BandedCholesky, RigidFrame
from trussbot_core.rigid import kabsch_extrapolation, kabsch_quadratic_extrapolation, move_modules, project_modules


def best_us(fn: Callable[[], object], repeat: int, number: int) -> float:
    """Best time of one call of ``fn`` over ``repeat`` runs of ``number`` calls, µs."""
    return min(timeit.repeat(fn, repeat=repeat, number=number)) / number * 1e6


def numpy_ground(q: np.ndarray, gamma_n: float, d_min: float, d_max: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The ground's normal force, stiffness and energy as the numpy forms compute them."""
    contact = ground_contact(q, gamma_n, d_min, d_max)
    return contact.normal, contact.stiffness, gamma_n * float(barrier_potential(contact.heights, d_min, d_max).sum())


def kabsch_move(q: np.ndarray, xi: np.ndarray, templates: np.ndarray) -> np.ndarray:
    """The exact rigid move then the batched-Kabsch projection (SVD), in numpy: what the
    compiled Newton–Schulz move equals to round-off."""
    return project_modules(move_modules(q, xi), templates)


def numpy_geometric(force: np.ndarray, arms: np.ndarray) -> np.ndarray:
    """G = Σ (f·r)I − ½(f rᵀ + r fᵀ) per module in numpy."""
    f, r = force.reshape(-1, 4, 3), arms.reshape(-1, 4, 3)
    outer = np.swapaxes(f, 1, 2) @ r
    return np.asarray(np.einsum("nvk,nvk->n", f, r)[:, None, None] * np.eye(3) - 0.5 * (outer + np.swapaxes(outer, 1, 2)))


def numpy_slack(tensions: np.ndarray, lengths: np.ndarray, directions: np.ndarray, max_lengths: np.ndarray, pairs: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """The slack tendons a move ``dq`` would stretch, as ``Tendons.activations`` found them in numpy."""
    slack = (tensions <= 0.0).nonzero()[0]
    a, b = pairs.take(slack, axis=0).T
    stretch = lengths.take(slack) - max_lengths.take(slack)
    rate = np.einsum("kc,kc->k", directions.take(slack, axis=0), dq.take(b, axis=0) - dq.take(a, axis=0))
    return np.asarray(slack[stretch + rate > 0.0])


def numpy_step_fraction(dq: np.ndarray, pairs: np.ndarray, distances: np.ndarray, d_min: float) -> float:
    """The collision-safe fraction of a move in numpy (``Simulator._collision_step_limit`` with
    every distance exact: what ``compiled.collision_step_fraction`` replaced)."""
    motion = np.sqrt(((dq * dq) @ np.ones(3)).reshape(-1, 4).max(axis=1))
    ends = motion.take(pairs)
    closing = ends[:, 0] + ends[:, 1]
    allowed = 0.5 * np.maximum(distances - d_min, 0.0)
    limited = (closing > allowed).nonzero()[0]
    if not len(limited):
        return 1.0
    return float(min(1.0, (allowed[limited] / closing[limited]).min()))


def numpy_extent(q: np.ndarray, centre: np.ndarray, conns: np.ndarray) -> tuple[float, float]:
    """The state check's drift and widest joint gap in numpy (what ``compiled.state_extent`` replaced)."""
    gap = q.take(conns[:, 0], axis=0) - q.take(conns[:, 1], axis=0)
    return float(np.abs(q - centre).max()), float(np.sqrt((gap * gap) @ np.ones(3)).max())


def numpy_pair_rows(frame: RigidFrame, pairs: np.ndarray, taken: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """The taken tendons' reduced rows as two ``direction_rows`` and their difference (what
    ``compiled.pair_direction_rows`` replaced)."""
    a, b = pairs.take(taken, axis=0).T
    u = directions.take(taken, axis=0)
    return frame.direction_rows(b, u) - frame.direction_rows(a, u)


def ground_then_add(q: np.ndarray, params: Any, total: np.ndarray) -> float:
    """The ground's kernel and its normals added by numpy (what ``compiled.ground_barrier_into`` replaced)."""
    normal, _, energy = compiled.ground_barrier(q, 0.0, params.gamma_n, params.ground_d_min, params.ground_d_max, DEFAULT_BETA_MAX)
    total[:, 2] += normal
    return float(energy)


def numpy_rank_one(mat: np.ndarray, dofs: np.ndarray, g: np.ndarray, k: np.ndarray) -> None:
    """The rank-one terms scattered by ``np.add.at`` (what ``compiled.add_rank_one`` replaced)."""
    np.add.at(mat.reshape(-1), (dofs[:, :, None] * mat.shape[0] + dofs[:, None, :]).ravel(), (k[:, None, None] * g[:, :, None] * g[:, None, :]).ravel())


def numpy_planar_blocks(blocks: np.ndarray, at: np.ndarray, stiffness: np.ndarray) -> None:
    """The contacts' tangential blocks added by fancy indexing (what ``compiled.add_planar_blocks`` replaced)."""
    blocks[at, :2, :2] += stiffness


def numpy_split_rank_one(blocks: np.ndarray, pairs: np.ndarray, g: np.ndarray, k: np.ndarray) -> None:
    """The band's share of split rank-one terms by ``np.add.at`` (what ``compiled.add_split_rank_one`` replaced)."""
    for side, part in ((pairs[:, 0], g[:, :6]), (pairs[:, 1], g[:, 6:])):
        np.add.at(blocks, side, 2.0 * k[:, None, None] * part[:, :, None] * part[:, None, :])


def lapack_band_solve(factor: np.ndarray, dofs: np.ndarray, vt: np.ndarray, k: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """The banded solve as two LAPACK dtbtrs around the Woodbury term, permuted by numpy."""
    import scipy.linalg as sla

    y = sla.lapack.dtbtrs(factor, rhs.take(dofs, axis=0), uplo="L", trans="N")[0]
    if vt.shape[0]:
        y = y - vt.T @ (k @ (vt @ y))
    x = sla.lapack.dtbtrs(factor, y, uplo="L", trans="T")[0]
    out = np.empty_like(x)
    out[dofs] = x
    return out


def lapack_forward(factor: np.ndarray, ut: np.ndarray) -> np.ndarray:
    """(L⁻¹U)ᵀ by LAPACK's dtbtrs on U's columns."""
    import scipy.linalg as sla

    return np.asarray(sla.lapack.dtbtrs(factor, ut.T, uplo="L", trans="N")[0]).T


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--number", type=int, default=2000)
    ap.add_argument("--steps", type=int, default=300)
    args = ap.parse_args()
    sim = Simulator(load_scenario("ring-mm-gravity"))
    run_gait(sim, args.steps)
    q, p = sim.q, sim.params
    it = sim._evaluate(q)
    springs, tendons = sim._springs, sim._tendon_force
    assert sim._friction is not None
    start = sim._friction.start
    rng = np.random.default_rng(0)
    xi = rng.normal(scale=1e-5, size=6 * sim.truss.n_modules)
    scales = sim._template_scales.reshape(-1)
    sink = np.zeros_like(q)
    assert sim._previous_q is not None and sim._older_q is not None
    before, older = sim._previous_q, sim._older_q
    pull = it.terms[sim.forces.index(tendons)].data
    dq = it.frame.expand(rng.normal(scale=1e-2, size=6 * sim.truss.n_modules))
    dense, rank_g, rank_k = np.zeros((48, 48)), rng.normal(size=(2, 12)), rng.uniform(1.0, 2.0, size=2)
    vertex_blocks = np.zeros((len(q), 3, 3))
    contact_stiffness = compiled.anchored_friction(q, start.at, start.anchors, start.caps, STICK_STIFFNESS, sink)[1]
    module_blocks, rank_pairs = np.zeros((sim.truss.n_modules, 6, 6)), np.array([[0, 5], [2, 3]])
    rank_dofs = np.concatenate([np.arange(6) + 6 * np.array([[0], [2]]), np.arange(6) + 6 * np.array([[5], [3]])], axis=1)
    taut_four = np.arange(4, dtype=np.int64)  # the rows of the first four tendons
    near_pairs = np.array([[0, 5], [2, 3], [4, 9]], np.int64)  # three candidate pairs that limit the move
    near_d, near_exact = np.array([1e-3, 5e-3, 2e-4]), np.ones(3, bool)
    candidate_d = np.random.default_rng(0).uniform(1e-3, 0.2, 400)  # a ring's broad-phase candidates: ~400 pairs
    band = sim._definite_factorization(it)[0]
    assert isinstance(band, BandedCholesky)
    band_rhs = np.ascontiguousarray(it.reduced_force.reshape(-1, 1))
    low_rank = rng.normal(size=(6, len(band.dofs)))  # Uᵀ
    cases: list[tuple[str, Callable[[], Any], Callable[[], Any]]] = [
        ("ground barrier", partial(compiled.ground_barrier, q, 0.0, p.gamma_n, p.ground_d_min, p.ground_d_max, DEFAULT_BETA_MAX), partial(numpy_ground, q, p.gamma_n, p.ground_d_min, p.ground_d_max)),
        ("tendons", partial(compiled.tendon_pull, q, tendons.pairs, tendons.max_lengths, p.gamma_t, 0.0, sink), partial(tendon_forces, q, tendons.pairs, tendons.max_lengths, p.gamma_t)),
        ("joint springs", partial(springs.add_joint_forces, q, sink), partial(springs.energy_gradient, q, False)),
        ("friction", partial(compiled.anchored_friction, q, start.at, start.anchors, start.caps, STICK_STIFFNESS, sink), partial(anchored_friction, q[start.at, :2], start.anchors, start.caps, STICK_STIFFNESS)),
        ("projected rigid move", partial(compiled.polar_move, it.frame.centre, it.frame.r, xi, sim._templates, scales, 1e-8), partial(kabsch_move, q, xi, sim._templates)),
        ("geometric stiffness", partial(compiled.geometric_stiffness, it.force, it.frame.r), partial(numpy_geometric, it.force, it.frame.r)),
        ("motion extrapolation", partial(compiled.polar_extrapolation, before, q, sim._templates, scales, 1e-8), partial(kabsch_extrapolation, before, q, sim._templates, sim._template_scales)),
        (
            "second-order motion extrapolation",
            partial(compiled.quadratic_extrapolation, older, before, q, sim._templates, scales, 1e-8),
            partial(kabsch_quadratic_extrapolation, older, before, q, sim._templates, sim._template_scales),
        ),
        (
            "slack tendons a move stretches",
            partial(compiled.stretched_slack, pull.tensions, pull.lengths, pull.directions, tendons.max_lengths, tendons.pairs, dq),
            partial(numpy_slack, pull.tensions, pull.lengths, pull.directions, tendons.max_lengths, tendons.pairs, dq),
        ),
        (
            "rank-one terms, 2 pairs into 48 × 48 (the gripper's dense matrix)",
            partial(compiled.add_rank_one, dense, rank_dofs, rank_g, rank_k),
            partial(numpy_rank_one, dense, rank_dofs, rank_g, rank_k),
        ),
        (
            "friction's tangential blocks into the vertex blocks",
            partial(compiled.add_planar_blocks, vertex_blocks, start.at, contact_stiffness),
            partial(numpy_planar_blocks, vertex_blocks, start.at, contact_stiffness),
        ),
        (
            "split rank-one terms, 2 pairs into the ring's 31 module blocks (its band)",
            partial(compiled.add_split_rank_one, module_blocks, rank_pairs, rank_g, rank_k),
            partial(numpy_split_rank_one, module_blocks, rank_pairs, rank_g, rank_k),
        ),
        (
            "reduced rows of 4 tendons a move stretches",
            partial(compiled.pair_direction_rows, it.frame.jac, tendons.pairs, taut_four, pull.directions, sim.truss.n_modules),
            partial(numpy_pair_rows, it.frame, tendons.pairs, taut_four, pull.directions),
        ),
        (
            "ground barrier into the total",
            partial(compiled.ground_barrier_into, q, 0.0, p.gamma_n, p.ground_d_min, p.ground_d_max, DEFAULT_BETA_MAX, sink),
            partial(ground_then_add, q, p, sink),
        ),
        (
            "gravity + external loads summed in the loop",
            partial(compiled.summed_constant_loads, sim._loads.gravity, sim._loads.external, q, sink),
            lambda: compiled.constant_loads(sim._loads.gravity + sim._loads.external, q, sink),
        ),
        ("all finite", partial(compiled.all_finite, q), lambda: bool(np.isfinite(q).all())),
        ("smallest of 400 candidate distances", partial(compiled.smallest, candidate_d), lambda: float(candidate_d.min())),
        (
            "state check: drift and widest joint gap",
            partial(compiled.state_extent, q, sim._start_centroid, sim._conn_first, sim._conn_second),
            partial(numpy_extent, q, sim._start_centroid, sim._conns),
        ),
        (
            "collision-safe step fraction, 3 candidate pairs",
            partial(compiled.collision_step_fraction, dq, near_pairs, near_d, near_exact, p.collision_d_min),
            partial(numpy_step_fraction, dq, near_pairs, near_d, p.collision_d_min),
        ),
        (
            f"banded solve of the reduced matrix ({len(band.dofs)} unknowns, kd {band.kd}, {band.u.shape[1]} low-rank columns)",
            partial(compiled.banded_solve, band._factor, band.dofs, band._vt, band._k, band_rhs),
            partial(lapack_band_solve, band._factor, band.dofs, band._vt, band._k, band_rhs),
        ),
        ("L⁻¹U of 6 low-rank columns on that band", partial(compiled.banded_forward, band._factor, low_rank.copy()), partial(lapack_forward, band._factor, low_rank)),
    ]
    checks = {
        "ground barrier": lambda got, want: np.testing.assert_allclose(got[0], want[0], rtol=0.0, atol=0.0),
        "tendons": lambda got, want: np.testing.assert_array_equal(got[0], want.forces),
        "friction": lambda got, want: np.testing.assert_array_equal(got[0], want.forces),
        "projected rigid move": lambda got, want: np.testing.assert_allclose(got[0], want, rtol=0.0, atol=1e-15),
        "geometric stiffness": lambda got, want: np.testing.assert_allclose(got[:, 3:, 3:], want, rtol=1e-13, atol=1e-15),
        "motion extrapolation": lambda got, want: np.testing.assert_allclose(got[0], want, rtol=0.0, atol=1e-15),
        "second-order motion extrapolation": lambda got, want: np.testing.assert_allclose(got[0], want, rtol=0.0, atol=1e-14),
        "slack tendons a move stretches": lambda got, want: np.testing.assert_array_equal(got[0], want),
        "reduced rows of 4 tendons a move stretches": lambda got, want: np.testing.assert_array_equal(got, want),
        "all finite": lambda got, want: np.testing.assert_equal(got, want),
        "state check: drift and widest joint gap": lambda got, want: np.testing.assert_array_equal(got, want),
        "collision-safe step fraction, 3 candidate pairs": lambda got, want: np.testing.assert_array_equal(got[0], want),
        cases[-2][0]: lambda got, want: np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-14),
    }
    print(f"ring-mm-gravity after {args.steps} gait steps; µs a call, best of {args.repeat} × {args.number}")
    print("| kernel | compiled µs | numpy µs | numpy / compiled |")
    print("|---|---|---|---|")
    for name, kernel, reference in cases:
        if name in checks:
            checks[name](kernel(), reference())
        t_kernel = best_us(kernel, args.repeat, args.number)
        t_numpy = best_us(reference, args.repeat, args.number)
        print(f"| {name} | {t_kernel:.1f} | {t_numpy:.1f} | {t_numpy / t_kernel:.1f} |")


if __name__ == "__main__":
    main()

"""The Newton loop's parts that need no simulator: its constants, iterates and moves, the
merit's change along a move, the semi-smooth re-solve at one-sided kinks and the Armijo line
search (docs/simulator.md, "The step"). ``integrator.Simulator`` drives them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import compiled
from .forcing import Activation, Force, Term
from .reduced import Factorization, RigidFrame, woodbury

__all__ = [
    "ARMIJO",
    "LINE_SEARCH_HALVINGS",
    "REST_FRACTION",
    "SHIFTS",
    "Direction",
    "Iterate",
    "energy_change",
    "joined_activations",
    "kinked_forces",
    "largest_norm",
    "line_search",
    "switched_move",
]

#: Armijo's sufficient-decrease constant of the line search.
ARMIJO = 1e-4
#: Halvings of a Newton move the line search tries before taking the shortest.
LINE_SEARCH_HALVINGS = 5
#: A step whose start moves less than this fraction of ``newton_tol`` under the last step's
#: factorization is at rest (``integrator.Simulator._update_at_rest``): the margin covers that
#: matrix's age.
REST_FRACTION = 0.1
#: Levenberg–Marquardt shifts tried on an indefinite Hessian, in units of k_joint per vertex
#: coordinate (the last with the geometric stiffness PSD-projected too).
SHIFTS = (1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0)


@dataclass(frozen=True)
class Iterate:
    """One Newton iterate: vertices ``q`` (V, 3) m, its rigid ``frame``, the total ``energy`` J
    and ``force`` (V, 3) N, and every force's :class:`~trussbot_core.forcing.Term` (in the
    simulator's force order)."""

    q: np.ndarray
    frame: RigidFrame
    energy: float
    force: np.ndarray
    terms: tuple[Term, ...]

    @property
    def reduced_force(self) -> np.ndarray:
        """Jᵀ ``force`` (6N,), read-only: computed at its first use and kept, since the rest
        check, the Newton move and each line search along it take the same one (kept in the
        instance's dict by hand: functools.cached_property takes a lock at every first use)."""
        reduced: np.ndarray | None = self.__dict__.get("_reduced_force")
        if reduced is None:
            reduced = self.__dict__["_reduced_force"] = self.frame.reduce_forces(self.force)
            reduced.flags.writeable = False
        return reduced


class Direction(NamedTuple):
    """A Newton move ``xi`` (6N,) and what solved it: the ``factorization`` of the step's matrix,
    the reduced force ``rhs`` (6N,) and the global low-rank terms ``rows`` (6N, m) with their
    ``stiffness`` (m,), for re-solves with more low-rank terms."""

    xi: np.ndarray
    factorization: Factorization
    rhs: np.ndarray
    rows: np.ndarray
    stiffness: np.ndarray
    #: the factorization is of the exact Hessian (no shift, G not projected)
    exact: bool
    #: J ``xi`` (V, 3) m and its largest row norm (the move's checks take them)
    moves: np.ndarray
    largest: float
    #: A⁻¹``rhs`` (6N,) by ``factorization`` alone: ``xi`` itself without global low-rank terms
    #: or switched ones (a re-solve with more low-rank terms starts from it)
    solved: np.ndarray


def energy_change(old: Iterate, new: Iterate) -> float:
    """E(new) − E(old), J: the potentials' difference, minus the work of the forces that are
    not a potential's gradient (the self-collision forces act along the contact direction, eq.
    8) along the move, by the trapezoid rule."""
    change = new.energy - old.energy
    work = [t.work_forces for it in (old, new) for t in it.terms if t.work_forces is not None]
    if not work:
        return change
    return change - 0.5 * float(np.einsum("vk,vk->", sum(work), new.q - old.q))


def largest_norm(v: np.ndarray) -> float:
    """Largest row norm of ``v`` (K, 3) (0 for K = 0; NaN if ``v`` holds one)."""
    return float(compiled.largest_row_norm(np.ascontiguousarray(v, dtype=float)))


def switched_move(plain: Direction, activations: Activation | None) -> np.ndarray | None:
    """ξ with ``activations`` (the terms the plain move would switch to their stiff branch)
    added to the model as ½c(e + gᵀξ)²: stiffness c g gᵀ and the force −c·e·g, by Woodbury on
    the plain move's factors. None without activations, or if that move does not descend from
    the iterate (across a kink it need not; the line search needs a descent direction)."""
    if activations is None:
        return None
    if plain.rows.shape[1]:
        rows = np.hstack([plain.rows, activations.rows])
        stiffness = np.concatenate([plain.stiffness, activations.stiffness])
    else:  # no global low-rank terms (the usual case): the activations' own arrays
        rows, stiffness = activations.rows, activations.stiffness
    a_inv_rows = np.asarray(plain.factorization.solve(rows)).reshape(rows.shape)
    # A⁻¹(rhs − R·pull) = A⁻¹rhs − (A⁻¹R)·pull: the plain move's A⁻¹rhs is not solved again
    pull = activations.stiffness * activations.offset
    switched = woodbury(plain.solved - a_inv_rows[:, plain.rows.shape[1] :] @ pull, a_inv_rows, rows, stiffness)
    return switched if float(plain.rhs @ switched) > 0.0 else None


def kinked_forces(forces: list[Force]) -> list[tuple[int, Force]]:
    """(index, force) of the ``forces`` with a one-sided kink (those that override
    ``Force.activations``; the others never switch a term on), in their order."""
    return [(i, force) for i, force in enumerate(forces) if type(force).activations is not Force.activations]


def joined_activations(kinked: list[tuple[int, Force]], it: Iterate, dq: np.ndarray, retry: bool) -> Activation | None:
    """The terms that the move ``dq`` (V, 3) m from ``it`` would switch on, of every force of
    ``kinked`` (:func:`kinked_forces`: (index among the iterate's terms, force)) whose
    ``activate_on_retry`` is ``retry``, joined in that order (or None)."""
    terms = it.terms
    found = [a for i, force in kinked if force.activate_on_retry == retry and (a := force.activations(terms[i], it.frame, dq)) is not None]
    if not found:
        return None
    if len(found) == 1:
        return found[0]
    return Activation(np.hstack([a.rows for a in found]), np.concatenate([a.stiffness for a in found]), np.concatenate([a.offset for a in found]))


def line_search(it: Iterate, xi: np.ndarray, scale: float, halvings: int, trial: Callable[[np.ndarray], Iterate]) -> tuple[Iterate, bool]:
    """The iterate along the Newton direction ``xi`` from ``it`` (``trial`` evaluates the move
    by a given ξ) and whether it met Armijo's condition: the first of the lengths ``scale``,
    ``scale``/2, … (at most ``halvings`` halvings) that lowers the energy by Armijo's
    condition, else the shortest (the barrier forces act along the contact direction, not
    exactly along the gradient of their potential, so near contacts the energy is a slightly
    inconsistent merit and must not stall the loop)."""
    slope = float(it.reduced_force @ xi)  # −dE/dα at α = 0 (> 0: descent)
    alpha = scale
    found = it
    for _ in range(halvings + 1):
        found = trial(alpha * xi)
        if energy_change(it, found) <= -ARMIJO * alpha * slope:
            return found, True
        alpha *= 0.5
    return found, False

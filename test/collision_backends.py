"""Narrow phases the tests and bench/bench_collision.py compare with the production ones.

python-fcl (a test extra, ``pip install .[test]``) is a second, independent GJK/EPA: the coal
backend and the exact numpy geometry are checked against it where it is installed. Import as
``from collision_backends import FclNarrow`` (pytest puts test/ on sys.path; the bench adds it).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["HAVE_FCL", "FclNarrow", "narrow"]

try:
    import fcl  # noqa: F401

    HAVE_FCL = True
except ImportError:  # python-fcl is a test extra: compare only coal and numpy without it
    HAVE_FCL = False


class FclNarrow:
    """python-fcl as a narrow phase (``SelfCollision(..., backend=FclNarrow())``): one
    ``fcl.Convex`` + ``CollisionObject`` per involved module and call (python-fcl cannot update
    a convex's vertices in place, so it is rebuilt every call)."""

    _FACES = np.array([3, 1, 2, 3, 3, 0, 3, 2, 3, 0, 1, 3, 3, 0, 2, 1])

    def __init__(self) -> None:
        import fcl

        self._fcl = fcl
        self._req = fcl.DistanceRequest(
            enable_nearest_points=True,
            enable_signed_distance=True,
            gjk_solver_type=fcl.GJKSolverType.GST_INDEP,
        )

    def __call__(
        self, mods: np.ndarray, pairs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        fcl = self._fcl
        used = np.unique(pairs)
        objs: dict[int, Any] = {
            int(m): fcl.CollisionObject(fcl.Convex(mods[m], 4, self._FACES)) for m in used
        }
        k = pairs.shape[0]
        d = np.empty(k)
        pa = np.empty((k, 3))
        pb = np.empty((k, 3))
        for n, (i, j) in enumerate(pairs.tolist()):
            res = fcl.DistanceResult()
            d[n] = fcl.distance(objs[i], objs[j], self._req, res)
            pa[n], pb[n] = res.nearest_points
        return d, pa, pb


def narrow(name: str) -> str | FclNarrow:
    """What ``SelfCollision(backend=...)`` takes for a backend named in the tests: the production
    names as they are, ``"fcl"`` as an :class:`FclNarrow`."""
    return FclNarrow() if name == "fcl" else name

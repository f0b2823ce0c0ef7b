"""Module–module self-collision: broad phase, narrow phase (GJK or exact numpy geometry) and
barrier forces (the paper's Sec. III-B; docs/collision.md).

- :mod:`.broad`: candidate pairs by centroid distance;
- :mod:`.narrow`: signed distances and closest points (backends, open frames, the
  separating-axis bound);
- :mod:`.exact`: the exact numpy geometry of solid tetrahedra (the ``numpy`` backend);
- :mod:`.features`: barycentric weights and the closest feature of a point;
- :mod:`.result`: what a detection returns;
- :mod:`.contact`: :class:`SelfCollision`, which runs them.
"""

from .broad import BRUTE_FORCE_MAX_MODULES, brute_force_pairs
from .contact import DEFAULT_D_MAX, DEFAULT_D_MIN, DEFAULT_GAMMA_BETA, SelfCollision
from .exact import segment_closest_points, tetra_distance_reference
from .features import FEATURE_TOLERANCE, barycentric_weights, closest_vertex_sets, regular_barycentric_weights
from .narrow import FrameNarrow, separation_lower_bounds
from .result import CollisionForces, CollisionResult

__all__ = [
    "BRUTE_FORCE_MAX_MODULES",
    "DEFAULT_D_MAX",
    "DEFAULT_D_MIN",
    "DEFAULT_GAMMA_BETA",
    "FEATURE_TOLERANCE",
    "CollisionForces",
    "CollisionResult",
    "FrameNarrow",
    "SelfCollision",
    "barycentric_weights",
    "brute_force_pairs",
    "closest_vertex_sets",
    "regular_barycentric_weights",
    "segment_closest_points",
    "separation_lower_bounds",
    "tetra_distance_reference",
]

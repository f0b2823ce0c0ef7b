"""Linear algebra in rigid-module coordinates: ξ (6N,) = per module (δt, δθ).

A vertex v of module i moves by δp_v = δt_i + δθ_i × r_v, r_v = p_v − c_i (c_i the centroid),
i.e. δp_v = J_v ξ_i with J_v = [I, −[r_v]×] (3 × 6). Vertex-space stiffness terms are reduced
block by block, JᵀHJ, without forming the (3V, 6N) J: a spring block B (3 × 3) between vertices
a (module i) and b (module j) adds J_aᵀBJ_a to (i, i), J_bᵀBJ_b to (j, j) and −J_aᵀBJ_b to
(i, j); per-vertex terms D add J_vᵀDJ_v to their module's diagonal block. All of these are
small batched matrix products of the vertex Jacobians, scattered into the matrix through
positions computed once per topology.

Systems whose joints allow a narrow band (``band_order``, ``BANDED_RATIO``) are assembled in
LAPACK band storage and Cholesky-factorized banded, with the couplings outside the band (tendons
between distant modules, collision pairs) as a low-rank Woodbury term (``BandedCholesky``).
Otherwise small systems (≤ ``DENSE_MAX`` unknowns) are assembled dense and Cholesky-factorized
(LAPACK); larger ones go into a fixed sparse pattern and a sparse LU (SuperLU, minimum-degree
ordering).
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable, Sequence
from typing import NamedTuple, Protocol, TypeVar

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import compiled

#: Reduced systems up to this many unknowns (40 modules) use dense Cholesky, larger ones the
#: sparse LU: the crossover of the two (bench/bench_sim.py, docs/performance.md).
DENSE_MAX = 240

#: Systems whose joints allow a module order of half-bandwidth kd with kd + 1 ≤ n / BANDED_RATIO
#: are factorized banded (LAPACK's band Cholesky, ~n·kd² flops against n³/3 dense): the 31-ring
#: (kd = 29, n = 186) 3× faster than dense potrf, chains (kd = 17) several times faster than
#: the sparse LU. Couplings outside the band become a low-rank Woodbury term of rank r; above
#: r = min(n / 4, 2·kd) the dense or sparse factorization is used instead for that step.
BANDED_RATIO = 4


class RigidFrame:
    """Lever arms of every vertex about its module centroid at one configuration ``q`` (4N, 3).

    ``centre`` (N, 3) module centroids, m; ``r`` (V, 3) lever arms, m; ``jac`` (V, 3, 6) the
    vertex Jacobians J_v = [I, −[r_v]×] (δp_v = J_v ξ_i), so that a module's (12, 6) Jacobian is
    ``jac.reshape(N, 12, 6)[i]``.
    """

    def __init__(self, q: np.ndarray) -> None:
        self.n_modules = len(q) // 4
        self.centre, self.r, self.jac = compiled.rigid_frame(np.ascontiguousarray(q, dtype=float))
        self._module_jac = self.jac.reshape(self.n_modules, 12, 6)
        self._module_gram: np.ndarray | None = None

    def module_gram(self) -> np.ndarray:
        """(N, 6, 6) Σ_v J_vᵀJ_v of each module: the metric of a Levenberg–Marquardt shift on the
        vertex coordinates (``ReducedAssembler._shifted``), computed at its first use and kept:
        every shift tried at this configuration takes it."""
        if self._module_gram is None:
            self._module_gram = np.swapaxes(self._module_jac, 1, 2) @ self._module_jac
        return self._module_gram

    def reduce_forces(self, f: np.ndarray) -> np.ndarray:
        """Jᵀf (6N,): net force and torque about the centroid per module, for f (V, 3) N."""
        return np.asarray((f.reshape(self.n_modules, 1, 12) @ self._module_jac).ravel())

    def expand(self, xi: np.ndarray) -> np.ndarray:
        """J ξ (V, 3): linearised vertex displacements of module motions ``xi`` (6N,) or (6N, k)."""
        moved = self._module_jac @ xi.reshape(self.n_modules, 6, -1)  # (N, 12, k)
        return np.asarray(moved.reshape(-1, 3) if xi.ndim == 1 else moved.reshape(-1, 3, moved.shape[-1]))

    def expand_at(self, xi: np.ndarray, vertices: np.ndarray) -> np.ndarray:
        """(K, 3) linearised displacements J_v ξ of ``vertices`` (K,) only, for ``xi`` (6N,)."""
        moved = self.jac.take(vertices, axis=0) @ xi.reshape(self.n_modules, 6).take(vertices // 4, axis=0)[:, :, None]
        return np.asarray(moved[:, :, 0])

    def direction_rows(self, vertices: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(6N, K): column k is J_vᵀd for vertex v = ``vertices[k]`` and unit ``directions[k]``
        (K, 3): a unit force along d at v as its module's net force and torque."""
        out = np.zeros((6 * self.n_modules, len(vertices)))
        out[6 * (vertices // 4)[:, None] + np.arange(6), np.arange(len(vertices))[:, None]] = np.einsum("kcj,kc->kj", self.jac.take(vertices, axis=0), directions)
        return out

    def rows(self, vertices: np.ndarray, axes: np.ndarray) -> np.ndarray:
        """(6N, K) columns Jᵀe for unit vectors e on coordinate ``axes`` of ``vertices`` (K,)."""
        out = np.zeros((6 * self.n_modules, len(vertices)))
        col = np.arange(len(vertices))
        base = 6 * (vertices // 4)
        out[base[:, None] + np.arange(6)[None, :], col[:, None]] = self.jac[vertices, axes, :]
        return out


def diagonal_blocks(axes: np.ndarray) -> np.ndarray:
    """(V, 3, 3) new vertex blocks with per-axis stiffness ``axes`` (V, 3) N/m on their diagonals."""
    blocks = np.zeros((len(axes), 3, 3))
    blocks.reshape(-1, 9)[:, ::4] = axes  # the diagonals as a strided view (no fancy index)
    return blocks


class Factorization(Protocol):
    def solve(self, rhs: np.ndarray) -> np.ndarray: ...


class DenseCholesky:
    """Cholesky factorization (LAPACK potrf/potrs, lower triangle) of a dense SPD matrix ``mat``
    (n, n), which is kept (its shifted copies are factorized from it)."""

    def __init__(self, mat: np.ndarray, shift: float = 0.0) -> None:
        self.mat = mat
        #: the Levenberg–Marquardt shift (N/m) ``mat`` holds (``ReducedAssembler.assemble``)
        self.shift = shift
        factor, info = _potrf(mat, lower=1, clean=0, overwrite_a=0)
        if info != 0:
            raise np.linalg.LinAlgError(f"reduced matrix not positive definite (potrf info {info})")
        self._factor = factor

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """A⁻¹ rhs for rhs (n,) or (n, k)."""
        x, info = _potrs(self._factor, rhs, lower=1)
        if info != 0:
            raise ValueError(f"potrs failed (info {info})")
        return np.asarray(x)


_potrf, _potrs, _gesv = sla.get_lapack_funcs(("potrf", "potrs", "gesv"), (np.zeros(1),))


class BandedCholesky:
    """Factorization of A = B + U C Uᵀ: B banded in a permuted unknown order, U C Uᵀ low rank.

    ``band`` (kd + 1) · n + 1 values: B's lower band in LAPACK's 'L' band storage (kd + 1, n),
    Fortran order (row d the d-th subdiagonal: entry (j + d, j) at j·(kd + 1) + d), then one spare
    slot that collects the upper-triangle values the assembly writes there. ``dofs`` (n,): the natural index of each
    permuted unknown. ``u`` (n, r) in permuted order, ``c`` (r, r): the far couplings (tendons
    between distant modules, collision pairs) that do not fit in the band, applied by the
    Woodbury identity (B + UCUᵀ)⁻¹ = B⁻¹ − B⁻¹U (I + C UᵀB⁻¹U)⁻¹ C UᵀB⁻¹ (no C⁻¹: C may be
    singular). With B = LLᵀ (LAPACK's band Cholesky, ``compiled.band_cholesky``) and V = L⁻¹U, a solve is
    x = L⁻ᵀ(y − V K Vᵀy), y = L⁻¹b, K = (I + C VᵀV)⁻¹ C: two banded triangular solves, as for B
    alone (compiled: ``compiled.banded_forward`` makes V, ``compiled.banded_solve`` a solve).
    """

    def __init__(
        self,
        band: np.ndarray,
        kd: int,
        dofs: np.ndarray,
        u: np.ndarray,
        c: np.ndarray,
        shift: float = 0.0,
        shift_at: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """``shift`` σ (N/m): the Levenberg–Marquardt shift the factorization holds
        (``ReducedAssembler.assemble``). With ``shift_at`` = (the band slots of the module
        diagonal blocks (36 N,), each module's Σ_v J_vᵀJ_v (N, 6, 6)) σ is not in ``band`` yet and
        is added there (``ReducedAssembler._shifted``'s sum); without it ``band`` holds it. One
        compiled call (``compiled.banded_cholesky``, scipy's own LAPACK); only a singular VᵀV
        leaves the low-rank part's definiteness to the eigenvalues, in numpy
        (``_capacitance_definite``)."""
        self.band, self.kd, self.dofs, self.u, self.c = band, kd, dofs, u, c
        self.shift = shift
        n = len(dofs)
        diagonals, grams = shift_at if shift_at is not None and shift != 0.0 else (_NO_SLOTS, _NO_GRAM)
        c = np.ascontiguousarray(c, dtype=float)
        outcome, factor, vt, k = compiled.banded_cholesky(band, kd, np.ascontiguousarray(u.T, dtype=float), c, shift if len(diagonals) else 0.0, diagonals, grams)
        if outcome == compiled.BAND_NOT_DEFINITE:
            raise np.linalg.LinAlgError("reduced matrix not positive definite (band Cholesky)")
        if outcome == compiled.LOW_RANK_NOT_DEFINITE:
            raise np.linalg.LinAlgError("reduced matrix not positive definite (its low-rank part makes it indefinite)")
        if outcome == compiled.CAPACITANCE_SINGULAR:
            raise np.linalg.LinAlgError("singular Woodbury capacitance (gesv)")
        if outcome == compiled.GRAM_SINGULAR:
            k = _singular_gram_capacitance(vt, c)
        self._factor = factor  # (kd + 1, n), Fortran order
        self._vt = vt if len(vt) else _NO_LOW_RANK[n]  # (r, n) (L⁻¹U)ᵀ
        self._k = k if len(vt) else _NO_CAPACITANCE  # (r, r) (I + C VᵀV)⁻¹ C

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """A⁻¹ rhs for rhs (n,) or (n, k), in the natural order (one compiled pass:
        ``compiled.banded_solve``)."""
        columns = np.ascontiguousarray(rhs, dtype=float).reshape(len(self.dofs), -1)
        return compiled.banded_solve(self._factor, self.dofs, self._vt, self._k, columns).reshape(rhs.shape)


class _EmptyLowRank(dict[int, np.ndarray]):
    """The (0, n) Vᵀ of a band without a low-rank part, made once per size."""

    def __missing__(self, n: int) -> np.ndarray:
        self[n] = np.zeros((0, n))
        return self[n]


_NO_LOW_RANK = _EmptyLowRank()
_NO_CAPACITANCE = np.zeros((0, 0))
_NO_GRAM = np.zeros((0, 6, 6))  # the module grams ``BandedCholesky`` passes where it adds no shift (not read)
_NO_SLOTS = np.zeros(0, np.int64)


def _singular_gram_capacitance(vt: np.ndarray, c: np.ndarray) -> np.ndarray:
    """K = (I + C VᵀV)⁻¹C (r, r) for Vᵀ ``vt`` (r, n) whose VᵀV is singular, where the low-rank
    part's definiteness needs the eigenvalues of I + C VᵀV (``_capacitance_definite``);
    LinAlgError where it makes the matrix indefinite or the capacitance is singular."""
    gram = vt @ vt.T
    capacitance = _identity(len(c)) + c @ gram
    if not _capacitance_definite(capacitance, gram, c):
        raise np.linalg.LinAlgError("reduced matrix not positive definite (its low-rank part makes it indefinite)")
    _, _, k, info = _gesv(capacitance, c)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular Woodbury capacitance (gesv info {info})")
    return np.ascontiguousarray(k)


_IDENTITIES: dict[int, np.ndarray] = {}


def _identity(r: int) -> np.ndarray:
    """The (r, r) identity (read-only), made once per size: the Woodbury terms take it at every
    factorization."""
    eye = _IDENTITIES.get(r)
    if eye is None:
        eye = _IDENTITIES[r] = np.eye(r)
        eye.flags.writeable = False
    return eye


def _capacitance_definite(capacitance: np.ndarray, gram: np.ndarray, c: np.ndarray) -> bool:
    """Whether A = L(I + VCVᵀ)Lᵀ is positive definite: iff every eigenvalue of the capacitance
    I + C G (G = VᵀV, PSD; real, C symmetric) is positive (B's definiteness alone does not tell:
    C may be negative). Where G = RᵀR (Cholesky) they are those of the symmetric I + R C Rᵀ
    (C RᵀR and R C Rᵀ have the same eigenvalues), so a Cholesky decides it; a singular G takes
    the eigenvalues themselves."""
    factor, info = _potrf(gram, lower=0, clean=1, overwrite_a=0)
    if info != 0:
        return bool(np.linalg.eigvals(capacitance).real.min() > 0.0)
    symmetric = _identity(len(c)) + factor @ c @ factor.T
    return bool(_potrf(symmetric, lower=1, clean=0, overwrite_a=1)[1] == 0)


def band_order(module_pairs: np.ndarray, n_modules: int) -> tuple[np.ndarray, int]:
    """Module order (N,) of least bandwidth for coupled ``module_pairs`` (K, 2), and that
    bandwidth (the largest distance of a coupled pair in the order). Candidates: the natural
    order (chains), its two ends interleaved 0, N−1, 1, N−2, … (rings: 4 instead of the natural
    N − 2) and reverse Cuthill–McKee (anything else)."""
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    graph = sp.csr_matrix((np.ones(len(module_pairs)), (module_pairs[:, 0], module_pairs[:, 1])), shape=(n_modules, n_modules))
    interleaved = np.column_stack([np.arange(n_modules), np.arange(n_modules)[::-1]]).ravel()
    candidates = [
        np.arange(n_modules),
        interleaved[np.sort(np.unique(interleaved, return_index=True)[1])],
        np.asarray(reverse_cuthill_mckee(graph + graph.T, symmetric_mode=True), dtype=np.int64),
    ]

    def bandwidth(order: np.ndarray) -> int:
        pos = np.empty(n_modules, np.int64)
        pos[order] = np.arange(n_modules)
        return int(np.max(np.abs(pos[module_pairs[:, 0]] - pos[module_pairs[:, 1]]), initial=0))

    best = min(candidates, key=bandwidth)
    return best, bandwidth(best)


def factorize_sparse(mat: sp.spmatrix) -> spla.SuperLU:
    """Sparse LU of a symmetric positive definite matrix (minimum-degree ordering on AᵀA+A,
    symmetric mode, no pivoting: about twice as fast as SuperLU's defaults here)."""
    return spla.splu(sp.csc_matrix(mat), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})


class _Slots(NamedTuple):
    """Where assembled values go (matrix positions, band positions or sparse data indices)."""

    fixed: np.ndarray  # (36·(N + 2M),) module diagonal blocks, then joint blocks (i, j), (j, i)
    pairs: np.ndarray  # (T, 144) the (12, 12) block of each non-joint pair
    # (the band keeps only each joint's lower-triangle block: its ``fixed`` is (36·(N + M),),
    # module diagonals then the block (i, j) of each joint (a, b) oriented by ``lower_joint_ends``)

    @classmethod
    def of(cls, layout: tuple[np.ndarray, ...]) -> _Slots:
        """From the four layout parts (module diagonals, joints (i, j), (j, i), block pairs)."""
        return cls(np.concatenate([part.ravel() for part in layout[:3]]), layout[3])

    def module_diagonals(self, n_modules: int) -> np.ndarray:
        """(N, 36) slots of each module's diagonal block."""
        return self.fixed[: 36 * n_modules].reshape(n_modules, 36)


def _block_keys(bi: np.ndarray, bj: np.ndarray, n: int) -> np.ndarray:
    """(K, 36) flat positions (row·n + col) of the 6 × 6 blocks (bi, bj) of modules in an n × n matrix."""
    rows = (6 * bi)[:, None, None] + np.arange(6)[None, :, None]
    cols = (6 * bj)[:, None, None] + np.arange(6)[None, None, :]
    return (rows.astype(np.int64) * n + cols).reshape(len(bi), 36)


class ReducedAssembler:
    """Assembles JᵀHJ for fixed vertex pairs (springs) plus per-vertex stiffness.

    ``pairs`` (P, 2) vertex indices of springs. The first ``joints`` of them are isotropic
    springs k_joint·I (zero rest length, the joints): their blocks are fixed and never passed.
    The others (tendons) get a 3×3 block at every ``assemble``. Extra rank-one terms
    (collisions) can be added per call.

    Everything topology-dependent is built here once: the positions of every 6 × 6 block in the
    matrix (dense), its band (``banded``: modules in ``band_order`` of the joints; tendons
    between modules farther apart in that order, and collision terms, become the low-rank part
    of a ``BandedCholesky``) or in the fixed sparse pattern, and the joint count of every vertex. A
    spring block B between vertices a (module i) and b (module j) adds J_aᵀBJ_a to block
    (i, i), J_bᵀBJ_b to (j, j) and −J_aᵀBJ_b to (i, j); the diagonal ones are summed per
    vertex first (kI per joint end, with the vertex stiffness), so that each module's diagonal
    block is one product J_iᵀ D J_i of its (12, 6) Jacobian.
    """

    def __init__(self, pairs: np.ndarray, n_modules: int, reuse: bool = True, joints: int = 0, k_joint: float = 0.0) -> None:
        self.n = 6 * n_modules
        self.dense = self.n <= DENSE_MAX
        self.reuse = reuse
        self._stale: StaleFactorization | None = None
        self.pairs = pairs
        self.joints = joints
        self.k_joint = k_joint
        n_vertices = 4 * n_modules
        jp, bp = pairs[:joints], pairs[joints:]
        #: (V,) k_joint × the number of joints at each vertex: their share of the vertex diagonal
        self._joint_diag = k_joint * np.bincount(jp.ravel(), minlength=n_vertices).astype(float)
        #: what ``compiled.scatter_reduced_blocks`` also takes: (2, M) joint ends, (T, 2) block
        #: pairs; zeros for absent module or joint blocks
        self._joint_ends = np.ascontiguousarray(jp.T, dtype=np.int64)
        self._block_pairs = np.ascontiguousarray(bp, dtype=np.int64)
        self._no_module_blocks = np.zeros((n_modules, 6, 6))
        self._no_joint_blocks = np.zeros((len(jp), 6, 6))
        self._unswapped = np.zeros(len(jp), dtype=bool)
        modules = np.arange(n_modules)
        ji, jj = jp[:, 0] // 4, jp[:, 1] // 4
        bi, bj = bp[:, 0] // 4, bp[:, 1] // 4
        n = self.n
        # value layout of every assembly: module diagonals, joint blocks (i, j) and (j, i), then
        # per block pair its (12, 12) = [[ii, ij], [ji, jj]]
        pair_dofs = np.concatenate([6 * bi[:, None] + np.arange(6), 6 * bj[:, None] + np.arange(6)], axis=1)  # (T, 12)
        self._layout: tuple[np.ndarray, ...] = (
            _block_keys(modules, modules, n),
            _block_keys(ji, jj, n),
            _block_keys(jj, ji, n),
            (pair_dofs[:, :, None] * n + pair_dofs[:, None, :]).reshape(-1, 144),
        )
        keys = np.concatenate([k.ravel() for k in self._layout])
        #: where the values go in a dense matrix (flat positions) ...
        self._dense_slots = _Slots.of(self._layout)
        #: ... in the matrix of the dense or sparse path (dense positions or sparse data indices) ...
        self._slots = self._dense_slots
        #: ... and in the band (banded systems)
        self._band: _Slots | None = None
        order, width = band_order(np.column_stack([ji, jj]), n_modules)
        self.kd = 6 * width + 5
        #: the band's spare slot, after its (kd + 1)·n values: the upper-triangle entries the
        #: assembly writes go there, and nothing reads it
        self._spare_slot = (self.kd + 1) * n
        self.banded = (self.kd + 1) * BANDED_RATIO <= n
        if self.banded:
            position = np.empty(n_modules, np.int64)
            position[order] = np.arange(n_modules)
            #: (T,) tendons whose modules are too far apart in the band order: low-rank terms
            self._far = np.abs(position[bi] - position[bj]) > width
            self._dofs = (6 * order[:, None] + np.arange(6)).ravel()
            self._dof_position = np.empty(n, np.int64)
            self._dof_position[self._dofs] = np.arange(n)
            # each joint's block in the lower triangle of the band: (i, j) with i later in the order
            later = position[ji] > position[jj]
            #: (2, M) the joint ends (a, b) swapped where needed so that −k J_aᵀJ_b is that block
            self._lower_joint_ends = np.ascontiguousarray(np.where(later, jp.T, jp[:, ::-1].T), dtype=np.int64)
            self._joint_swapped = ~later
            lower_i, lower_j = self._lower_joint_ends // 4
            band_fixed = [self._band_slots(self._layout[0]), self._band_slots(_block_keys(lower_i, lower_j, n))]
            self._band = _Slots(np.concatenate([part.ravel() for part in band_fixed]), self._band_slots(self._layout[3]))
            #: (36 N,) the band slots of the module diagonal blocks, where a shift goes
            self._band_diagonals = np.ascontiguousarray(self._band.module_diagonals(n_modules).ravel(), dtype=np.int64)
            #: (T, 12) permuted unknowns of each non-joint pair's two modules
            self._pair_positions = self._pair_dofs(np.column_stack([bi, bj]))
        if not self.dense:
            unique, inverse = np.unique(keys, return_inverse=True)
            self._indices = (unique % n).astype(np.int32)
            self._indptr = np.searchsorted(unique // n, np.arange(n + 1)).astype(np.int32)
            self._size = len(unique)
            sizes = np.cumsum([0] + [k.size for k in self._layout])
            self._slots = _Slots.of(tuple(inverse[lo:hi].reshape(k.shape) for lo, hi, k in zip(sizes[:-1], sizes[1:], self._layout, strict=True)))

    def assemble(
        self,
        frame: RigidFrame,
        pair_blocks: np.ndarray,
        diag_blocks: np.ndarray,
        rank_one: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        reuse: bool = True,
        which: np.ndarray | None = None,
        module_blocks: np.ndarray | None = None,
        joint_blocks: np.ndarray | None = None,
        shifts: Sequence[float] = (0.0,),
        joint_gap_blocks: np.ndarray | None = None,
    ) -> Factorization:
        """Factorization of JᵀHJ (``reuse``: may be a stale LU + CG, see ``StaleFactorization``;
        pass False for one-off matrices so they do not displace the step's cached LU).

        ``pair_blocks`` (K, 3, 3) N/m for the non-joint pairs ``which`` (K,) (indices among
        them; default all); the others add nothing. ``diag_blocks`` (V, 3) N/m: per-vertex
        stiffness on x, y, z, or (V, 3, 3) full blocks. ``rank_one`` = (module pairs (K, 2),
        g (K, 12) reduced gradients, k (K,) N/m) adds k·g gᵀ on the two modules' 12 unknowns.
        ``module_blocks`` (N, 6, 6), if given, is added to each module's diagonal block as it is
        (terms that live in rigid-motion coordinates, e.g. the rotational geometric stiffness);
        ``joint_blocks`` (M, 6, 6), if given, to each joint's off-diagonal block (rows the module of
        its first vertex, columns that of its second; e.g. the joints' torsion springs);
        ``joint_gap_blocks`` (M, 3, 3), if given, a symmetric stiffness on each joint's gap
        p_a − p_b, added to the joint's own k_joint·I (e.g. the bands' preload).
        ``shifts`` (N/m): Levenberg–Marquardt shifts σ tried in turn, JᵀHJ + σJᵀJ (σ on every
        vertex coordinate), until one is positive definite (np.linalg.LinAlgError if none):
        the matrix is assembled once and only its module diagonal blocks change per shift."""
        which = np.arange(len(self.pairs) - self.joints) if which is None else which
        if self.banded:
            banded = self._assemble_banded(frame, pair_blocks, diag_blocks, rank_one, which, module_blocks, joint_blocks, shifts, joint_gap_blocks)
            if banded is not None:
                return banded
        if self.dense:
            mat = self._scatter(frame, pair_blocks, which, diag_blocks, self._slots, self.n * self.n, module_blocks, joint_blocks, joint_gap_blocks).reshape(self.n, self.n)
            if rank_one is not None:
                _add_rank_one(mat, *rank_one)
            return _first_definite(shifts, lambda shift: DenseCholesky(self._shifted(mat.ravel(), frame, shift, self._dense_slots).reshape(mat.shape), shift))
        data = self._shifted(self._scatter(frame, pair_blocks, which, diag_blocks, self._slots, self._size, module_blocks, joint_blocks, joint_gap_blocks), frame, shifts[0], self._slots)
        sparse = sp.csc_matrix((data, self._indices, self._indptr), shape=(self.n, self.n))
        if rank_one is not None:
            sparse = (sparse + _rank_one_sparse(self.n, *rank_one)).tocsc()
        return self._reusing(sparse) if (self.reuse and reuse) else factorize_sparse(sparse)

    def _band_slots(self, keys: np.ndarray) -> np.ndarray:
        """Band positions (``BandedCholesky`` layout: entry (i, j), i ≥ j, at j·(kd + 1) + i − j) of
        natural flat matrix positions ``keys``; upper-triangle entries go to the spare slot (kd + 1)·n."""
        n = self.n
        i, j = self._dof_position[keys // n], self._dof_position[keys % n]
        return np.where(i >= j, j * (self.kd + 1) + (i - j), self._spare_slot)

    def _assemble_banded(
        self,
        frame: RigidFrame,
        pair_blocks: np.ndarray,
        diag_blocks: np.ndarray,
        rank_one: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
        which: np.ndarray,
        module_blocks: np.ndarray | None = None,
        joint_blocks: np.ndarray | None = None,
        shifts: Sequence[float] = (0.0,),
        joint_gap_blocks: np.ndarray | None = None,
    ) -> BandedCholesky | None:
        """Banded part + low-rank far terms; None if there are too many of those to pay off.

        A far coupling k·g gᵀ (g = (g_i, g_j) on two modules' unknowns) is split as
        2k·(g_i g_iᵀ + g_j g_jᵀ) in the band minus the low-rank k·h hᵀ, h = (g_i, −g_j): the band
        is then A plus a PSD term, so it is positive definite whenever A is (with the whole
        coupling outside, the band can lose definiteness: the geometric stiffness of a
        tendon's pull is balanced only by that tendon's own stiffness). One compiled call
        (``compiled.assemble_band``) makes the band, Uᵀ and C."""
        if self._band is None:
            return None
        pairs, grads, k = _NO_RANK_ONE if rank_one is None else rank_one
        full = diag_blocks.ndim == 3
        fitted, band, ut, c = compiled.assemble_band(
            frame.jac,
            _NO_AXES if full else np.ascontiguousarray(diag_blocks, dtype=float),
            np.ascontiguousarray(diag_blocks, dtype=float) if full else _NO_VERTEX_BLOCKS,
            self._joint_diag,
            self._no_module_blocks if module_blocks is None else np.ascontiguousarray(module_blocks, dtype=float),
            self._lower_joint_ends,
            self.k_joint,
            self._no_joint_blocks if joint_blocks is None else np.ascontiguousarray(joint_blocks, dtype=float),
            self._joint_swapped,
            _NO_GAP_BLOCKS if joint_gap_blocks is None else np.ascontiguousarray(joint_gap_blocks, dtype=float),
            self._block_pairs,
            self._far,
            np.ascontiguousarray(which, dtype=np.int64),
            np.ascontiguousarray(pair_blocks, dtype=float).reshape(-1, 3, 3),
            self._pair_positions,
            np.ascontiguousarray(pairs, dtype=np.int64),
            np.ascontiguousarray(grads, dtype=float),
            np.ascontiguousarray(k, dtype=float),
            self._dof_position,
            self._band.fixed,
            self._band.pairs,
            self._spare_slot,
            min(self.n // 4, 2 * self.kd),
        )
        if not fitted:
            return None
        diagonals = self._band_diagonals
        return _first_definite(shifts, lambda shift: BandedCholesky(band, self.kd, self._dofs, ut.T, c, shift, (diagonals, frame.module_gram()) if shift else None))

    def _shifted(self, values: np.ndarray, frame: RigidFrame, shift: float, slots: _Slots) -> np.ndarray:
        """``values`` (a matrix, band or sparse data in ``slots``' layout) plus σJᵀJ: σ =
        ``shift`` N/m on every vertex coordinate, Σ_v J_vᵀJ_v in each module's diagonal block
        (``values`` itself at σ = 0)."""
        if shift == 0.0:
            return values
        change = shift * frame.module_gram()
        return values + np.bincount(slots.module_diagonals(self.n // 6).ravel(), weights=change.ravel(), minlength=len(values))

    def _pair_dofs(self, module_pairs: np.ndarray) -> np.ndarray:
        """(K, 12) permuted unknowns of module pairs (K, 2): the 6 of the first, then the second."""
        dofs = self._dof_position.reshape(-1, 6)
        return np.concatenate([dofs[module_pairs[:, 0]], dofs[module_pairs[:, 1]]], axis=1)

    def _scatter(
        self,
        frame: RigidFrame,
        pair_blocks: np.ndarray,
        which: np.ndarray,
        diag_blocks: np.ndarray,
        slots: _Slots,
        size: int,
        module_blocks: np.ndarray | None = None,
        joint_blocks: np.ndarray | None = None,
        joint_gap_blocks: np.ndarray | None = None,
    ) -> np.ndarray:
        """The matrix's values (flat, ``size``: a dense matrix or sparse data in ``slots``'
        layout) of the module diagonals, the joints (with their gap blocks, if any) and the
        block pairs ``which`` with ``pair_blocks``, in one compiled pass
        (``compiled.scatter_reduced_blocks``; the band has its own, ``_assemble_banded``)."""
        out = np.zeros(size)
        vertex = diagonal_blocks(diag_blocks) if diag_blocks.ndim == 2 else np.ascontiguousarray(diag_blocks)
        compiled.scatter_reduced_blocks(
            out,
            frame.jac,
            vertex,
            self._joint_diag,
            self._no_module_blocks if module_blocks is None else np.ascontiguousarray(module_blocks),
            self._joint_ends,
            self.k_joint,
            self._no_joint_blocks if joint_blocks is None else np.ascontiguousarray(joint_blocks),
            self._unswapped,
            _NO_GAP_BLOCKS if joint_gap_blocks is None else np.ascontiguousarray(joint_gap_blocks, dtype=float),
            True,
            self._block_pairs.take(which, axis=0),
            np.ascontiguousarray(pair_blocks, dtype=float).reshape(-1, 3, 3),
            slots.fixed,
            slots.pairs.take(which, axis=0),
            -1,
        )
        return out

    def _reusing(self, mat: sp.csc_matrix) -> Factorization:
        """Reuse the last sparse LU across steps as a preconditioner (see ``StaleFactorization``)."""
        if self._stale is None or self._stale.age >= REFACTOR_EVERY or self._stale.failed:
            self._stale = StaleFactorization(mat, factorize_sparse(mat))
        else:
            self._stale = StaleFactorization(mat, self._stale.lu, self._stale.age + 1)
        return self._stale


#: The joints' gap blocks of an assembly without any (``compiled.scatter_reduced_blocks``;
#: writeable: a read-only array would be a second type for the kernel to compile).
_NO_GAP_BLOCKS = np.zeros((0, 3, 3))
#: ``compiled.assemble_band``'s stand-ins (writeable, for the same reason): no per-axis vertex
#: stiffness (full blocks given), no full vertex blocks (per-axis given), no rank-one terms
_NO_AXES = np.zeros((0, 3))
_NO_VERTEX_BLOCKS = np.zeros((0, 3, 3))
_NO_RANK_ONE = (np.zeros((0, 2), np.int64), np.zeros((0, 12)), np.zeros(0))

#: A reused factorization is renewed after this many steps even if it still converges.
REFACTOR_EVERY = 10
#: Conjugate-gradient iterations allowed with a stale factorization before refactorizing.
STALE_MAX_ITER = 12


class StaleFactorization:
    """Solves ``mat x = b`` with the LU of a nearby earlier matrix as CG preconditioner.

    Between steps the reduced matrix changes little (geometry moves by < 2 mm per step), so a
    few preconditioned CG iterations (each one sparse product + one triangular solve pair)
    replace a new factorization. If CG does not reach ``rtol`` within ``STALE_MAX_ITER``
    iterations the matrix is factorized afresh (``failed`` then tells the assembler).
    """

    def __init__(self, mat: sp.csc_matrix, lu: spla.SuperLU, age: int = 0, rtol: float = 1e-10) -> None:
        self.mat, self.lu, self.age, self.rtol = mat, lu, age, rtol
        self.failed = False
        self.iterations = 0

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        if self.age == 0:
            return np.asarray(self.lu.solve(rhs))
        if rhs.ndim == 2:
            return np.column_stack([self.solve(rhs[:, k]) for k in range(rhs.shape[1])])
        op = spla.LinearOperator(self.mat.shape, matvec=self.lu.solve, dtype=float)
        count = [0]

        def tick(_: np.ndarray) -> None:
            count[0] += 1

        x, info = spla.cg(self.mat, rhs, x0=self.lu.solve(rhs), rtol=self.rtol, atol=0.0, maxiter=STALE_MAX_ITER, M=op, callback=tick)
        self.iterations += count[0]
        if info == 0:
            return np.asarray(x)
        self.failed = True
        self.lu, self.age = factorize_sparse(self.mat), 0
        return np.asarray(self.lu.solve(rhs))


_F = TypeVar("_F", bound="DenseCholesky | BandedCholesky")


@functools.lru_cache(maxsize=64)
def _ascending(shifts: tuple[float, ...]) -> bool:
    """Whether ``shifts`` rise strictly (kept: a step asks it of the same few series every time)."""
    return not any(a >= b for a, b in itertools.pairwise(shifts))


def _first_definite(shifts: Sequence[float], factorize: Callable[[float], _F]) -> _F:
    """``factorize(σ)`` for the first shift σ of ``shifts`` whose matrix is positive definite.

    The shifted matrices are A + σM with M = JᵀJ positive definite, so along increasing
    ``shifts`` definiteness, once reached, stays (in floating point too: the shifts differ by
    factors far above the Cholesky's round-off): after the first shift (the one that usually
    succeeds) fails, the first definite one of the others is found by bisection, which spares
    factorizations where several shifts fail (all of four: three factorizations, not four;
    seven: four)."""
    if len(shifts) <= 2 or not _ascending(tuple(shifts)):
        for shift in shifts[:-1]:
            try:
                return factorize(shift)
            except np.linalg.LinAlgError:
                continue
        return factorize(shifts[-1])
    try:
        return factorize(shifts[0])
    except np.linalg.LinAlgError as error:
        failure = error
    lo, hi = 1, len(shifts)  # the first definite shift is among shifts[lo:hi], if any
    found: _F | None = None
    while lo < hi:
        mid = (lo + hi) // 2
        try:
            found, hi = factorize(shifts[mid]), mid
        except np.linalg.LinAlgError as error:
            failure, lo = error, mid + 1
    if found is None:
        raise failure  # every shift failed, the largest last
    return found


def _rank_one_dofs(pairs: np.ndarray) -> np.ndarray:
    return np.concatenate([6 * pairs[:, [0]] + np.arange(6), 6 * pairs[:, [1]] + np.arange(6)], axis=1)


def _add_rank_one(mat: np.ndarray, pairs: np.ndarray, g: np.ndarray, k: np.ndarray) -> None:
    """Add k g gᵀ of each module pair (pairs (K, 2), g (K, 12), k (K,)) into the dense ``mat``."""
    compiled.add_rank_one(mat, _rank_one_dofs(pairs), np.ascontiguousarray(g, dtype=float), np.ascontiguousarray(k, dtype=float))


def _rank_one_sparse(n: int, pairs: np.ndarray, g: np.ndarray, k: np.ndarray) -> sp.csc_matrix:
    dofs = _rank_one_dofs(pairs)
    vals = k[:, None, None] * g[:, :, None] * g[:, None, :]
    rows = np.broadcast_to(dofs[:, :, None], vals.shape).ravel()
    cols = np.broadcast_to(dofs[:, None, :], vals.shape).ravel()
    return sp.csc_matrix((vals.ravel(), (rows, cols)), shape=(n, n))


def woodbury(a_inv_rhs: np.ndarray, a_inv_u: np.ndarray, u: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(A + U diag(c) Uᵀ)⁻¹ rhs = x − A⁻¹U (C⁻¹ + UᵀA⁻¹U)⁻¹ Uᵀx by the Woodbury identity, from
    x = A⁻¹rhs ``a_inv_rhs`` (n,) and A⁻¹U ``a_inv_u`` (n, m) solved with A's factorization (the
    caller has A⁻¹rhs already): ``u`` (n, m), ``c`` (m,) > 0."""
    _, _, small, info = _gesv(np.diag(1.0 / c) + u.T @ a_inv_u, u.T @ a_inv_rhs)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular Woodbury capacitance (gesv info {info})")
    return np.asarray(a_inv_rhs - a_inv_u @ small)

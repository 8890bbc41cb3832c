"""Radio ranging: a measurement of the formation that no position fix enters (ROS-free).

A ``sensor_bias`` (a GPS fault) offsets what a UAV reports of its position.  Its own controller
absorbs the offset: the real UAV moves off its slot and the broadcast shows it on the slot, a
healthy formation to every residual and index built on the broadcast.  Real swarms meet this with
a relative measurement: radio ranging between vehicles.  So the simulator measures, every control
step, the distance between every pair of UAVs within the detection range ``fdi.detect_range_m``
(the radio range of Eq. 32), from the *true* positions, plus seeded Gaussian noise of
``ranging.sigma_m``, and sends the ranges with the positioning broadcast (``Ranger``).  A UAV
whose radio is lost ranges with nobody.

The monitors check the ranges against the broadcast (``fix_offsets``).  For a pair ``(i, j)`` the
disagreement ``rho_ij = r_ij - |p_i - p_j|`` (measured range minus the distance of the broadcast
positions) is, to first order, ``-u_ij . (b_i - b_j)``, with ``b`` each fix's offset and ``u_ij``
the unit vector from ``j`` to ``i``.  The offsets that explain every disagreement at once are the
least-squares solution of that linear system; ranges say nothing of a common translation or a
small common rotation of all fixes, so the solution taken is the one of least norm (which leaves
those out).  One offset UAV ``j`` then gets about ``(1 - 1/N) |b_j|`` and each other UAV about
``|b_j| / N``; with the noise of the ranges and of the broadcast the estimate of a healthy UAV stays
under ``fdi.ranging_threshold_m``.  A UAV whose estimate is over the threshold for ``T_buffer`` is
isolated, like the residual's evidence (``formation_core.fdi.monitor``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Optional, Sequence

import numpy as np

RANGING_STREAM = 0x52414E47  # "RANG": the ranging noise draws from a generator of its own


@dataclass(frozen=True)
class RangingConfig:
    """The scenario's ``ranging`` section."""

    enabled: bool = True
    sigma_m: float = 0.1          #: noise of one measured range [m]
    #: how often a round of ranges is measured [s], a whole number of control periods (:func:`round_steps`);
    #: None: every control step.  Between two rounds every monitor holds the last one's evidence.
    period_s: Optional[float] = None

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f"ranging.enabled: got {self.enabled!r}; allowed: true or false")
        if not (isinstance(self.sigma_m, (int, float)) and not isinstance(self.sigma_m, bool)
                and math.isfinite(self.sigma_m) and 0 <= self.sigma_m <= 10):
            raise ValueError(f"ranging.sigma_m: got {self.sigma_m!r}; allowed: a noise in [0, 10] [m]")
        if self.period_s is not None and not (isinstance(self.period_s, (int, float))
                                              and not isinstance(self.period_s, bool)
                                              and math.isfinite(self.period_s) and 0 < self.period_s <= 60):
            raise ValueError(f"ranging.period_s: got {self.period_s!r}; allowed: a time in (0, 60] [s], a whole "
                             "number of control periods, or null (every control step)")

    def round_steps(self, dt_s: float, key: str = "ranging.period_s") -> int:
        """Control steps from one round of ranges to the next: ``period_s / dt_s``, which must be a whole number
        (1 without a ``period_s``); raises ValueError naming ``key`` otherwise."""
        if self.period_s is None:
            return 1
        steps = round(self.period_s / dt_s)
        if steps < 1 or abs(steps * dt_s - self.period_s) > 1e-9:
            raise ValueError(f"{key}: got {self.period_s!r}; allowed: a whole number of control periods "
                             f"(dt_s = {dt_s:g} s: {dt_s:g}, {2 * dt_s:g}, {3 * dt_s:g} s, ...)")
        return int(steps)


def ranging_round(k: int, every: int) -> bool:
    """Is control step ``k`` one of a round of ranges, one every ``every`` steps from step 0?  The simulator
    measures the ranges of those steps only, and a monitor takes its evidence from them (the rule both follow)."""
    return k % every == 0


@dataclass(frozen=True)
class Ranges:
    """The ranges of one step: ``r_m[k]`` measured between UAVs ``a[k]`` and ``b[k]`` (``a < b``)."""

    a: tuple[int, ...] = ()
    b: tuple[int, ...] = ()
    r_m: tuple[float, ...] = ()

    def __len__(self) -> int:
        return len(self.r_m)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``a``, ``b`` and ``r_m`` as numpy arrays, made once (every monitor of a process reads them)."""
        held = self.__dict__.get("_arrays")
        if held is None:
            held = (np.array(self.a, dtype=int), np.array(self.b, dtype=int), np.array(self.r_m, dtype=float))
            object.__setattr__(self, "_arrays", held)
        return held


    def pairs(self) -> bytes:
        """The pairs ranged, as bytes (what :class:`RangingLayout` is made for), made once."""
        held = self.__dict__.get("_pairs")
        if held is None:
            a, b, _ = self.arrays()
            held = a.tobytes() + b"|" + b.tobytes()
            object.__setattr__(self, "_pairs", held)
        return held


NO_RANGES = Ranges()


class Ranger:
    """The simulator's side: the ranges of every step, seeded.

    It draws one number per pair of UAVs every step, in range or not, so a seeded run is the same
    whatever the geometry; the draws come from ``[seed, RANGING_STREAM]``, so switching ranging on
    or off changes no other random number of the flight.
    """

    def __init__(self, ids: Sequence[int], range_m: float, config: RangingConfig, seed: int):
        self.ids = tuple(int(u) for u in ids)
        self.range_m, self.sigma = float(range_m), float(config.sigma_m)
        self.rng = np.random.default_rng([int(seed), RANGING_STREAM])
        self.ia, self.ib = np.triu_indices(len(self.ids), k=1)
        self._ids = np.array(self.ids)

    def measure(self, states: np.ndarray, silent: Sequence[int] = ()) -> Ranges:
        """The ranges between the true positions ``states[:, :2]`` (rows in ``ids`` order), leaving out
        the pairs further apart than the range and those with a ``silent`` UAV.  A range is a distance: one
        that the noise takes under 0 (two UAVs passing within the noise of each other, as the formation
        flies over a stopped UAV) is measured as 0, what every monitor accepts (a negative range in the
        broadcast is dropped as malformed)."""
        xy = np.asarray(states, dtype=float)[:, :2]
        d = np.hypot(*(xy[self.ia] - xy[self.ib]).T)
        noise = self.rng.normal(0.0, self.sigma, size=len(d)) if self.sigma > 0 else np.zeros(len(d))
        keep = d <= self.range_m
        if silent:
            gone = np.isin(self._ids, list(silent))
            keep &= ~gone[self.ia] & ~gone[self.ib]
        ids = self._ids
        return Ranges(a=tuple(int(u) for u in ids[self.ia[keep]]), b=tuple(int(u) for u in ids[self.ib[keep]]),
                      r_m=tuple(float(r) for r in np.maximum(d + noise, 0.0)[keep]))


_LINALG: list = []  #: scipy.linalg, once imported


def linalg():
    """``scipy.linalg``, imported on first use: it costs 0.37 s of CPU and about 20 MB, and every node process
    imports this module, where only a monitor solves (:class:`MonitorCore` asks for it when it is made, so that
    a node's first step and its memory growth do not carry the import)."""
    if not _LINALG:
        import scipy.linalg

        _LINALG.append(scipy.linalg)
    return _LINALG[0]


def solver():
    """SciPy's ``linalg.lstsq`` (:func:`linalg`)."""
    return linalg().lstsq


_POTRF: list = []  #: LAPACK's dpotrf and dpotrs and BLAS's dsyrk, once looked up


def cholesky_lapack():
    """LAPACK's ``dpotrf`` and ``dpotrs`` for float64 (what ``scipy.linalg.cho_factor``/``cho_solve`` call) and
    BLAS's ``dsyrk`` (``C + alpha A A^T``, the lower triangle)."""
    if not _POTRF:
        sample = (np.zeros((1, 1)),)
        _POTRF.extend(linalg().get_lapack_funcs(("potrf", "potrs"), sample))
        _POTRF.append(linalg().get_blas_funcs("syrk", sample))
    return _POTRF[0], _POTRF[1], _POTRF[2]


def fix_offsets(ranges: Ranges, positions: Mapping[int, np.ndarray],
                members: Optional[Sequence[int]] = None, layout: Optional["RangingLayout"] = None) -> dict[int, float]:
    """The least-norm estimate of how far each UAV's broadcast position is off its true one [m], from the
    disagreement of ``ranges`` with the broadcast ``positions`` (UAV -> (x, y) or a state); only the pairs
    of two ``members`` (default: every UAV of ``positions``) count.  UAVs without a range are left out.

    The least-norm solution comes from the normal equations with the null space of the ranges fixed
    (:func:`least_norm_rigid`) where the ranges hold the UAVs rigid, else from LAPACK's ``gelsy``
    (:func:`least_norm`); the two agree to about 1e-15 m.  ``layout``: which pairs and columns these members
    and pairs make, kept from the last step (:class:`RangingLayout`); the numbers are the same without it."""
    members = list(positions) if members is None else [u for u in members if u in positions]
    if not members or not len(ranges):
        return {}
    if layout is None or not layout.fits(ranges, members):
        layout = RangingLayout(ranges, members)
    if not len(layout.pairs):
        return {}
    ask = _Ask(ranges, positions, members, layout)
    offsets_together([ask])  # a batch of one: the same numbers as in any batch (a property test)
    return ask.value


def _fix_offsets_kept(layout: "RangingLayout", xy: np.ndarray, diff: np.ndarray, dist: np.ndarray,
                      keep: np.ndarray, r: np.ndarray) -> dict[int, float]:
    """:func:`fix_offsets` when some pairs are of two fixes at one point: only the others count."""
    if not keep.any():
        return {}
    ia, ib, diff, dist = layout.ia[keep], layout.ib[keep], diff[keep], dist[keep]
    used = _used(len(layout.members), ia, ib)
    ja, jb = _columns(used, ia, ib)
    return _estimates(layout, used, ja, jb, diff / dist[:, None], r[keep] - dist, xy)


def _used(n: int, ia: np.ndarray, ib: np.ndarray) -> np.ndarray:
    """Which of ``n`` members a pair names: the columns of the system (every other one's solution is 0)."""
    used = np.zeros(n, dtype=bool)
    used[ia] = used[ib] = True
    return used


def _columns(used: np.ndarray, ia: np.ndarray, ib: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pairs' members ``ia``, ``ib`` as columns of the system of the ``used`` members."""
    cols = np.cumsum(used) - 1
    return cols[ia], cols[ib]


def _estimates(layout: "RangingLayout", used: np.ndarray, ja: np.ndarray, jb: np.ndarray, unit: np.ndarray,
               rhs: np.ndarray, xy: np.ndarray, indices: Optional[tuple] = None) -> dict[int, float]:
    """Each ranged member's offset estimate [m]: the least-norm solution by Cholesky where the ranges are rigid,
    by ``gelsy`` where they are not."""
    found = least_norm_rigid(ja, jb, unit, rhs, xy[used], indices)
    if found is None:
        found = least_norm(ja, jb, unit, rhs, int(used.sum()))
    return _norms(layout, used, found)


def _norms(layout: "RangingLayout", used: np.ndarray, found: np.ndarray) -> dict[int, float]:
    """Each ranged member's offset estimate [m] from the solution ``found`` over the ``used`` members."""
    if used is layout.used:  # the ranged members are the used ones, in order: ``found`` holds their (x, y)
        return dict(zip(layout.ranged_ids, np.hypot(found[0::2], found[1::2]).tolist()))
    sol = np.zeros((len(layout.members), 2))
    sol[used] = found.reshape(-1, 2)
    norms = np.hypot(sol[:, 0], sol[:, 1]).tolist()
    return {u: norms[k] for k, u in layout.ranged}


class RangingLayout:
    """Which of a step's ranges two ``members`` made and the columns of the linearised system: integers only,
    the same from step to step while the pairs within the radio range and the members stay (the formation
    keeps its shape), so a monitor makes it once and :func:`fix_offsets` computes only the step's numbers."""

    def __init__(self, ranges: Ranges, members: Sequence[int]):
        self.key, self.members = ranges.pairs(), tuple(members)
        a, b, _ = ranges.arrays()
        top = max(max(self.members), int(a.max()), int(b.max())) + 1
        col = np.full(top, -1)
        col[list(self.members)] = np.arange(len(self.members))
        ia, ib = col[a], col[b]
        inside = (ia >= 0) & (ib >= 0)
        self.pairs = np.flatnonzero(inside)
        self.ia, self.ib = ia[inside], ib[inside]
        self.used = _used(len(self.members), self.ia, self.ib)
        self.ranged = [(k, u) for k, u in enumerate(self.members) if self.used[k]]
        self.ranged_ids = [u for _k, u in self.ranged]
        self.ja, self.jb = _columns(self.used, self.ia, self.ib)
        self.n = int(self.used.sum())
        self.indices = normal_indices(self.ja, self.jb, self.n)

    def fits(self, ranges: Ranges, members: Sequence[int]) -> bool:
        return self.members == tuple(members) and self.key == ranges.pairs()


def ranging_rows(ja: np.ndarray, jb: np.ndarray, unit: np.ndarray, n: int) -> np.ndarray:
    """The linearised ranges as a dense ``m x 2n`` matrix: row ``k`` is ``-unit_k`` at UAV ``ja[k]``'s two
    columns and ``+unit_k`` at ``jb[k]``'s (``rho_k = -u_k . (b_a - b_b)``)."""
    rows = np.zeros((len(ja), 2 * n))
    at = np.arange(len(ja))
    rows[at, 2 * ja], rows[at, 2 * ja + 1] = -unit[:, 0], -unit[:, 1]
    rows[at, 2 * jb], rows[at, 2 * jb + 1] = unit[:, 0], unit[:, 1]
    return rows


def least_norm(ja: np.ndarray, jb: np.ndarray, unit: np.ndarray, rhs: np.ndarray, n: int) -> np.ndarray:
    """The least-norm least-squares solution of the linearised ranges (:func:`ranging_rows`) for any rank:
    LAPACK's ``gelsy`` (a complete orthogonal factorisation with column pivoting), with numpy's rank rule
    (singular values under ``eps * max(rows, columns)`` of the largest are zero).  It agrees with the SVD
    solver ``gelsd`` to about 1e-15 m and costs a third of it."""
    rows = ranging_rows(ja, jb, unit, n)
    cond = np.finfo(float).eps * max(rows.shape)
    return solver()(rows, rhs, cond=cond, lapack_driver="gelsy", check_finite=False)[0]


#: :func:`least_norm_rigid` declines a system whose smallest Cholesky pivot is under this share of the largest
#: diagonal entry (ranges that leave the formation free to move beyond a common shift and turn), or whose
#: normal equations its solution misses by more than this relative residual
RIGID_TOLERANCE = 1e-10


def normal_indices(ja: np.ndarray, jb: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Where each pair's terms go in :func:`least_norm_rigid`'s ``A^T A`` (flattened ``2n x 2n``: the blocks
    (a, a), (b, b), (a, b), (b, a), each 2 x 2) and ``A^T rhs`` (a's two columns, then b's)."""
    ra, rb = 2 * ja, 2 * jb
    dr = np.array([0, 0, 1, 1])
    dc = np.array([0, 1, 0, 1])
    size = 2 * n
    flat = np.concatenate([(ra[:, None] + dr) * size + ra[:, None] + dc, (rb[:, None] + dr) * size + rb[:, None] + dc,
                           (ra[:, None] + dr) * size + rb[:, None] + dc, (rb[:, None] + dr) * size + ra[:, None] + dc])
    return flat.ravel(), np.concatenate([ra, ra + 1, rb, rb + 1])


def least_norm_rigid(ja: np.ndarray, jb: np.ndarray, unit: np.ndarray, rhs: np.ndarray, xy: np.ndarray,
                     indices: Optional[tuple[np.ndarray, np.ndarray]] = None) -> Optional[np.ndarray]:
    """:func:`least_norm` for the UAVs at ``xy`` when their ranges hold them rigid; None when they do not.

    A common translation of every fix and a small common turn about the centroid change no range, to first
    order: they span the null space ``N`` of the linearised ranges ``A`` (a row is ``u . (b_b - b_a)`` with
    ``u`` along ``p_a - p_b``, and a turn moves ``b_b - b_a`` at right angles to it).  When that is the whole
    null space (the ranges hold the formation rigid), the least-norm solution is the solution of the normal
    equations orthogonal to ``N``: the unique solution of ``(A^T A + s N N^T) x = A^T rhs``, one Cholesky
    factorisation of ``2n x 2n``.  ``A^T A`` is assembled pair by pair (each pair adds ``u u^T`` to four
    2 x 2 blocks), never as the dense ``A``: at the 37 UAVs a monitor of a 100-UAV wedge solves, the whole
    costs about a fifth of ``gelsy`` (``docs/design.md``, "Speed: the levers").  Ranges that leave a UAV free
    beyond ``N`` (one range only, or collinear ones) make the matrix singular: its smallest pivot or the
    residual of the normal equations shows it, and the caller solves with :func:`least_norm`."""
    n = len(xy)
    if n < 2:
        return None
    systems = _Systems([n], [ja], [jb], [normal_indices(ja, jb, n) if indices is None else indices])
    x, ok = systems.solve(*systems.normal_equations(unit, rhs), np.asarray(xy, dtype=float), unit)
    return x if ok[0] else None


class _Systems:
    """Ranging systems laid side by side in flat arrays (:func:`least_norm_rigid` for one, :class:`RangingBatch` for
    a process's monitors): system ``i`` of ``n[i]`` UAVs has its ``A^T A`` at ``normal_base[i]`` (``2n x 2n``, row
    after row), its ``A^T rhs`` and its solution at ``rhs_base[i]``, its UAVs' (x, y) at ``used_base[i]`` and its
    pairs at ``pair_base[i]``.  Every sum of a system is made in the order it is made alone (``np.bincount`` adds a
    bin's weights in the order they come, ``reduceat`` a segment's from its start), so each system's numbers are
    the ones it gets alone, to the bit (a property test)."""

    def __init__(self, n: Sequence[int], ja: Sequence[np.ndarray], jb: Sequence[np.ndarray],
                 indices: Sequence[tuple[np.ndarray, np.ndarray]]):
        self.n = np.asarray(n, dtype=int)
        sizes = 2 * self.n
        self.used_base = np.cumsum([0, *self.n])
        self.pair_base = np.cumsum([0, *(len(a) for a in ja)])
        self.normal_base = np.cumsum([0, *(sizes * sizes)])
        self.rhs_base = np.cumsum([0, *sizes])
        k = len(self.n)
        nb, rb = self.normal_base, self.rhs_base

        def joined(parts: list) -> np.ndarray:
            return np.concatenate(parts) if parts else np.zeros(0, dtype=int)

        # A^T A's terms and A^T rhs's in the order their weights are made for the pairs of all systems at once (each
        # quarter, as normal_indices lays out one system's, for every system in turn): a bin still gets its terms
        # in the order of the system alone
        flat = [np.split(indices[i][0] + nb[i], 4) for i in range(k)]
        cols = [np.split(indices[i][1] + rb[i], 4) for i in range(k)]
        self.flat = joined([part[q] for q in range(4) for part in flat])
        self.cols = joined([part[q] for q in range(4) for part in cols])
        self.diag_at = joined([nb[i] + np.arange(sizes[i]) * (sizes[i] + 1) for i in range(k)])
        # each pair's a and b as rows of the solutions seen as (x, y) rows
        self.ra = joined([self.used_base[i] + np.asarray(ja[i]) for i in range(k)])
        self.rb = joined([self.used_base[i] + np.asarray(jb[i]) for i in range(k)])
        self.used_sys = np.repeat(np.arange(k), self.n)
        self.starts, self.seg = self.used_base[:-1], self.rhs_base[:-1]
        self.shift = np.repeat(1.0 / np.sqrt(self.n), self.n)  # a common shift of unit norm, per UAV

    def normal_equations(self, unit: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every system's ``A^T A`` and ``A^T rhs`` from its pairs' ``unit`` vectors and ``rhs``: the blocks (a, a)
        and (b, b) gain ``u u^T``, the blocks (a, b) and (b, a) lose it, UAV a's columns gain ``-u rhs``, b's
        ``+u rhs``; never the dense ``A``."""
        ux, uy = unit[:, 0], unit[:, 1]
        uu = np.empty((len(unit), 4))  # per pair: uxx, uxy, uyx, uyy
        uu[:, 0], uu[:, 3] = ux * ux, uy * uy
        uu[:, 1] = uu[:, 2] = ux * uy
        uu = uu.ravel()
        normals = np.bincount(self.flat, weights=np.concatenate([uu, uu, -uu, -uu]),
                              minlength=int(self.normal_base[-1]))
        return normals, self.transposed(unit, rhs)

    def transposed(self, unit: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``A^T v`` of every system, for ``v`` one number per pair."""
        px, py = unit[:, 0] * v, unit[:, 1] * v
        return np.bincount(self.cols, weights=np.concatenate([-px, -py, px, py]), minlength=int(self.rhs_base[-1]))

    def solve(self, normals: np.ndarray, rhs_ns: np.ndarray, xy: np.ndarray, unit: np.ndarray,
              skip: Optional[np.ndarray] = None) -> tuple[np.ndarray, np.ndarray]:
        """:func:`least_norm_rigid` of every system (``n >= 2``) but the ``skip`` ones, from its normal equations
        (:meth:`normal_equations`, overwritten) and its UAVs' ``xy``: the solutions, flat, and whether each is the
        least-norm one (the ranges hold that system's UAVs rigid).  Per system three calls (BLAS's ``dsyrk``
        adds ``s N N^T`` to the lower triangle, LAPACK's ``dpotrf`` and ``dpotrs`` factor and solve, in place);
        the rest, the null spaces and the checks, is made for all at once."""
        n, seg, starts = self.n, self.seg, self.starts
        with np.errstate(divide="ignore", invalid="ignore"):  # the skipped systems' numbers are not read
            centred = xy - (np.add.reduceat(xy, starts, axis=0) / n[:, None])[self.used_sys]
            squared = centred * centred
            spread = np.sqrt(np.add.reduceat(squared[:, 0] + squared[:, 1], starts))
            # N: a common shift in x and in y, and a small common turn about the centroid, each of unit norm
            null = np.zeros((len(rhs_ns), 3))
            null[0::2, 0] = null[1::2, 1] = self.shift
            turn = centred / spread[self.used_sys][:, None]
            null[0::2, 2], null[1::2, 2] = -turn[:, 1], turn[:, 0]
            scales = np.maximum.reduceat(normals[self.diag_at], seg)
            ok = (spread >= 1e-9) & (scales > 0)
            if skip is not None:
                ok &= ~skip
            rhs_keep = rhs_ns.copy()
            potrf, potrs, syrk = cholesky_lapack()
            nb, rb = self.normal_base, self.rhs_base
            for i in np.flatnonzero(ok).tolist():
                size = 2 * int(n[i])
                # the system's A^T A seen in column order (it is symmetric), so that the three work on it in place
                a = normals[nb[i]:nb[i + 1]].reshape(size, size).T
                m = syrk(float(scales[i]), null[rb[i]:rb[i + 1]], beta=1.0, c=a, lower=1, overwrite_c=1)
                factor, info = potrf(m, lower=1, overwrite_a=1, clean=0)
                if info != 0:  # > 0: not positive definite (cho_factor's LinAlgError)
                    ok[i] = False
                    continue
                _x, info = potrs(factor, rhs_ns[rb[i]:rb[i + 1]], lower=1, overwrite_b=1)
                ok[i] = info == 0
            if not ok.any():
                return rhs_ns, ok
            x = rhs_ns  # each solved system's solution, where its A^T rhs was
            # the ranges hold the UAVs rigid: no pivot of the factor (in place of A^T A) is small, and the solution
            # satisfies the normal equations A^T A x = A^T rhs (A^T A x is made as A^T (A x), pair by pair)
            pivots = np.minimum.reduceat(normals[self.diag_at], seg)
            rows = x.reshape(-1, 2)
            moved = unit * (rows[self.rb] - rows[self.ra])
            res = self.transposed(unit, moved[:, 0] + moved[:, 1]) - rhs_keep
            sums = np.add.reduceat(np.stack([res * res, x * x, rhs_keep * rhs_keep]), seg, axis=1)
            miss, size_x, size_rhs = np.sqrt(sums)
            ok &= ~(pivots * pivots < RIGID_TOLERANCE * scales)
            ok &= miss <= RIGID_TOLERANCE * (scales * size_x + size_rhs)
        return x, ok


_NO_IDS: tuple = ()
_NO_OFFSETS = np.zeros(0)


class _Ask:
    """One monitor's ranging system of one step, asked of an :class:`OffsetPool` and solved with the others.
    Once solved, ``ids`` are the UAVs ranged and ``offsets`` their estimates, in that order (an array: a monitor
    compares them with its threshold in one call); :attr:`value` is the same as a dict."""

    __slots__ = ("ranges", "positions", "members", "layout", "ids", "offsets")

    def __init__(self, ranges: Ranges, positions: Mapping[int, np.ndarray], members: list[int],
                 layout: Optional[RangingLayout]):
        self.ranges, self.positions, self.members, self.layout = ranges, positions, members, layout
        self.ids: Sequence[int] = _NO_IDS
        self.offsets: Optional[np.ndarray] = None  #: None until solved

    def settle(self, value: Mapping[int, float]) -> None:
        """Solved: the estimates ``value`` (UAV -> offset)."""
        self.ids, self.offsets = tuple(value), np.fromiter(value.values(), dtype=float, count=len(value))

    @property
    def value(self) -> Optional[dict[int, float]]:
        """UAV -> its offset estimate [m]; None until solved."""
        if self.offsets is None:
            return None
        return dict(zip(self.ids, self.offsets.tolist()))


class RangingBatch:
    """The integers that put several monitors' systems (their :class:`RangingLayout`) side by side (:class:`_Systems`),
    so that their ``A^T A`` and ``A^T rhs`` are summed by one ``np.bincount``, their pairs' geometry made by one
    numpy call per quantity and their checks by one per quantity (:func:`offsets_together`); each system's numbers
    are the ones it makes alone, to the bit."""

    def __init__(self, layouts: Sequence[RangingLayout]):
        self.layouts = tuple(layouts)
        self.member_base = np.cumsum([0, *(len(lay.members) for lay in layouts)])
        mb = self.member_base
        self.ia = np.concatenate([lay.ia + mb[i] for i, lay in enumerate(layouts)])
        self.ib = np.concatenate([lay.ib + mb[i] for i, lay in enumerate(layouts)])
        self.used_rows = np.concatenate([np.flatnonzero(lay.used) + mb[i] for i, lay in enumerate(layouts)])
        self.systems = _Systems([lay.n for lay in layouts], [lay.ja for lay in layouts],
                                [lay.jb for lay in layouts], [lay.indices for lay in layouts])

    def fits(self, layouts: Sequence[RangingLayout]) -> bool:
        return len(layouts) == len(self.layouts) and all(a is b for a, b in zip(layouts, self.layouts))


def offsets_together(asks: Sequence[_Ask], batch: Optional[RangingBatch] = None) -> RangingBatch:
    """:func:`fix_offsets` of every ask with a layout, its ``value`` set: the same numbers as each alone (a unit
    test), with the pairs' geometry, the normal equations and their solutions' checks of all made in one numpy
    call each.  Returns the batch of integers used (``batch`` when it still fits), for the next step's."""
    layouts = [a.layout for a in asks]
    if batch is None or not batch.fits(layouts):
        batch = RangingBatch(layouts)
    systems = batch.systems
    # whole states gathered, then their (x, y): a slice per member cost twice as much (concatenate copies them)
    xy = np.concatenate([np.array([a.positions[u] for u in a.members], dtype=float)[:, :2] for a in asks])
    r = np.concatenate([a.ranges.arrays()[2][a.layout.pairs] for a in asks])
    diff = xy[batch.ia] - xy[batch.ib]
    dist = np.hypot(diff[:, 0], diff[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):  # two fixes at one point: their system is solved apart
        unit = diff / dist[:, None]
    rhs = r - dist
    apart = np.minimum.reduceat(dist, systems.pair_base[:-1]) >= 1e-9  # every system has a pair
    x, ok = systems.solve(*systems.normal_equations(unit, rhs), xy[batch.used_rows], unit, skip=~apart)
    # every solved system's offsets in one call: system i's (x, y) rows are its used members' (_norms, to the bit)
    with np.errstate(invalid="ignore", over="ignore"):  # the unsolved systems' numbers are not read
        norms = np.hypot(x[0::2], x[1::2])
    ub = systems.used_base.tolist()
    for i, a in enumerate(asks):
        lay = a.layout
        if ok[i] and apart[i]:  # the common case
            a.ids, a.offsets = lay.ranged_ids, norms[ub[i]:ub[i + 1]]
            continue
        p0, p1 = int(systems.pair_base[i]), int(systems.pair_base[i + 1])
        if not apart[i]:  # two fixes at one point: that pair says nothing of their offsets
            m0 = int(batch.member_base[i])
            d = dist[p0:p1]
            a.settle(_fix_offsets_kept(lay, xy[m0:m0 + len(a.members)], diff[p0:p1], d, d >= 1e-9, r[p0:p1]))
        else:
            a.settle(_norms(lay, lay.used, least_norm(lay.ja, lay.jb, unit[p0:p1], rhs[p0:p1], lay.n)))
    return batch


class OffsetPool:
    """The :func:`fix_offsets` of the monitors of one process, solved together: each asks for its system of the
    step (:meth:`ask`, while it steps) and takes the estimate when it needs it (:meth:`take`, next step or after
    its answer is out); the first take solves every system asked (:func:`offsets_together`).  In ``sim`` all six
    monitors of the paper ask the same system of the same broadcast, solved once (the way
    :class:`formation_core.fdi.twin.TwinPool` shares the twin); a pod's monitors each ask their own."""

    def __init__(self) -> None:
        self._key: Optional[tuple] = None
        self._last: Optional[_Ask] = None
        self._asked: list[_Ask] = []
        self._layouts: dict[tuple, RangingLayout] = {}  #: members asked for -> the layout of their last ranges
        self._batch: Optional[RangingBatch] = None

    def ask(self, ranges: Ranges, positions: Mapping[int, np.ndarray], members: Sequence[int]) -> _Ask:
        """The estimate of ``members``' fix offsets from ``ranges`` against ``positions``, to :meth:`take`."""
        members = tuple(members)
        key = (id(ranges), id(positions), members)
        if key == self._key and self._last is not None:
            return self._last  # held: their ids stay theirs
        present = [u for u in members if u in positions]
        layout = self._layouts.get(members)
        # one layout per member set asked for: a monitor's changes only when it removes a UAV
        if present and len(ranges) and (layout is None or not layout.fits(ranges, present)):
            layout = self._layouts[members] = RangingLayout(ranges, present)
        ask = _Ask(ranges, positions, present, layout if present and len(ranges) else None)
        if ask.layout is None or not len(ask.layout.pairs):
            ask.offsets = _NO_OFFSETS
        else:
            self._asked.append(ask)
        self._key, self._last = key, ask
        return ask

    def take(self, ask: _Ask) -> dict[int, float]:
        """The estimates of ``ask`` (UAV -> offset [m]), solving every system asked first if it is not solved."""
        self.take_arrays(ask)
        return ask.value

    def take_arrays(self, ask: _Ask) -> tuple[Sequence[int], np.ndarray]:
        """:meth:`take` as the UAVs ranged and their offsets, an array in that order (no dict made)."""
        if ask.offsets is None:
            asked, self._asked = self._asked, []
            asked.sort(key=lambda a: id(a.layout))  # the same order every step while the layouts stay
            self._batch = offsets_together(asked, self._batch)
        return ask.ids, ask.offsets

    def get(self, ranges: Ranges, positions: Mapping[int, np.ndarray], members: Sequence[int]) -> dict[int, float]:
        """:meth:`ask` and :meth:`take` at once."""
        return self.take(self.ask(ranges, positions, members))

"""Bind an :class:`filters.observers.Observer` to the numba kernels and run blocks of usual steps.

The driver (``filters.driver.run_filter``) hands a run of usual steps (every variant filtered at
k-1 and k) to :meth:`CompiledSteps.run`; the kernels do the predict and update of each step. The
EKF and UKF kernels (and the lanes kernel) evaluate the speed-dependent model terms of each step
themselves, so a run of usual steps is one call; the KF's run is cut into the blocks of its
precomputed Phi, Gam, C, D (``needs_terms``). A variant the kernels stop (a covariance without a
Cholesky factor, a non-finite state) makes every variant stop at that step, which the driver then
runs with the numpy reference code (repairs, resets); the kernels take over again after it.
"""

from __future__ import annotations

import threading

import numpy as np

from filters.compiled.records import BlockTerms, FilterData, LogData, ModelData, Outputs, PostData, TyreData
from filters.tyres import AdaptiveLinearTyres, FancherTyres, LinearTyres

PARALLEL_MIN_BATCH = 8    # from this many variants the chunks of variants run in one thread per core
LANES_MIN_BATCH = 8       # from this many variants the UKF runs one SIMD lane per variant (lanes.py)



def _threads() -> int:
    import numba

    return int(numba.get_num_threads())


def _chunks(B: int, parallel: bool, min_chunk: int) -> list[tuple[int, int]]:
    """Variants [b0, b1) per thread: one chunk per core, each at least ``min_chunk`` variants."""
    count = max(1, min(_threads(), B // min_chunk)) if parallel else 1
    edges = np.linspace(0, B, count + 1).astype(int)
    return list(zip(edges[:-1].tolist(), edges[1:].tolist()))


def _in_threads(work, count: int) -> None:
    """work(c) for c in range(count), c > 0 each in its own thread (the kernels release the GIL);
    the first exception is raised here."""
    errors = []

    def guarded(c):
        try:
            work(c)
        except BaseException as exc:     # re-raised in the calling thread below
            errors.append(exc)
    threads = [threading.Thread(target=guarded, args=(c,)) for c in range(1, count)]
    for t in threads:
        t.start()
    guarded(0)
    for t in threads:
        t.join()
    if errors:
        raise errors[0]


def sparse_rows(pattern: np.ndarray) -> np.ndarray:
    """(r, 2) int64: for each row of the nonzero pattern (r, c) with at most two nonzero columns
    those two (padded with a column that is zero in that row), for the others lanes.DENSE; the
    lanes kernel sums such a row over its two columns only (lanes.dot_two)."""
    from filters.compiled import lanes

    out = np.full((pattern.shape[0], 2), lanes.DENSE, dtype=np.int64)
    for i, row in enumerate(np.asarray(pattern, dtype=bool)):
        cols, zeros = np.flatnonzero(row), np.flatnonzero(~row)
        if len(cols) <= 2 and len(cols) + len(zeros) >= 2:
            out[i] = np.concatenate([cols, zeros[:2 - len(cols)]])
    return out


def _kernels():
    from filters.compiled import kernels
    return kernels


def filter_kind(filter_name: str) -> int | None:
    """The kernels' code (kernels.KIND_*) of a filter ("kf", "ekf", "ukf": Definition.filter), None
    for one they do not have."""
    k = _kernels()
    return {"kf": k.KIND_KF, "ekf": k.KIND_EKF, "ukf": k.KIND_UKF}.get(filter_name)


def combination(obs) -> tuple[int, int, bool, bool] | None:
    """(filter kind, law, eigenvalue cap, friction clamp) of an observer in the kernels' codes
    (kernels.KIND_*, LAW_*), or None for a law they do not know."""
    k = _kernels()
    law = {LinearTyres: k.LAW_LINEAR, AdaptiveLinearTyres: k.LAW_ADAPTIVE, FancherTyres: k.LAW_FANCHER}.get(
        type(obs.model.law))
    kind = filter_kind(obs.definition.filter)
    if law is None or kind is None:
        return None
    return kind, law, obs.cap_states is not None, obs.clamp is not None


def supports(obs) -> bool:
    """Whether the kernels implement this observer's law, filter and eigenvalue cap (an entry point
    in kernels.ENTRY_POINTS), else the numpy code runs. (Any q_meaning: the kernels read it as
    Tuning.discrete_q does, Q dt for "spectral_density".)"""
    k = _kernels()
    combo = combination(obs)
    if combo is None:
        return False
    kind, law, cap, _ = combo
    if kind == k.KIND_EKF and law == k.LAW_FANCHER:     # the EKF kernel has the linear-law Jacobian only
        return False
    if kind == k.KIND_KF and law != k.LAW_LINEAR:
        return False
    return (kind, cap) in k.ENTRY_POINTS


def may_use_lanes(kind: int, variants: int) -> bool:
    """Whether a batch of ``variants`` variants of a filter of ``kind`` (kernels.KIND_*) can run on
    the lanes kernel: a UKF's of LANES_MIN_BATCH or more (whether it does is then the observer's
    sizes, fits_lanes, and its tuning's)."""
    return kind == _kernels().KIND_UKF and variants >= LANES_MIN_BATCH


def fits_lanes(obs) -> bool:
    """Whether the observer's sizes are those filters.compiled.lanes is compiled for (its sums run
    over compile-time counts, which is what vectorises them): lanes.NV vehicle states, lanes.NX
    states, lanes.N_AXLES axles, lanes.NM measurements. Such a layout need not be the paper
    vehicle (a 6x4 tractor with a tandem trailer has its counts)."""
    from filters.compiled import lanes

    a = obs.model.arrays
    return (obs.model.n == lanes.NX and a.nx == lanes.NV and a.G.shape[-1] == lanes.N_AXLES
            and obs.R.shape[0] == lanes.NM)


def entry_point_name(obs) -> str:
    """The name of the kernels' entry point that runs this observer (kernels.ENTRY_POINTS)."""
    kind, _, cap, _ = combination(obs)
    return _kernels().ENTRY_POINTS[(kind, cap)]


class CompiledSteps:
    """The static data of one observer for the kernels (built once per run)."""

    def __init__(self, obs, *, parallel: bool | None = None):
        k = _kernels()
        self.k = k
        B, n = obs.model.batch, obs.model.n
        law = obs.model.law
        self.kind, self.law, _, _ = combination(obs)
        tyres = obs.model.tyres
        lo = getattr(law, "min_fraction", 0.0)
        hi = getattr(law, "max_fraction", np.inf)
        f = lambda a: np.ascontiguousarray(a, dtype=float)
        self.lp = TyreData(f(tyres.nominal_stiffness), f(tyres.share), np.ascontiguousarray(tyres.group, dtype=np.int64),
                           float(lo), float(hi), f(tyres.c1), f(tyres.c2), f(tyres.load_per_tyre), f(tyres.tyres))
        if obs.dC_range is not None:
            dc_lo, dc_hi = f(obs.dC_range[0]), f(obs.dC_range[1])
        else:
            dc_lo = dc_hi = np.zeros((B, tyres.n_groups))
        cap_of_state = np.full(n, np.inf)
        if obs.cap_states is not None:
            cap_of_state[obs.cap_states] = obs.caps
        c = obs.clamp or {"mu0_min": 0.0, "mu_ratio_min": 0.0, "mu_ratio_max": 0.0}
        self.pp = PostData(obs.dC_range is not None, dc_lo, dc_hi, obs.cap_states is not None, cap_of_state,
                           obs.clamp is not None, float(c["mu0_min"]), float(c["mu_ratio_min"]),
                           float(c["mu_ratio_max"]))
        wm, wc, gamma, _ = obs.weights
        # the gravity terms gt come with each block (bind_block)
        self.fp = FilterData(f(obs.q), obs.tuning.q_meaning == "spectral_density", f(obs.R), f(wm), f(wc),
                             float(gamma), f(obs.model.arrays.e), np.zeros((B, 1, 1)), bool(obs.small_angle),
                             float(obs.tuning.innovation_gate))
        self.counts_to = obs.counts
        self.batch, self.n = B, n
        use_parallel = B >= PARALLEL_MIN_BATCH if parallel is None else parallel
        self.parallel = use_parallel
        self.chunks = _chunks(B, use_parallel, PARALLEL_MIN_BATCH // 2)
        self.entry_point = entry_point_name(obs)
        self.run_block = getattr(k, self.entry_point)
        self._dummy4 = np.zeros((B, 1, 1, 1))
        self._dummy3 = np.zeros((B, 1, 1))
        # the gravity terms do not depend on the speed: bound once (the KF's blocks carry them too)
        a = obs.model.arrays
        self.gt = f(a.transposed[2]["gt"])
        # the EKF and UKF kernels evaluate their speed terms per step from the model's arrays
        # (kernels.speed_terms_into); the KF takes its Phi, Gam, C, D in blocks from the numpy code
        self.md = self._model_data(obs) if self.kind != k.KIND_KF else ModelData(
            *(self._dummy3,) * 11, np.zeros((0, 2), dtype=np.int64), False)
        if self.kind != k.KIND_KF:
            d4, d2, d3 = self._dummy4, np.zeros((B, 1)), self._dummy3
            self.blk = BlockTerms(d4, d4, d4, d4, d4, d2, d4, d3, d4, d3)
            self.j0 = 0
        # lanes: the UKF of a large batch, model terms evaluated inside the kernel, for the sizes it
        # is compiled for (fits_lanes: the paper vehicle's counts; another layout or law runs one
        # variant at a time). A smaller batch (one log) does not even import it.
        self.lanes = False
        if may_use_lanes(self.kind, B) and not obs.tuning.speed_rate_terms:
            self.lanes = fits_lanes(obs)
        self.needs_terms = not self.lanes and self.kind == k.KIND_KF
        if self.lanes:
            self._bind_lanes(obs)

    @staticmethod
    def _model_data(obs) -> ModelData:
        """The model's arrays for kernels.speed_terms_into (variant axis first)."""
        a = obs.model.arrays
        f = lambda v: np.ascontiguousarray(v, dtype=float)
        rhs_c, rhs_u, tr = a.transposed
        acc = np.array([(row, beta) for row, beta, _ in a.accelerometers], dtype=np.int64).reshape(-1, 2)
        return ModelData(f(a.Mc), f(a.Mu), f(a.Mi), f(rhs_c), f(rhs_u), f(tr["Lct"]), f(tr["Lit"]), f(tr["Vct"]),
                         f(tr["Vut"]), f(tr["Wct"]), f(tr["Wut"]), acc, bool(obs.tuning.speed_rate_terms))

    def _bind_lanes(self, obs) -> None:
        """Model arrays, patterns and parameters with the variant axis last (filters.compiled.lanes)."""
        from filters.compiled import lanes

        self.lanes_mod = lanes
        a = obs.model.arrays
        last = lambda v: np.ascontiguousarray(np.moveaxis(np.asarray(v, dtype=float), 0, -1))
        rhs_c, rhs_u, _ = a.transposed
        self.model_l = (last(a.Mc), last(a.Mu), last(a.Mi), last(rhs_c), last(rhs_u), last(a.Lc), last(a.Li),
                        last(a.Vc), last(a.Vu), last(a.Wc), last(a.Wu),
                        np.ascontiguousarray(a.gravity_rows[0]))   # g: the same in every variant
        # nonzero patterns: L, V, W from their coefficients; A0 and BG (rational in u) from the
        # solve at three unrelated speeds, over every variant
        from filters.model import speed_terms
        pA = np.zeros((a.nx, a.nx), dtype=bool)
        pB = np.zeros((a.nx, a.G.shape[-1]), dtype=bool)
        for u in (3.7, 17.3, 41.9):
            t = speed_terms(a, u)
            pA |= (t.A0 != 0).any(axis=0)
            pB |= (t.BG != 0).any(axis=0)
        nz = lambda *arrs: np.ascontiguousarray(np.any([(np.asarray(v) != 0).any(axis=0) for v in arrs], axis=0))
        pL, pV, pW = nz(a.Lc, a.Li), nz(a.Vc, a.Vu), nz(a.Wc, a.Wu)
        pAc = pA | (pB.astype(int) @ pL.astype(int) > 0)           # Ac = A0 - BG C L
        # the rates' rows: [A0 | BG] over [x | F]; a row is summed over two states only if its tyre
        # forces are all zero (a kinematic rate)
        rows_A = sparse_rows(pA)
        rows_A[pB.any(axis=1)] = lanes.DENSE
        # (the kernel's patterns, the speed terms' patterns, the two-column rows)
        self.pat = ((np.ascontiguousarray(pA), np.ascontiguousarray(pB), pL, pV),
                    (nz(a.Mu), nz(a.Mi), nz(rhs_u), nz(a.Li), nz(a.Vu), nz(a.Wu)),
                    (sparse_rows(pL), rows_A, sparse_rows(pV), sparse_rows(pW), sparse_rows(pAc)))
        # the records with the variant axis last (records.*.cut_lanes): the process noise's diagonal
        # (n, B); the gravity terms are the model's (model_l)
        T = lambda v: np.ascontiguousarray(np.moveaxis(v, 0, -1))
        lp_l = self.lp._replace(**{k: T(getattr(self.lp, k)) for k in TyreData.PER_VARIANT})
        pp_l = self.pp._replace(dc_lo=T(self.pp.dc_lo), dc_hi=T(self.pp.dc_hi))
        fp_l = self.fp._replace(q=T(np.diagonal(self.fp.q, axis1=1, axis2=2)), gt=np.zeros((1, 1, self.batch)))
        # lanes split into one chunk per thread (each chunk's arrays contiguous)
        self.chunks = _chunks(self.batch, self.parallel, LANES_MIN_BATCH)
        c = lambda v, b0, b1: np.ascontiguousarray(v[..., b0:b1])
        self.static_c = []
        for b0, b1 in self.chunks:
            m = tuple(c(v, b0, b1) for v in self.model_l[:-1]) + (self.model_l[-1],)
            self.static_c.append((m, lp_l.cut_lanes(b0, b1), pp_l.cut_lanes(b0, b1), fp_l.cut_lanes(b0, b1)))

    def bind_block(self, block, j0: int) -> None:
        """The model terms of a block of steps (index k - j0), made contiguous for the kernels."""
        f = lambda a: np.ascontiguousarray(a, dtype=float)
        cache = block.cache
        if self.kind == self.k.KIND_KF:
            Phi, Gam, Cm, Dm = f(cache["Phi"]), f(cache["Gam"]), f(cache["C"]), f(cache["D"])
        else:
            Phi, Cm, Gam, Dm = self._dummy4, self._dummy4, self._dummy3, self._dummy3
        self.blk = BlockTerms(f(block.A0t), f(block.BGt), f(block.Lt), f(block.Vt), f(block.Wt), f(block.u), Phi, Gam,
                              Cm, Dm)
        self.j0 = j0

    def bind_data(self, speed, steer, slips, z, mask, dt, subs, rate, states, cov, nis) -> None:
        """Per-step arrays of the log, (B, N, ...), and the driver's output arrays (written in place);
        rate (B, N) m/s^2 the speed rate of the u' beta terms, None without them."""
        f = lambda a: np.ascontiguousarray(a, dtype=float)
        # a writable copy: np.broadcast_to's view is read-only, and numba types a read-only array
        # apart, so a run with the speed-rate terms would compile every kernel a second time
        rate = np.zeros(speed.shape) if rate is None else np.array(np.broadcast_to(rate, speed.shape), dtype=float)
        if self.lanes:
            # the variant axis first as given: a chunk of lanes is a view (the kernel reads one
            # step's values into its lanes-last buffers)
            speed, steer, slips, z, dt = f(speed), f(steer), f(slips), f(z), f(dt)
            mask, subs = np.ascontiguousarray(mask, dtype=np.bool_), np.ascontiguousarray(subs, dtype=np.int64)
            data = LogData(speed, steer, slips, z, mask, dt, subs, rate)
            self.data_c = [data.cut(b0, b1) for b0, b1 in self.chunks]
        else:
            self.data = LogData(f(speed), f(steer), f(slips), f(z), np.ascontiguousarray(mask, dtype=np.bool_), f(dt),
                                np.ascontiguousarray(subs, dtype=np.int64), rate)
        self.out = (states, cov, nis)

    def _run_lanes(self, k0: int, k1: int, x: np.ndarray, P: np.ndarray):
        states, cov, nis = self.out
        n_counts = self.k.N_COUNTS

        def args(k_end):
            xs = tuple(np.ascontiguousarray(np.moveaxis(x[b0:b1], 0, -1), dtype=float) for b0, b1 in self.chunks)
            Ps = tuple(np.ascontiguousarray(np.moveaxis(P[b0:b1], 0, -1), dtype=float) for b0, b1 in self.chunks)
            counts = tuple(np.zeros((n_counts, b1 - b0), dtype=np.int64) for b0, b1 in self.chunks)
            outs = tuple(Outputs(states[b0:b1], cov[b0:b1], nis[b0:b1], cnt) for (b0, b1), cnt in zip(self.chunks, counts))
            return xs, Ps, counts, outs

        def call(k_end, xs, Ps, outs):
            """One chunk of lanes per thread."""
            reached = np.empty(len(self.chunks), dtype=np.int64)

            def one(c):
                m, lpc, ppc, fpc = self.static_c[c]
                reached[c] = self.lanes_mod.lane_ukf_block(self.law, k0, k_end, xs[c], Ps[c], m, self.pat,
                                                           self.data_c[c], lpc, ppc, fpc, outs[c])
            _in_threads(one, len(self.chunks))
            return reached

        xs, Ps, counts, outs = args(k1)
        reached = call(k1, xs, Ps, outs)
        if not (reached == reached.min()).all():
            # chunks stopped at different steps: bring every chunk to the earliest
            k_end = int(reached.min())
            xs, Ps, counts, outs = args(k_end)
            reached = call(k_end, xs, Ps, outs)
        self._add_counts(np.concatenate([cnt.T for cnt in counts]))
        x = np.concatenate([np.moveaxis(v, -1, 0) for v in xs])
        P = np.concatenate([np.moveaxis(v, -1, 0) for v in Ps])
        return np.ascontiguousarray(x), np.ascontiguousarray(P), int(reached.min())

    def _add_counts(self, counts) -> None:
        k = self.k
        self.counts_to["stiffness_clamps"] += counts[:, k.COUNT_STIFFNESS]
        self.counts_to["eigenvalue_caps"] += counts[:, k.COUNT_EIGEN]
        self.counts_to["friction_clamps"] += counts[:, k.COUNT_FRICTION]
        self.counts_to["gated_measurements"] += counts[:, k.COUNT_GATED]

    def run(self, k0: int, k1: int, x: np.ndarray, P: np.ndarray):
        """Run usual steps k0 <= k < k1. Returns (x, P, k reached): k1, or the step the numpy code
        must run next (every variant is then at the state before it)."""
        if self.lanes:
            return self._run_lanes(k0, k1, x, P)
        x0 = np.array(x, dtype=float, order="C")
        P0 = np.array(P, dtype=float, order="C")
        fp = self.fp._replace(gt=self.gt)

        def call(k_end):
            x, P = x0.copy(), P0.copy()
            counts = np.zeros((self.batch, self.k.N_COUNTS), dtype=np.int64)
            out = Outputs(*self.out, counts)
            stop = np.empty(self.batch, dtype=np.int64)

            def one(c):
                b0, b1 = self.chunks[c]
                # every record carries the variant axis first: the chunk's variants are views
                stop[b0:b1] = self.run_block(
                    self.law, k0, k_end, self.j0, x[b0:b1], P[b0:b1], self.blk.cut(b0, b1), self.md.cut(b0, b1),
                    self.data.cut(b0, b1),
                    self.lp.cut(b0, b1), self.pp.cut(b0, b1), fp.cut(b0, b1), out.cut(b0, b1))
            _in_threads(one, len(self.chunks))
            return x, P, counts, stop

        x, P, counts, stop = call(k1)
        reached = int(stop.min())
        if reached < k1 and not (stop == reached).all():
            # some variants went further: bring every variant to the same step
            x, P, counts, _ = call(reached)
        self._add_counts(counts)
        return x, P, reached


def entry_points_for(names) -> set[str]:
    """The kernels' entry points the named observers run on (filters.observers.DEFINITIONS)."""
    from filters.observers import DEFINITIONS

    k = _kernels()
    return {k.ENTRY_POINTS[(filter_kind(DEFINITIONS[n].filter), DEFINITIONS[n].eigen_cap)] for n in names}


def kernels_cached(names, variants: int = 1) -> bool:
    """Whether numba's on-disk cache holds, for the current source, every entry point the named
    observers need for a batch of ``variants`` variants (from LANES_MIN_BATCH on, a UKF's batch may
    run on the lanes kernel: that too), so a run would load them (about a second) rather than
    compile them (minutes). Reads numba's cache index only; any doubt (a numba whose cache
    internals differ) says False."""
    from filters.observers import DEFINITIONS

    k = _kernels()
    try:
        dispatchers = [getattr(k, name) for name in entry_points_for(names)]
        if any(may_use_lanes(filter_kind(DEFINITIONS[n].filter), variants) for n in names):
            from filters.compiled import lanes

            dispatchers.append(lanes.lane_ukf_block)
        return all(bool(d._cache._cache_file._load_index()) for d in dispatchers)
    except Exception:   # noqa: BLE001 - private numba API: when it moves, assume nothing is cached
        return False

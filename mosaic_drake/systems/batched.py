"""Many MOSAIC trials as one Drake system: the batched engine of sweeps and studies.

:class:`BatchedMosaic` is one ``LeafSystem`` holding N trials of one plant: N·nx continuous states whose
derivative is the plant's vectorized numpy derivative (:attr:`~mosaic_drake.plants.base.PlantSpec.derivative`)
under each trial's held torque, and one periodic update per tick dt that runs every trial's forward
models, controllers and mixer at once, adds the trial's own noise, and accumulates the trial's
statistics (first tick in the goal region, ticks inside at the end, hence the tick it settled in the
region for good, peak |u|, the tick and reason it
failed, optionally its dominant module per tick). Integrated by Drake's ``Simulator`` with the same
fixed-step Runge–Kutta scheme as a single run, as the Simulator's root system.

The semantics are a single run's (:mod:`mosaic_drake.systems.controller`): at tick k the models predict the backward difference
(x_k − x_{k−1})/dt at the midpoint with the previous commanded torque; E follows Eq. 7's brief average;
λ = softmax(log λ̂ − E/2σ²) with the prior in the log domain (row k of the trial's table at tick k,
the last row held after its end); u = Σ λ_i·u_i, clipped to the trial's torque limit; the applied
torque adds the trial's noise, N(0, dt) by default. Before tick 0, x_{−1} = x_0 − dt·f(x_0, 0) and
u_{−1} = 0. The equations from the residuals on (r, e, E, λ, the modules' torques, u and the symbolic
prior's belief) are :mod:`mosaic_drake.core.tick`'s array functions; this module evaluates the plant and
the wrapped differences, and keeps the statistics.

**A trial's result depends only on its own parameters and seed.** Every array has the trial axis last;
every reduction over modules or state components is a Python loop over the small axis in a fixed
order (never a BLAS/einsum kernel, whose summation order changes with the batch size), and each trial's
noise comes from its own generator, ``numpy.random.default_rng(seed)``. So a trial gives bitwise the same
numbers alone, at any position in a batch of any size, in any process. (Its noise stream is not Drake's
``RandomSource``'s, so it is not bitwise the per-trial engine's trial of the same seed: the two agree in
statistics.) Two shortcuts keep that exact: a term whose coefficient is 0.0 in every trial of the batch
is skipped (c + 0·d == c for finite d), and a wrap(x_j − v) shared by modules with the same v is
computed once.

**Two paths run the same tick.** :class:`_Tick` is the numpy reference; with ``kernel="compiled"``
(or ``"auto"`` where numba imports) :class:`_CompiledTick` runs the same tick and the plant's derivative
compiled by numba (:mod:`mosaic_drake.systems.compiled`), in this same system with the same state, ports
and results. Within either path the independence above holds bitwise; between them the numbers agree
to floating-point tolerance. :attr:`BatchedMosaic.kernel` says which path a system runs.

**A trial that goes non-finite** (or whose state exceeds ``state_limit``) is marked failed at that tick
with its reason, its state is frozen at its last finite value (derivative zero) and its torque zeroed;
no other trial changes by a bit.
"""

import math
import os
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from pydrake.systems.framework import LeafSystem

from ..core.errors import (
    DT_RANGE,
    EPSILON_RANGE,
    SIGMA_RANGE,
    STATE_RANGE,
    InvalidParameterError,
    check_finite_array,
    check_positive,
    check_range,
    check_seed,
)
from ..core.modules import SATURATION, check_modules, hysteresis_branch, saturate
from ..core.symbolic import PRIOR_FLOOR, SymbolicBelief
from ..core.tick import (
    brief_average,
    brief_average_decays,
    clip_torque,
    error_scale,
    logits,
    mixed_torque,
    module_arrays,
    module_torques,
    residuals,
    softmax,
    squared_errors,
    stack_symbolic_tables,
    symbolic_log_prior,
    symbolic_predict,
    symbolic_update,
)
from .noise import check_noise_input, standard_normals, velocity_normals

#: How the errors measure ẋ (see :class:`BatchedMosaic`).
LOOP_BREAKS = ("midpoint", "exact")

#: Why a trial failed (``failure`` codes).
FAILURES = {0: None, 1: "the state became non-finite or exceeded the state limit",
            2: "the torque became non-finite"}
_TWO_PI = 2.0 * np.pi


def _wrap(d):
    """Angles into (−π, π], as :func:`~mosaic_drake.core.modules.wrap_angles`."""
    return np.pi - np.mod(np.pi - d, _TWO_PI)


@dataclass(frozen=True)
class BatchTrial:
    """One trial of a batch.

    Attributes:
        modules: its modules (e.g. its own R's); every trial of a batch has the same number.
        x0: its initial state. seed: its noise seed.
        sigma, epsilon, torque_limit: Eqs. 4 and 7 and the |u| limit (None: none).
        prior: index into the batch's log-prior tables, or None (uniform).
        schedule: instead of a table, imitation by symbols: (symbols s_1..s_m as 1-based modules,
            durations D_j [s]) from :func:`~mosaic_drake.core.symbolic.symbolic_schedule`; the trial
            then keeps a belief over the positions, as :class:`~mosaic_drake.core.symbolic.SymbolicBelief`.
        noise_std: the noise's standard deviation [N·m]; None: √dt (the paper's N(0, dt)); 0: none.
        error_scale: what the prediction errors measure (:data:`~mosaic_drake.core.tick.ERROR_SCALES`);
            every trial of a batch has the same.
        noise_input: where the noise enters (:data:`~mosaic_drake.systems.noise.NOISE_INPUTS`): the
            torque, or (``"velocity"``) each velocity, by an increment of std ``noise_std`` at each tick
            after the tick's measurement, the torque then noiseless.
    """

    modules: tuple
    x0: tuple
    seed: int
    sigma: float = 1.0
    epsilon: float = 0.0
    torque_limit: Optional[float] = None
    prior: Optional[int] = None
    noise_std: Optional[float] = None
    schedule: Optional[tuple] = None
    error_scale: str = "derivative"
    noise_input: str = "torque"


class BatchSpec:
    """The per-trial arrays of a batch, trial axis last (n modules, nx states, N trials)."""

    def __init__(self, trials: Sequence[BatchTrial], prior_tables: Sequence[np.ndarray], dt: float):
        if not trials:
            raise InvalidParameterError("trials", "a batch needs at least one trial.")
        self.N = N = len(trials)
        first = check_modules(trials[0].modules)
        self.n, self.nx = n, nx = len(first), first[0].num_states
        if first[0].num_inputs != 1:
            raise InvalidParameterError("modules", "the batched engine drives one input (nu = 1).")
        self.angle_indices, self.wrap = first[0].angle_indices, first[0].wrap
        self.xi = np.empty((n, nx, N))
        self.A = np.empty((n, nx, nx, N))
        self.B = np.empty((n, nx, N))
        self.c = np.empty((n, nx, N))
        self.K = np.empty((n, nx, N))
        cache = {}
        for j, trial in enumerate(trials):
            key = id(trial.modules)
            if key not in cache:
                modules = check_modules(trial.modules)
                if len(modules) != n or modules[0].num_states != nx or any(
                        (m.angle_indices, m.wrap) != (self.angle_indices, self.wrap) for m in modules):
                    raise InvalidParameterError(
                        "modules", "every trial of a batch needs the same number of modules of one plant, under one "
                                   "wrap convention.")
                cache[key] = (np.array([m.x for m in modules]), np.array([m.A for m in modules]),
                              np.array([m.B[:, 0] for m in modules]), np.array([m.c for m in modules]),
                              np.array([m.K[0] for m in modules]))
            self.xi[..., j], self.A[..., j], self.B[..., j], self.c[..., j], self.K[..., j] = cache[key]
        self.x0 = np.array([check_finite_array("x0", t.x0, (nx,)) for t in trials]).T.copy()
        if np.any(np.abs(self.x0) > STATE_RANGE):
            raise InvalidParameterError("x0", f"every start's entries must lie within ±{STATE_RANGE:g}.")
        self.seed = [check_seed("seed", t.seed) for t in trials]
        self.error_scale = trials[0].error_scale
        self.error_weight, self.normalized = error_scale(self.error_scale, dt)
        if any(t.error_scale != self.error_scale for t in trials):
            raise InvalidParameterError("error_scale", "every trial of a batch needs the same error_scale.")
        self.sigma = np.array([check_range("sigma", t.sigma, *SIGMA_RANGE) for t in trials])
        self.epsilon = np.array([check_range("epsilon", t.epsilon, *EPSILON_RANGE) for t in trials])
        self.torque_limit = np.array([np.inf if t.torque_limit is None else
                                      check_positive("torque_limit", t.torque_limit) for t in trials])
        self.noise_std = np.array([math.sqrt(dt) if t.noise_std is None else
                                   check_range("noise_std", t.noise_std, 0.0, 1e6) for t in trials])
        self.velocity_noise = np.array([check_noise_input(t.noise_input) == "velocity" for t in trials])
        tables = [np.asarray(p, dtype=float) for p in prior_tables]
        for p in tables:
            if p.ndim != 2 or p.shape[1] != n or len(p) == 0 or np.any(np.isnan(p)) or np.any(p == np.inf):
                raise InvalidParameterError(
                    "prior_tables", f"each log-prior table must have shape (T, {n}) with no NaN or +inf.")
        T = max([len(p) for p in tables] + [1])
        self.prior_tables = np.zeros((len(tables) + 1, T, n))  # the last one, zeros: no prior
        for i, p in enumerate(tables):
            self.prior_tables[i, :len(p)] = p
            self.prior_tables[i, len(p):] = p[-1]
        none = len(tables)
        self.prior_index = np.array([none if t.prior is None else int(t.prior) for t in trials], dtype=np.intp)
        if np.any((self.prior_index < 0) | (self.prior_index > none)):
            raise InvalidParameterError("prior", f"a trial's prior must index one of the {none} tables.")
        self.beliefs = {}  # trial → SymbolicBelief (checked schedules)
        for j, t in enumerate(trials):
            if t.schedule is not None:
                if t.prior is not None:
                    raise InvalidParameterError("schedule", "a trial takes a prior table or a schedule, not both.")
                symbols, durations = t.schedule
                self.beliefs[j] = SymbolicBelief(symbols, durations, n, dt=dt, sigma=float(self.sigma[j]))


class _Tick:
    """What one tick does to every trial, vectorized; the statistics live in a (F, N) array S."""

    def __init__(self, spec: BatchSpec, plant, success, dt: float, ticks: int, state_limit: float,
                 record_dominant: bool, record_states: bool = False, loop_break: str = "midpoint"):
        self.spec, self.plant, self.dt, self.ticks = spec, plant, dt, ticks
        self.exact = loop_break == "exact"
        self.state_limit = state_limit
        n, nx, N = spec.n, spec.nx, spec.N
        self.n, self.nx, self.N = n, nx, N
        # Rows of S: x_prev (nx), u_prev, u_applied, E (n), first inside tick, inside run, peak |u|,
        # failure tick, failure code, then the largest |x_j − x0_j| of each angle j (its excursion).
        self.UPREV, self.UAPP, self.E = nx, nx + 1, nx + 2
        self.FIRST, self.RUN, self.PEAK, self.FTICK, self.FCODE = range(nx + 2 + n, nx + 7 + n)
        self.EXCURSION = nx + 7 + n
        self.excursion_angles = tuple(plant.angle_indices)  # the plant's angles, whatever the modules wrap
        self.F = self.EXCURSION + len(self.excursion_angles)
        self._symbolic_setup(spec)
        self._branch_setup(spec)
        eps = spec.epsilon
        self.decay = brief_average_decays(dt, eps)
        self.use_decay = bool(np.any(eps > 0))
        self.inv2s2 = 1.0 / (2.0 * spec.sigma ** 2)
        self.has_limit = bool(np.any(np.isfinite(spec.torque_limit)))
        self.use_prior = bool(np.any(spec.prior_index != len(spec.prior_tables) - 1) or spec.beliefs)
        self.prior = np.ascontiguousarray(np.transpose(spec.prior_tables, (1, 2, 0)))  # (T, n, tables)
        self.noise = np.zeros((ticks + 1, N))  # the torque noise, and the velocity increments (kicks)
        nq = plant.num_positions
        self.VELOCITY = nq  # the first velocity row of x
        self.kicks = np.zeros((ticks + 1, nq if spec.velocity_noise.any() else 0, N))
        for j in range(N):
            if spec.velocity_noise[j]:
                self.kicks[:, :, j] = spec.noise_std[j] * velocity_normals(spec.seed[j], ticks, nq)
            else:
                self.noise[:, j] = spec.noise_std[j] * standard_normals(spec.seed[j], ticks)
        self.dominant = np.zeros((ticks, N), dtype=np.int8) if record_dominant else None
        self.states = np.zeros((ticks, nx, N)) if record_states else None
        self.angles = frozenset(spec.angle_indices)
        self.saturate = spec.wrap == "saturated"
        self.success = success
        self.arrays = module_arrays(spec.A, spec.B, spec.c, spec.K)
        self.xi = [[float(spec.xi[i, j, 0]) if np.all(spec.xi[i, j] == spec.xi[i, j, 0])
                    else np.ascontiguousarray(spec.xi[i, j]) for j in range(nx)] for i in range(n)]

    def _symbolic_setup(self, spec: BatchSpec) -> None:
        """The trials that imitate by symbols: their beliefs' tables side by side, padded to M positions
        (:func:`~mosaic_drake.core.tick.stack_symbolic_tables`), and the rows of S that hold each one's
        log-belief ℓ (M), argmax position and ticks on it."""
        self.sym = np.array(sorted(spec.beliefs), dtype=np.intp)
        if not self.sym.size:
            return
        self.sym_tables = stack_symbolic_tables([spec.beliefs[j].tables for j in self.sym])
        self.M = M = self.sym_tables.module.shape[0]
        self.BELIEF = self.F
        self.POSITION, self.ON = self.F + M, self.F + M + 1
        self.F += M + 2

    def _branch_setup(self, spec: BatchSpec) -> None:
        """Under the ``"hysteresis"`` wrap, the rows of S that hold each wrapped signal's branch (in
        turns, NaN before its first tick): the midpoint's (signal 0) and x_k's (signal 1), per module
        and angle, BRANCH + (signal·n + i)·angles + a; and ``angle_position`` (nx,): a's of the angles, −1 else."""
        self.hysteresis = spec.wrap == "hysteresis"
        self.angle_position = np.full(self.nx, -1, dtype=np.intp)
        self.angle_position[list(spec.angle_indices)] = np.arange(len(spec.angle_indices))
        self.BRANCH, self.branch_rows = self.F, (2 * self.n * len(spec.angle_indices) if self.hysteresis else 0)
        self.F += self.branch_rows

    def _symbolic_prior(self, S):
        """Steps 1–2 for the symbolic trials: ℓ⁻ = predict(ℓ) and log λ̂ (n, Ns), before E_k."""
        predicted = symbolic_predict(S[self.BELIEF:self.BELIEF + self.M][:, self.sym], self.sym_tables)
        return predicted, symbolic_log_prior(predicted, self.sym_tables, self.n, PRIOR_FLOOR)

    def _symbolic_update(self, S, S_new, predicted, e, frozen) -> None:
        """Steps 3–4: ℓ = normalize(ℓ⁻ − E_{s_j}/2σ²), then the clock fallback; frozen trials keep theirs."""
        cols, M = self.sym, self.M
        ell, position, on = symbolic_update(predicted, e[:, cols], self.inv2s2[cols], self.sym_tables,
                                            S[self.POSITION, cols].astype(int), S[self.ON, cols])
        keep = frozen[cols]
        S_new[self.BELIEF:self.BELIEF + M, cols] = np.where(keep, S[self.BELIEF:self.BELIEF + M, cols], ell)
        S_new[self.POSITION, cols] = np.where(keep, S[self.POSITION, cols], position)
        S_new[self.ON, cols] = np.where(keep, S[self.ON, cols], on)

    def derivative(self, x, u):
        return self.plant.derivative(x, u[None, :])

    def initial(self) -> np.ndarray:
        S = np.zeros((self.F, self.N))
        x0 = self.spec.x0
        S[:self.nx] = x0 - self.dt * self.derivative(x0, np.zeros(self.N))
        S[self.FIRST] = S[self.FTICK] = -1
        if self.sym.size:  # ℓ one-hot at position 1
            S[self.BELIEF + 1:self.BELIEF + self.M, self.sym] = -np.inf
        S[self.BRANCH:self.BRANCH + self.branch_rows] = np.nan  # no branch yet
        return S

    def _differences(self, x, S=None, signal: int = 1, branches=None):
        """wrap(x − x_i) per module (n, nx, N), each distinct wrap computed once. Under the
        ``"hysteresis"`` wrap, on the signal's branches in S, its new branches written into ``branches``."""
        if self.hysteresis:
            return self._branched(x, S, signal, branches)
        d = np.empty((self.n, self.nx, self.N))
        cache = {}
        for i in range(self.n):
            for j in range(self.nx):
                v = self.xi[i][j]
                key = (j, v) if isinstance(v, float) else None
                w = cache.get(key) if key else None
                if w is None:
                    w = x[j] - v
                    if j in self.angles:
                        w = _wrap(w)
                        if self.saturate:
                            w = saturate(w)
                    if key:
                        cache[key] = w
                d[i, j] = w
        return d

    def _branched(self, x, S, signal: int, branches):
        """x − x_i − 2π·branch per module for the angles (:func:`~mosaic_drake.core.modules.hysteresis_branch`)."""
        d = np.empty((self.n, self.nx, self.N))
        angles = len(self.spec.angle_indices)
        for i in range(self.n):
            for j in range(self.nx):
                s = x[j] - self.xi[i][j]
                a = self.angle_position[j]
                if a >= 0:
                    row = (signal * self.n + i) * angles + a
                    branches[row] = k = hysteresis_branch(s, S[self.BRANCH + row])
                    s = s - _TWO_PI * k
                d[i, j] = s
        return d

    def _inside(self, x):
        """The success region's own test, per trial (it works row by row: no trial sees another)."""
        return self.success.inside(x.T, self.plant)

    def _broken(self, x):
        bad = np.zeros(self.N, dtype=bool)
        for j in range(self.nx):
            bad |= ~np.isfinite(x[j]) | (np.abs(x[j]) > self.state_limit)
        return bad

    def tick(self, k: int, x: np.ndarray, S: np.ndarray, S_new: np.ndarray):
        """Tick k at state x (nx, N): writes S_new; returns (the state to go on from, whether a trial
        failed just now and that state differs from x: its last finite state)."""
        n, nx, spec = self.n, self.nx, self.spec
        with np.errstate(all="ignore"):  # a diverging trial is caught below, alone
            failed = S[self.FCODE] != 0
            newly = self._broken(x) & ~failed
            frozen = failed | newly
            if frozen.any():
                x = np.where(frozen, S[:nx], x)
            x_prev, u_prev = S[:nx], S[self.UPREV]
            branches = S[self.BRANCH:self.BRANCH + self.branch_rows].copy() if self.hysteresis else None
            if self.exact:  # the plant's own ẋ at x_k under the torque that acted, predicted at x_k
                xdot = self.derivative(x, S[self.UAPP])
                d = self._differences(x, S, 1, branches)
            else:  # the backward difference over the tick just ended, predicted at its midpoint
                xdot = (x - x_prev) / self.dt
                d = self._differences(0.5 * (x + x_prev), S, 0, branches)
            e = squared_errors(residuals(d, xdot, u_prev, self.arrays), spec.error_weight, spec.normalized)
            if self.use_decay:
                e = brief_average(S[self.E:self.E + n], e, self.decay)
            if self.use_prior:
                log_prior = self.prior[min(k, len(self.prior) - 1)][:, spec.prior_index]
                if self.sym.size:
                    predicted, log_prior[:, self.sym] = self._symbolic_prior(S)
                lam = softmax(logits(e, self.inv2s2, log_prior))
            else:
                lam = softmax(logits(e, self.inv2s2))
            dk = d if self.exact else self._differences(x, S, 1, branches)  # the exact break predicts at x_k too
            u = mixed_torque(lam, module_torques(dk, self.arrays))
            bad_u = ~np.isfinite(u) & ~frozen  # before the clip, which would make an infinite torque ±limit
            if self.has_limit:
                u = clip_torque(u, spec.torque_limit)
            S_new[self.FIRST:] = S[self.FIRST:]
            if self.hysteresis:  # this tick's branches, once computed
                S_new[self.BRANCH:self.BRANCH + self.branch_rows] = branches
            if frozen.any() or bad_u.any():
                S_new[self.FTICK] = np.where(newly | bad_u, k, S[self.FTICK])
                S_new[self.FCODE] = np.where(newly, 1, np.where(bad_u, 2, S[self.FCODE]))
                frozen = frozen | bad_u
                u = np.where(frozen, 0.0, u)
                e = np.where(frozen, S[self.E:self.E + n], e)
            if self.sym.size:
                self._symbolic_update(S, S_new, predicted, e, frozen)
            applied = np.where(frozen, 0.0, u + self.noise[k])
            S_new[:nx] = x
            S_new[self.UPREV] = u
            S_new[self.UAPP] = applied
            S_new[self.E:self.E + n] = e
            inside = self._inside(x) & ~frozen
            first = S[self.FIRST]
            S_new[self.FIRST] = np.where(inside & (first < 0), k, first)
            S_new[self.RUN] = np.where(inside, S[self.RUN] + 1, 0.0)
            S_new[self.PEAK] = np.maximum(S[self.PEAK], np.where(frozen, 0.0, np.abs(u)))
            for a, j in enumerate(self.excursion_angles):
                row = self.EXCURSION + a
                S_new[row] = np.maximum(S[row], np.where(frozen, 0.0, np.abs(x[j] - spec.x0[j])))
            if self.dominant is not None:
                self.dominant[k] = np.argmax(lam, axis=0) + 1
            if self.states is not None:
                self.states[k] = x
            if self.kicks.shape[1]:  # the velocity increments, after the measurement; none for the failed
                x = x.copy()
                x[self.VELOCITY:self.VELOCITY + self.kicks.shape[1]] += np.where(frozen, 0.0, self.kicks[k])
                return x, True
        return x, bool(newly.any())

    def final(self, x: np.ndarray, S: np.ndarray) -> dict:
        """The statistics with the final state x_ticks counted (no update runs at the end)."""
        nx, k = self.nx, self.ticks
        S = S.copy()
        with np.errstate(all="ignore"):
            failed = S[self.FCODE] != 0
            newly = self._broken(x) & ~failed
            S[self.FTICK] = np.where(newly, k, S[self.FTICK])
            S[self.FCODE] = np.where(newly, 1, S[self.FCODE])
            frozen = failed | newly
            x = np.where(frozen, S[:nx], x)
            inside = self._inside(x) & ~frozen
            first = np.where(inside & (S[self.FIRST] < 0), k, S[self.FIRST])
            run = np.where(inside, S[self.RUN] + 1, 0.0)
            # Inside at ticks k + 1 − run … k and not at k − run: it settled at k + 1 − run.
            settle = np.where(run > 0, k + 1 - run, -1)
        return dict(final_state=x.T.copy(), first_tick=first.astype(int), run_at_end=run.astype(int),
                    settle_tick=settle.astype(int),
                    peak_torque=S[self.PEAK].copy(), failure_tick=S[self.FTICK].astype(int),
                    failure=S[self.FCODE].astype(int),
                    excursion=S[self.EXCURSION:self.EXCURSION + len(self.excursion_angles)].T.copy(),
                    dominant=None if self.dominant is None else self.dominant.T.copy(),
                    states=None if self.states is None else np.transpose(self.states, (2, 0, 1)).copy())


class _CompiledTick(_Tick):
    """:class:`_Tick` with its tick and the plant's derivative compiled (:mod:`.compiled`): the same
    set-up, layout of S, noise and final statistics; the numbers agree with :class:`_Tick`'s to
    floating-point tolerance."""

    def __init__(self, spec: BatchSpec, plant, success, dt: float, ticks: int, state_limit: float,
                 record_dominant: bool, record_states: bool = False, loop_break: str = "midpoint"):
        super().__init__(spec, plant, success, dt, ticks, state_limit, record_dominant, record_states, loop_break)
        from . import compiled

        self._kernels = compiled.kernels()
        self._rates, self._parameters = compiled.plant_rates(plant)
        self._step = compiled.plant_step(plant)
        nx = spec.nx
        angle = np.zeros(nx, dtype=bool)
        angle[list(spec.angle_indices)] = True
        self._model = (spec.xi, self.arrays, angle, compiled.shared_wraps(spec.xi),
                       SATURATION if self.saturate else np.inf, self.angle_position)
        self._layout = (self.UPREV, self.UAPP, self.E, self.FIRST, self.RUN, self.PEAK, self.FTICK, self.FCODE,
                        self.EXCURSION, self.BRANCH if self.hysteresis else -1, self.branch_rows)
        self._settings = (self.decay, self.use_decay, self.inv2s2, spec.torque_limit, self.has_limit,
                          np.ascontiguousarray(spec.x0), np.array(self.excursion_angles, dtype=np.intp),
                          spec.error_weight, spec.normalized)
        self._prior_arrays = (self.prior, spec.prior_index, self.use_prior)
        nq = plant.num_positions
        counted = np.zeros(nx, dtype=bool)
        counted[list(range(nq)) if plant.success_positions is None else list(plant.success_positions)] = True
        velocity = np.zeros(nx, dtype=bool)
        velocity[nq:2 * nq] = True
        plant_angle = np.zeros(nx, dtype=bool)
        plant_angle[list(plant.angle_indices)] = True
        self._region = (np.asarray(plant.goal, dtype=float), plant_angle, counted, velocity,
                        float(success.angle), float(success.velocity))
        self._dominant = self.dominant if self.dominant is not None else np.zeros((0, spec.N), dtype=np.int8)
        self._states = self.states if self.states is not None else np.zeros((0, nx, spec.N))
        self._no_xdot = np.zeros((nx, spec.N))
        self._step_arguments = (self.dt, self.exact, self._model, self._layout, self._settings, self._prior_arrays,
                                self.noise, self._region, self._dominant, self._states, self.state_limit,
                                self._parameters, self.kicks, self.VELOCITY)
        self.scheme = 1  # compiled.SCHEMES' number of the scheme step() takes (BatchedMosaic sets it)

    def derivative(self, x, u):
        out = np.empty(x.shape)
        self._rates(x, np.ascontiguousarray(u, dtype=float), self._parameters, out)
        return out

    def derivative_into(self, x, S, out) -> None:
        """ẋ of every trial into ``out`` under its applied torque, 0 for the failed ones."""
        self._rates(x, S[self.UAPP], self._parameters, out)
        self._kernels["_zero_frozen"](out, S, self.FCODE)

    def step(self, k: int, x: np.ndarray, S: np.ndarray, S_new: np.ndarray, x_next: np.ndarray) -> None:
        """Tick k from x, then the trials' states one tick on into ``x_next`` (:func:`.compiled._step_kernel`:
        Drake's fixed-step RK3 or RK5 step taken inside the kernel)."""
        self._step(k, x, S, S_new, x_next, *self._step_arguments, self.scheme)

    def tick(self, k: int, x: np.ndarray, S: np.ndarray, S_new: np.ndarray):
        xk, newly, frozen = self._kernels["_freeze"](x, S, self.FCODE, self.state_limit)
        xdot = self.derivative(xk, S[self.UAPP]) if self.exact else self._no_xdot
        self._kernels["_tick_kernel"](k, xk, newly, frozen, S, S_new, xdot, self.dt, self.exact, self._model,
                                      self._layout, self._settings, self._prior_arrays, self.noise,
                                      self._region, self._dominant, self._states)
        if self.kicks.shape[1]:  # the velocity increments, after the measurement; none for the failed
            velocities = slice(self.VELOCITY, self.VELOCITY + self.kicks.shape[1])
            xk[velocities] += np.where(S_new[self.FCODE] != 0, 0.0, self.kicks[k])
            return xk, True
        return xk, bool(newly.any())


def _why_not_compiled(spec: BatchSpec, plant, success) -> Optional[str]:
    """Why the compiled path cannot run this batch (None: it can)."""
    from . import compiled

    if not compiled.available():
        return "numba does not import (install the fast extra: pip install 'mosaic_drake[fast]')"
    if getattr(plant.derivative, "compiled", None) is None:
        return f"the {plant.name} declares no compiled derivative"
    if spec.beliefs:
        return "the symbolic prior runs on the numpy path only"
    # The stock SuccessRegion's inside() is what the kernel computes (found by name: this layer does
    # not import the experiments').
    stock = next((c for c in type(success).__mro__ if c.__name__ == "SuccessRegion"
                  and c.__module__.endswith(".experiments.config")), None)
    if stock is None or type(success).inside is not stock.inside:
        return "a success region with its own inside() runs on the numpy path only"
    return None


class BatchedMosaic(LeafSystem):
    """N MOSAIC trials of one plant in one system (see the module docstring).

    .. pydrake_system::

        name: BatchedMosaic
        output_ports:
        - statistics

    Continuous state: the N trials' states, (nx, N) flattened (entry j of every trial, then j + 1); a
    discrete group of the same layout instead when the kernel takes the steps (``scheme``, below).
    Discrete state: one group (F, N) flattened: x_{k−1}, u_{k−1}, the applied torque, E, and the
    statistics. ``statistics`` is that group (a state output port: no direct feedthrough).

    Args:
        trials: the :class:`BatchTrial` records. prior_tables: log-prior tables (T, n) they index.
        plant: the :class:`~mosaic_drake.plants.base.PlantSpec`; it must offer a ``derivative``.
        success: the :class:`~mosaic_drake.experiments.config.SuccessRegion` (its ``inside`` decides).
        dt: the tick [s]. ticks: how many ticks the run lasts.
        record_dominant: also keep each trial's dominant module per tick (for symbol sequences).
        record_states: also keep each trial's state per tick (for a teacher; ticks × nx doubles each).
        loop_break: how λ_k's errors measure ẋ: ``"midpoint"`` (the backward difference over the tick
            just ended, predicted at its midpoint with u_{k−1}: a single run's) or ``"exact"`` (the
            plant's own derivative at x_k under the torque that acted, predicted at x_k).
        state_limit: a state entry beyond this counts as diverged.
        progress: called as ``progress(k, ticks)`` after tick k's update, about ``reports`` times a
            run (every ``ceil(ticks / reports)`` ticks), to say how far the batch has got; it sees no
            state and changes none. None: no calls.
        kernel: which path runs the ticks and the derivative: ``"numpy"`` (:class:`_Tick`, the
            reference), ``"compiled"`` (numba, :mod:`.compiled`: needs the ``fast`` extra, a plant whose
            derivative declares a compiled form, no symbolic prior and the stock success region; refused
            otherwise) or ``"auto"`` (compiled where it can run, else numpy). None: the environment
            variable ``MOSAIC_DRAKE_KERNEL``, else ``"numpy"``. :attr:`kernel` says which path ran.
        scheme: the fixed-step scheme the caller's ``Simulator`` takes one step per tick with (e.g.
            ``"runge_kutta3"``), or None (unknown). When the compiled path runs and its kernel takes
            that scheme's steps itself (:data:`.compiled.SCHEMES`), it does: the trials' states are then
            a second discrete group instead of continuous state, and a tick is one call into compiled
            code instead of one per stage. :attr:`stepping` says which (``"kernel"`` or ``"simulator"``).
    """

    def __init__(self, trials: Sequence[BatchTrial], prior_tables: Sequence[np.ndarray], *, plant,
                 success, dt: float, ticks: int, record_dominant: bool = False, record_states: bool = False,
                 loop_break: str = "midpoint", state_limit: float = 1e6, progress=None, reports: int = 100,
                 kernel: Optional[str] = None, scheme: Optional[str] = None):
        super().__init__()
        from . import compiled

        name = "kernel"
        if kernel is None:
            name, kernel = compiled.KERNEL_VARIABLE, os.environ.get(compiled.KERNEL_VARIABLE, "numpy")
        if not isinstance(kernel, str) or kernel not in compiled.KERNELS:
            raise InvalidParameterError(
                name, f"{name} must be one of {', '.join(compiled.KERNELS)}, got {kernel!r}.")
        if progress is not None and not callable(progress):
            raise InvalidParameterError("progress", f"progress must be callable, got {type(progress).__name__}.")
        self._progress = progress
        if plant.derivative is None:
            raise InvalidParameterError("plant", f"the {plant.name} declares no vectorized derivative.")
        self.dt = check_range("dt", dt, *DT_RANGE, unit=" s")
        self.spec = BatchSpec(trials, prior_tables, self.dt)
        if self.spec.nx != plant.num_states:
            raise InvalidParameterError("modules", f"the modules have {self.spec.nx} states, the "
                                        f"{plant.name} {plant.num_states}.")
        self.ticks = int(ticks)
        self._every = max(1, math.ceil(self.ticks / max(1, int(reports))))
        if loop_break not in LOOP_BREAKS:
            raise InvalidParameterError(
                "loop_break", f"loop_break must be one of {', '.join(LOOP_BREAKS)}, got {loop_break!r}.")
        why_not = "asked for" if kernel == "numpy" else _why_not_compiled(self.spec, plant, success)
        if kernel == "compiled" and why_not:
            raise InvalidParameterError("kernel", f"kernel='compiled' is not available here: {why_not}.")
        #: Which path runs the ticks: "compiled" (numba, :mod:`.compiled`) or "numpy" (:class:`_Tick`).
        self.kernel = "numpy" if why_not else "compiled"
        core = _CompiledTick if self.kernel == "compiled" else _Tick
        self.core = core(self.spec, plant, success, self.dt, self.ticks, state_limit, record_dominant,
                         record_states, loop_break)
        if scheme is not None and not isinstance(scheme, str):
            raise InvalidParameterError("scheme", f"scheme must be a scheme's name or None, got {scheme!r}.")
        #: Who steps the trials' states: "kernel" (the compiled kernel, one call a tick) or "simulator"
        #: (the Simulator's integrator, on continuous state).
        self.stepping = "kernel" if self.kernel == "compiled" and scheme in compiled.SCHEMES else "simulator"
        if self.stepping == "kernel":
            self.core.scheme = compiled.SCHEMES[scheme]
        nx, N = self.spec.nx, self.spec.N
        self._shape = (nx, N)
        if self.stepping == "kernel":
            self._X = self.DeclareDiscreteState(nx * N)
        else:
            self.DeclareContinuousState(nx * N)
        self._S = self.DeclareDiscreteState(self.core.F * N)
        self.DeclareStateOutputPort("statistics", self._S)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.dt, 0.0, self._update)

    def _statistics(self, context) -> np.ndarray:
        return context.get_discrete_state(self._S).get_value().reshape(self.core.F, self.spec.N)

    def DoCalcTimeDerivatives(self, context, derivatives):
        x = context.get_continuous_state_vector().get_value().reshape(self._shape)
        S = self._statistics(context)
        out = derivatives.get_mutable_vector().get_mutable_value().reshape(self._shape)
        if self.kernel == "compiled":
            self.core.derivative_into(x, S, out)
            return
        frozen = S[self.core.FCODE] != 0
        with np.errstate(all="ignore"):
            out[:] = self.core.derivative(x, S[self.core.UAPP])
        if frozen.any():
            out[:, frozen] = 0.0

    def _update(self, context, state):
        k = int(round(context.get_time() / self.dt))
        S_new = state.get_mutable_discrete_state(self._S).get_mutable_value().reshape(self.core.F, self.spec.N)
        if self.stepping == "kernel":
            x_next = state.get_mutable_discrete_state(self._X).get_mutable_value().reshape(self._shape)
            self.core.step(k, self._states(context), self._statistics(context), S_new, x_next)
        else:
            self._tick(k, context, state, S_new)
        if self._progress is not None and (k + 1) % self._every == 0:
            self._progress(k + 1, self.ticks)

    def _states(self, context) -> np.ndarray:
        """The trials' states x (nx, N) in ``context``."""
        if self.stepping == "kernel":
            return context.get_discrete_state(self._X).get_value().reshape(self._shape)
        return context.get_continuous_state_vector().get_value().reshape(self._shape)

    def _tick(self, k, context, state, S_new) -> None:
        """Tick k, the Simulator's integrator stepping the continuous state."""
        x_new, reset = self.core.tick(k, self._states(context), self._statistics(context), S_new)
        if reset:  # a trial just failed: it carries on, frozen, from its last finite state
            state.get_mutable_continuous_state().get_mutable_vector().SetFromVector(x_new.ravel())

    def SetInitialState(self, context) -> None:
        """x_0 of every trial, x_{−1} = x_0 − dt·f(x_0, 0), u_{−1} = 0, empty statistics."""
        context.SetTime(0.0)
        if self.stepping == "kernel":
            context.get_mutable_discrete_state(self._X).SetFromVector(self.spec.x0.ravel())
        else:
            context.SetContinuousState(self.spec.x0.ravel())
        context.get_mutable_discrete_state(self._S).SetFromVector(self.core.initial().ravel())

    def release(self) -> None:
        """Drops the batch's arrays (the trials, the noise table, the recorded symbols and states), after
        which the system cannot run or report again. pydrake 1.51 never frees a Python ``LeafSystem``
        that declares an output port or an event (drake#22515, #24162: a reference cycle through C++),
        so without this every batch a process ran would stay in its memory."""
        self.core = self.spec = None

    def results(self, context) -> dict:
        """Per-trial arrays: final_state (N, nx), first_tick (the first tick inside the goal region, −1:
        none), run_at_end (how many ticks it was inside at the end), settle_tick (the first tick from
        which it was inside to the end, −1: outside at the end), peak_torque, failure_tick,
        failure (a :data:`FAILURES` code), excursion (N, angles: the largest |x_j − x0_j| of each angle)
        and, when recorded, dominant (N, ticks) and states (N, ticks, nx)."""
        return self.core.final(self._states(context).copy(), self._statistics(context))

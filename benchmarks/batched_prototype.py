"""Prototype of a batched MOSAIC trial engine for issue 10 -- NOT yet the sweep's engine.

One Drake ``LeafSystem`` (:class:`BatchedMosaic`) steps N acrobot swing-up trials at once (N*4
continuous states, one periodic update per tick), and :func:`numpy_baseline` runs the same method as
a plain numpy loop with Drake's RK3 tableau and operation order; the two are bitwise equal. Ported
from a scratch prototype; it imports only mosaic_drake's public names, and ``run_sweep`` still uses
the per-trial engine (:class:`mosaic_drake.SwingUpRunner`).

* :func:`make_spec` -- the N trials' per-trial parameters (modules, x0, seed, σ, ε, torque limit,
  a LOG prior table index), trial axis LAST.
* :class:`BatchedMosaic` / :func:`run_batched` -- the Drake engine on a Simulator (fixed-step RK3).
* :func:`numpy_baseline` -- the numpy engine.
* :func:`check` -- independence checks: a trial alone == inside a batch of 700 mixed trials ==
  inside a 333-subset == in the batch without the failing trials (bitwise), failing trials isolate,
  numpy == Drake bitwise, and the derivative vs ``mosaic_drake.plants.acrobot.acrobot_derivative``.

Layout: every per-trial array has the trial axis last, e.g. the state is (4, N), module gains are
(n, 4, N); a reduction over modules or state components is a Python loop over the small axis in a
fixed order, so a trial's numbers never depend on the batch it is in.

Noise: per trial ``sqrt(dt) * numpy.random.default_rng(seed).standard_normal`` per tick, not Drake's
``RandomSource``, so a batched trial is not bitwise the per-trial engine's trial of the same seed;
compare success counts (``benchmarks/bench_batched.py --reference``).

Run (from the repository root)::

    .venv/bin/python benchmarks/batched_prototype.py --check     # the independence checks
    .venv/bin/python benchmarks/bench_batched.py [--trials 50] [--reference]
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import LeafSystem

from mosaic_drake.plants.acrobot import PAPER_ACROBOT, AcrobotParameters, acrobot_derivative

# --- the plant ---------------------------------------------------------------------------------
# The prototype's own derivative (Drake's acrobot_plant.cc operation order, in-place ops); the
# bitwise numpy == Drake equality and the batch-independence checks were established with it.
# check() compares it with the library's acrobot_derivative.


class _Acrobot:
    """Precomputed constants of Drake's acrobot_plant.cc MassMatrix / DynamicsBiasTerm."""

    def __init__(self, p: AcrobotParameters = PAPER_ACROBOT):
        self.p = p
        I1 = p.Ic1 + p.m1 * p.lc1 * p.lc1
        I2 = p.Ic2 + p.m2 * p.lc2 * p.lc2
        self.I2 = I2
        self.m2l1lc2 = p.m2 * p.l1 * p.lc2
        self.M00_const = I1 + I2 + p.m2 * p.l1 * p.l1
        self.two_m2l1lc2 = 2 * self.m2l1lc2
        self.g_m1_lc1 = p.gravity * p.m1 * p.lc1
        self.g_m2 = p.gravity * p.m2
        self.g_m2_lc2 = p.gravity * p.m2 * p.lc2
        self.g_s1 = p.gravity * p.m1 * p.lc1 + p.gravity * p.m2 * p.l1

    def qdd(self, th1, th2, w1, w2, tau):
        """Joint accelerations (elementwise over any array shape): M⁻¹(B·tau − bias), the 2x2
        inverse written out as Eigen's (adjugate / determinant)."""
        p = self.p
        k = self.m2l1lc2
        c2 = np.cos(th2)
        s2 = np.sin(th2)
        gs1 = np.sin(th1)
        gs1 *= self.g_s1
        gs12 = np.sin(th1 + th2)
        gs12 *= self.g_m2_lc2
        m01 = k * c2
        m01 += self.I2
        m00 = self.two_m2l1lc2 * c2
        m00 += self.M00_const
        ks2 = k * s2
        t = 2.0 * w1
        t += w2
        t *= w2
        t *= ks2
        bias0 = gs1 + gs12
        bias0 -= t                      # g-terms − m2l1lc2·s2·θ̇2(2θ̇1 + θ̇2)
        if p.b1:
            bias0 += p.b1 * w1
        bias1 = ks2 * w1
        bias1 *= w1
        bias1 += gs12
        if p.b2:
            bias1 += p.b2 * w2
        r1 = tau - bias1
        det = m00 * self.I2
        det -= m01 * m01
        a1 = self.I2 * bias0
        a1 += m01 * r1
        a1 /= det
        np.negative(a1, out=a1)         # (I2·(−bias0) − m01·r1)/det
        a2 = m00 * r1
        a2 += m01 * bias0
        a2 /= det                       # (m00·r1 − m01·(−bias0))/det
        return a1, a2


_ACRO = _Acrobot()


def prototype_derivative(X, U, params: AcrobotParameters = PAPER_ACROBOT):
    """ẋ of Drake's AcrobotPlant for states X (N, 4) and torques U (N,): returns (N, 4)."""
    X = np.asarray(X, dtype=float)
    U = np.asarray(U, dtype=float)
    plant = _ACRO if params == _ACRO.p else _Acrobot(params)
    a1, a2 = plant.qdd(X[:, 0], X[:, 1], X[:, 2], X[:, 3], U)
    return np.stack([X[:, 2], X[:, 3], a1, a2], axis=1)


def _deriv_T(x, u, out):
    """Same, trial axis last: x (4, N), u (N,), writes out (4, N)."""
    a1, a2 = _ACRO.qdd(x[0], x[1], x[2], x[3], u)
    out[0] = x[2]
    out[1] = x[3]
    out[2] = a1
    out[3] = a2
    return out


# --- per-trial parameters ----------------------------------------------------------------------

FAIL_NONE, FAIL_STATE, FAIL_TORQUE = 0, 1, 2
FAIL_REASONS = {FAIL_NONE: "", FAIL_STATE: "state non-finite or |x| > x_limit",
                FAIL_TORQUE: "torque non-finite"}


@dataclass
class BatchSpec:
    """N trials, trial axis last. n modules, nx = 4.

    xi, c, B, K: (n, 4, N); A: (n, 4, 4, N) (A[i, r, j] multiplies wrap(x - x_i)[j]);
    sigma, epsilon, torque_limit (inf = none), seed: (N,); x0: (4, N);
    prior_tables: (n_tables + 1, T, n) LOG priors, e.g. ``observe(...).log_lam`` (finite; -inf would
    exclude a module); shorter tables padded by repeating their last row; the last table is all zeros
    (= no prior). prior_index: (N,) int into prior_tables.
    angle_indices: the state entries wrapped in x - x_i (the modules' ``angle_indices``).
    """
    xi: np.ndarray
    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    K: np.ndarray
    sigma: np.ndarray
    epsilon: np.ndarray
    torque_limit: np.ndarray
    x0: np.ndarray
    seed: np.ndarray
    prior_tables: np.ndarray
    prior_index: np.ndarray
    angle_indices: tuple = (0, 1)

    @property
    def N(self):
        return self.x0.shape[1]

    @property
    def n(self):
        return self.xi.shape[0]

    def subset(self, idx) -> "BatchSpec":
        idx = np.asarray(idx)
        t = lambda a: np.ascontiguousarray(a[..., idx])
        return BatchSpec(t(self.xi), t(self.A), t(self.B), t(self.c), t(self.K), t(self.sigma),
                         t(self.epsilon), t(self.torque_limit), t(self.x0), t(self.seed),
                         self.prior_tables, t(self.prior_index), self.angle_indices)


def make_spec(trials: Sequence[dict], prior_tables: Sequence[np.ndarray] = ()) -> BatchSpec:
    """trials: dicts with keys modules (list of Module), x0, seed, and optional sigma (1),
    epsilon (0), torque_limit (None), prior (index into prior_tables or None).
    prior_tables: LOG prior tables (T_i, n), row k used at tick k (the last row held after the end)."""
    N = len(trials)
    mods = [t["modules"] for t in trials]
    n = len(mods[0])
    angles = {tuple(int(a) for a in m.angle_indices) for ms in mods for m in ms}
    if len(angles) != 1:
        raise ValueError(f"all modules must wrap the same angle indices, got {sorted(angles)}")
    angle_indices = angles.pop()
    xi = np.empty((n, 4, N)); c = np.empty((n, 4, N)); B = np.empty((n, 4, N))
    K = np.empty((n, 4, N)); A = np.empty((n, 4, 4, N))
    cache = {}
    for j, ms in enumerate(mods):
        key = id(ms)
        if key not in cache:
            cache[key] = (np.array([m.x for m in ms]), np.array([m.A for m in ms]),
                          np.array([m.B[:, 0] for m in ms]), np.array([m.c for m in ms]),
                          np.array([m.K[0] for m in ms]))
        xi[..., j], A[..., j], B[..., j], c[..., j], K[..., j] = cache[key]
    tabs = [np.asarray(p, dtype=float) for p in prior_tables]
    T = max([len(p) for p in tabs] + [1])
    P = np.zeros((len(tabs) + 1, T, n))  # the last table: zeros = uniform = no prior
    for i, p in enumerate(tabs):
        P[i, :len(p)] = p
        P[i, len(p):] = p[-1]
    pidx = np.array([len(tabs) if t.get("prior") is None else t["prior"] for t in trials], dtype=np.intp)
    tl = np.array([np.inf if t.get("torque_limit") is None else t["torque_limit"] for t in trials])
    x0 = np.array([np.asarray(t["x0"], dtype=float) for t in trials]).T.copy()
    if not np.all(np.isfinite(x0)):
        raise ValueError("x0 must be finite")
    return BatchSpec(xi, A, B, c, K, np.array([t.get("sigma", 1.0) for t in trials], dtype=float),
                     np.array([t.get("epsilon", 0.0) for t in trials], dtype=float), tl, x0,
                     np.array([t["seed"] for t in trials], dtype=np.int64), P, pidx, angle_indices)


# --- the per-tick controller, shared by both engines ------------------------------------------

SUCCESS_ANGLE, SUCCESS_VEL = 0.3, 1.5
TWO_PI = 2.0 * np.pi


def _wrap(d):
    return np.pi - np.mod(np.pi - d, TWO_PI)


class _Core:
    """Everything one tick does, vectorized over trials; state kept in a (F, N) float array S."""

    def __init__(self, spec: BatchSpec, dt: float, ticks: int, x_limit: float = 1e6,
                 record_dominant: bool = False):
        self.spec, self.dt, self.ticks, self.x_limit = spec, dt, ticks, x_limit
        N, n = spec.N, spec.n
        self.N, self.n = N, n
        # Rows of S.
        self.R_XPREV = 0          # 4 rows
        self.R_UPREV = 4
        self.R_UAPP = 5
        self.R_E = 6              # n rows
        o = 6 + n
        self.R_FIRST, self.R_RUN, self.R_PEAK, self.R_FTICK, self.R_REASON, self.R_FAILED = range(o, o + 6)
        self.F = o + 6
        self.decay = np.where(spec.epsilon > 0, np.exp(-dt / np.where(spec.epsilon > 0, spec.epsilon, 1.0)), 0.0)
        self.one_minus_decay = 1.0 - self.decay
        self.use_decay = bool(np.any(spec.epsilon > 0))
        self.inv2s2 = 1.0 / (2.0 * spec.sigma ** 2)
        self.inv_dt = 1.0 / dt
        self.has_limit = bool(np.any(np.isfinite(spec.torque_limit)))
        self.use_prior = bool(np.any(spec.prior_index != len(spec.prior_tables) - 1))
        # Per-trial noise tables (ticks, N): row k is the noise of tick k.
        sq = math.sqrt(dt)
        self.noise = np.empty((ticks + 1, N))
        for j in range(N):
            self.noise[:, j] = sq * np.random.default_rng(int(spec.seed[j])).standard_normal(ticks + 1)
        # Column views of A etc. for the explicit sums.
        self.Acol = [np.ascontiguousarray(spec.A[:, :, j, :]) for j in range(4)]  # (n, 4, N) each
        self.xi01 = spec.xi[:, :2, :]
        self.dominant = np.zeros((ticks + 1, N), dtype=np.int8) if record_dominant else None
        self.T_prior = spec.prior_tables.shape[1]
        self.angles = frozenset(spec.angle_indices)

    def initial(self):
        spec = self.spec
        S = np.zeros((self.F, self.N))
        f0 = _deriv_T(spec.x0, np.zeros(self.N), np.empty((4, self.N)))
        S[0:4] = spec.x0 - self.dt * f0
        S[self.R_FIRST] = -1
        S[self.R_FTICK] = -1
        return S

    def _setup_fast(self):
        """Batch-level structure, used only to skip work whose result is known bitwise: terms whose
        coefficient is exactly 0 in every trial (c + 0*d == c for finite d, and a failed trial's
        values are discarded), and wraps of x_j - v shared by every module/trial with the same v."""
        spec = self.spec
        n = self.n
        nzA = lambda r, j: bool(np.any(spec.A[:, r, j, :] != 0))
        self.A_terms = [[(j, np.ascontiguousarray(spec.A[:, r, j, :])) for j in range(4) if nzA(r, j)]
                        for r in range(4)]
        self.c_rows = [np.ascontiguousarray(spec.c[:, r]) if np.any(spec.c[:, r] != 0) else None
                       for r in range(4)]
        self.B_rows = [np.ascontiguousarray(spec.B[:, r]) if np.any(spec.B[:, r] != 0) else None
                       for r in range(4)]
        self.K_cols = [(j, np.ascontiguousarray(spec.K[:, j])) for j in range(4) if np.any(spec.K[:, j] != 0)]
        # operating-point entries: a shared float per (i, j) when constant over trials, else an array
        self.xi_ij = [[(float(spec.xi[i, j, 0]) if np.all(spec.xi[i, j] == spec.xi[i, j, 0])
                        else np.ascontiguousarray(spec.xi[i, j])) for j in range(4)] for i in range(n)]
        self.prior_T = np.ascontiguousarray(np.transpose(spec.prior_tables, (1, 2, 0)))  # (T, n, tables)

    def _diffs(self, x, cache):
        """d (n, 4, N) = wrap(x - x_i) per module, the angle indices wrapped."""
        n, N = self.n, self.N
        d = np.empty((n, 4, N))
        for i in range(n):
            for j in range(4):
                v = self.xi_ij[i][j]
                if isinstance(v, float):
                    key = (j, v)
                    w = cache.get(key)
                    if w is None:
                        w = x[j] - v
                        if j in self.angles:
                            w = _wrap(w)
                        cache[key] = w
                    d[i, j] = w
                else:
                    w = x[j] - v
                    d[i, j] = _wrap(w) if j in self.angles else w
        return d

    def tick(self, k, x, S_old, S_new):
        """Tick k at continuous state x (4, N). Writes S_new (must not alias S_old). Returns the
        state the plant should carry on from (4, N) (x itself unless some trial just failed)."""
        if not hasattr(self, "A_terms"):
            self._setup_fast()
        n, N = self.n, self.N
        spec = self.spec
        with np.errstate(all="ignore"):
            failed = S_old[self.R_FAILED] != 0
            xp = S_old[0:4]
            bad = ~(np.isfinite(x[0]) & np.isfinite(x[1]) & np.isfinite(x[2]) & np.isfinite(x[3]))
            bad |= (np.abs(x) > self.x_limit).any(axis=0)
            newly = bad & ~failed
            any_failed = bool(failed.any() or newly.any())
            if any_failed:
                frozen = failed | newly
                x = np.where(frozen, xp, x)  # last finite value (x_prev of a failed trial is frozen)
            xdot = (x - xp) * self.inv_dt
            xm = 0.5 * (x + xp)
            u_prev = S_old[self.R_UPREV]
            d = self._diffs(xm, {})
            e = None
            for r in range(4):
                terms = self.A_terms[r]
                p = self.c_rows[r]
                for j, a in terms:
                    p = a * d[:, j] if p is None else p + a * d[:, j]
                if self.B_rows[r] is not None:
                    p = self.B_rows[r] * u_prev if p is None else p + self.B_rows[r] * u_prev
                res = (p - xdot[r]) if p is not None else -xdot[r]
                res = np.broadcast_to(res, (n, N)) if res.ndim == 1 else res
                sq = res * res
                e = sq if e is None else e + sq  # fixed order r = 0..3
            if self.use_decay:
                e = self.decay * S_old[self.R_E:self.R_E + n] + self.one_minus_decay * e
            if self.use_prior:
                row = min(k, self.T_prior - 1)
                lp = self.prior_T[row][:, spec.prior_index]  # (n, N)
                allowed = np.isfinite(lp)
                best_e = np.where(allowed, e, np.inf).min(axis=0)
                z = lp - (e - best_e) * self.inv2s2
                z -= z.max(axis=0)
            else:
                z = -(e - e.min(axis=0)) * self.inv2s2
            w = np.exp(z)
            total = w[0].copy()
            for i in range(1, n):
                total += w[i]
            lam = w / total
            cache = {}
            dk = self._diffs(x, cache)
            ui = None
            for j, kj in self.K_cols:
                t = kj * dk[:, j]
                ui = t if ui is None else ui + t
            lu = lam * ui  # (−K d) summed then negated: −(a+b) == (−a)+(−b) exactly
            u = lu[0].copy()
            for i in range(1, n):
                u += lu[i]
            u = -u
            if self.has_limit:
                lim = spec.torque_limit
                u = np.minimum(np.maximum(u, -lim), lim)
            bad_u = ~np.isfinite(u) & ~failed & ~newly
            S_new[self.R_FIRST:] = S_old[self.R_FIRST:]
            if any_failed or bad_u.any():
                frozen = failed | newly | bad_u
                just = newly | bad_u
                S_new[self.R_FTICK] = np.where(just, k, S_old[self.R_FTICK])
                S_new[self.R_REASON] = np.where(newly, FAIL_STATE, np.where(bad_u, FAIL_TORQUE, S_old[self.R_REASON]))
                S_new[self.R_FAILED] = frozen
                u = np.where(frozen, 0.0, u)
                e = np.where(frozen, S_old[self.R_E:self.R_E + n], e)
                ok = ~frozen
            else:
                frozen = None
                ok = None
            u_app = u + self.noise[k]
            if frozen is not None:
                u_app = np.where(frozen, 0.0, u_app)
            S_new[0:4] = x
            S_new[self.R_UPREV] = u
            S_new[self.R_UAPP] = u_app
            S_new[self.R_E:self.R_E + n] = e
            self._stats(k, x, u, S_old, S_new, ok, cache)
            if self.dominant is not None:
                self.dominant[k] = np.argmax(lam, axis=0) + 1
        return x

    def _stats(self, k, x, u, S_old, S_new, ok, cache={}):
        w0 = cache.get((0, float(np.pi)))
        w0 = _wrap(x[0] - np.pi) if w0 is None else w0
        w1 = cache.get((1, 0.0))
        w1 = _wrap(x[1]) if w1 is None else w1
        ins = (np.abs(w0) < SUCCESS_ANGLE) & (np.abs(w1) < SUCCESS_ANGLE) \
            & (np.abs(x[2]) < SUCCESS_VEL) & (np.abs(x[3]) < SUCCESS_VEL)
        if ok is not None:
            ins &= ok
        first = S_old[self.R_FIRST]
        S_new[self.R_FIRST] = np.where(ins & (first < 0), k, first)
        S_new[self.R_RUN] = np.where(ins, S_old[self.R_RUN] + 1, 0.0)
        au = np.abs(u)
        if ok is not None:
            au = np.where(ok, au, 0.0)
        S_new[self.R_PEAK] = np.maximum(S_old[self.R_PEAK], au)

    def final(self, x, S):
        """Statistics of the final state x_ticks (no update runs there); returns a result dict."""
        k = self.ticks
        S = S.copy()
        with np.errstate(all="ignore"):
            failed = S[self.R_FAILED] != 0
            bad = ~np.all(np.isfinite(x), axis=0) | (np.abs(x) > self.x_limit).any(axis=0)
            newly = bad & ~failed
            S[self.R_FTICK] = np.where(newly, k, S[self.R_FTICK])
            S[self.R_REASON] = np.where(newly, FAIL_STATE, S[self.R_REASON])
            frozen = failed | newly
            S[self.R_FAILED] = frozen
            x = np.where(frozen, S[0:4], x)
            ins = (np.abs(_wrap(x[0] - np.pi)) < SUCCESS_ANGLE) & (np.abs(_wrap(x[1])) < SUCCESS_ANGLE) \
                & (np.abs(x[2]) < SUCCESS_VEL) & (np.abs(x[3]) < SUCCESS_VEL) & ~frozen
            first = S[self.R_FIRST]
            first = np.where(ins & (first < 0), k, first)
            run = np.where(ins, S[self.R_RUN] + 1, 0.0)
        stay = 300
        return dict(
            final_state=x.T.copy(), first_tick=first.astype(int), success=first >= 0,
            time_to_goal=np.where(first >= 0, first * self.dt, np.nan), run_at_end=run.astype(int),
            stays=run >= stay, peak_torque=S[self.R_PEAK].copy(), failed=frozen,
            fail_tick=S[self.R_FTICK].astype(int), fail_reason=S[self.R_REASON].astype(int),
            dominant=None if self.dominant is None else self.dominant[:k].T.copy(),
        )


# --- the Drake system --------------------------------------------------------------------------


class BatchedMosaic(LeafSystem):
    """N MOSAIC trials of the acrobot in one LeafSystem.

    Continuous state: N*4 (layout (4, N) flattened: θ1 of all trials, then θ2, ...), its derivative the
    vectorized AcrobotPlant under each trial's held applied torque (zero for failed trials).
    Discrete state: one group of F*N values (layout (F, N)): x_prev (4), u_prev, u_applied, E (n),
    first inside tick, inside run length, peak |u|, fail tick, fail reason, failed flag.
    One periodic update per tick dt: ``update="unrestricted"`` (default; it also resets a failed
    trial's continuous state to its last finite value) or ``"discrete"`` (a periodic discrete
    update; a failed trial's continuous state is frozen where it went bad, the last finite value is
    kept in x_prev and reported).
    Output port ``statistics``: the discrete state (a state output port: no feedthrough).
    """

    def __init__(self, spec: BatchSpec, *, dt: float = 0.01, duration: float = 30.0,
                 update: str = "unrestricted", record_dominant: bool = False, x_limit: float = 1e6):
        super().__init__()
        self.spec = spec
        self.dt = dt
        self.ticks = int(round(duration / dt))
        self.core = _Core(spec, dt, self.ticks, x_limit=x_limit, record_dominant=record_dominant)
        N = spec.N
        self.N = N
        self.DeclareContinuousState(4 * N)
        self._xd = self.DeclareDiscreteState(self.core.F * N)
        self.DeclareStateOutputPort("statistics", self._xd)
        self._buf = np.empty((4, N))
        self.update_kind = update
        if update == "unrestricted":
            self.DeclarePeriodicUnrestrictedUpdateEvent(dt, 0.0, self._unrestricted)
        elif update == "discrete":
            self.DeclarePeriodicDiscreteUpdateEvent(dt, 0.0, self._discrete)
        else:
            raise ValueError(update)

    def DoCalcTimeDerivatives(self, context, derivatives):
        x = context.get_continuous_state_vector().get_value().reshape(4, self.N)
        S = context.get_discrete_state(self._xd).get_value().reshape(self.core.F, self.N)
        out = derivatives.get_mutable_vector().get_mutable_value().reshape(4, self.N)
        u = S[self.core.R_UAPP]
        failed = S[self.core.R_FAILED]
        if failed.any():
            with np.errstate(all="ignore"):
                _deriv_T(x, u, out)
            out[:, failed != 0] = 0.0
        else:
            _deriv_T(x, u, out)

    def _tick(self, context):
        return int(round(context.get_time() / self.dt))

    def _unrestricted(self, context, state):
        k = self._tick(context)
        x = context.get_continuous_state_vector().get_value().reshape(4, self.N)
        S_old = context.get_discrete_state(self._xd).get_value().reshape(self.core.F, self.N)
        S_new = state.get_mutable_discrete_state(self._xd).get_mutable_value().reshape(self.core.F, self.N)
        x_new = self.core.tick(k, x, S_old, S_new)
        if x_new is not x:
            state.get_mutable_continuous_state().get_mutable_vector().SetFromVector(x_new.ravel())

    def _discrete(self, context, discrete_state):
        k = self._tick(context)
        x = context.get_continuous_state_vector().get_value().reshape(4, self.N)
        S_old = context.get_discrete_state(self._xd).get_value().reshape(self.core.F, self.N)
        S_new = discrete_state.get_mutable_vector(self._xd).get_mutable_value().reshape(self.core.F, self.N)
        self.core.tick(k, x, S_old, S_new)

    def SetInitial(self, context):
        context.SetTime(0.0)
        context.SetContinuousState(self.spec.x0.ravel())
        context.get_mutable_discrete_state(self._xd).SetFromVector(self.core.initial().ravel())

    def results(self, context) -> dict:
        x = context.get_continuous_state_vector().CopyToVector().reshape(4, self.N)
        S = context.get_discrete_state(self._xd).CopyToVector().reshape(self.core.F, self.N)
        if self.update_kind == "discrete":
            failed = S[self.core.R_FAILED] != 0
            x = np.where(failed, S[0:4], x)
        return self.core.final(x, S)


def make_simulator(system: BatchedMosaic) -> Simulator:
    sim = Simulator(system)
    ApplySimulatorConfig(SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=system.dt,
                                         use_error_control=False), sim)
    sim.get_mutable_integrator().set_fixed_step_mode(True)
    return sim


def run_batched(spec: BatchSpec, *, dt: float = 0.01, duration: float = 30.0,
                update: str = "unrestricted", record_dominant: bool = False) -> dict:
    system = BatchedMosaic(spec, dt=dt, duration=duration, update=update, record_dominant=record_dominant)
    sim = make_simulator(system)
    context = sim.get_mutable_context()
    system.SetInitial(context)
    sim.Initialize()
    sim.AdvanceTo(system.ticks * dt)
    return system.results(context)


# --- the numpy baseline ------------------------------------------------------------------------


def numpy_baseline(spec: BatchSpec, *, dt: float = 0.01, duration: float = 30.0,
                   record_dominant: bool = False, step_from_event_times: bool = True) -> dict:
    """The same method as a plain numpy loop: per tick the controller update, then one RK3 step
    with Drake's RungeKutta3Integrator tableau and operation order:
        xa = x0 + (h/2) k0;  xb = (x0 + (-h) k0) + (2h) ka;  x1 = ((x0 + h6 k0) + (4 h6) ka) + h6 kb.
    h = t_{k+1} - t_k with t_k = k*dt (Drake's periodic event times), as Drake's steps are."""
    ticks = int(round(duration / dt))
    core = _Core(spec, dt, ticks, record_dominant=record_dominant)
    N = spec.N
    x = spec.x0.copy()
    S = core.initial()
    S2 = np.empty_like(S)
    k0 = np.empty((4, N)); ka = np.empty((4, N)); kb = np.empty((4, N))
    R_UAPP, R_FAILED = core.R_UAPP, core.R_FAILED
    t = 0.0
    for k in range(ticks):
        x = core.tick(k, x, S, S2)
        S, S2 = S2, S
        u = S[R_UAPP]
        failed = S[R_FAILED]
        anyf = failed.any()
        t1 = (k + 1) * dt if step_from_event_times else t + dt
        h = t1 - t
        with np.errstate(all="ignore" if anyf else "warn"):
            _deriv_T(x, u, k0)
            if anyf:
                k0[:, failed != 0] = 0.0
            xa = x + (h / 2) * k0
            _deriv_T(xa, u, ka)
            if anyf:
                ka[:, failed != 0] = 0.0
            xb = x + (-h) * k0
            xb += (2 * h) * ka
            _deriv_T(xb, u, kb)
            if anyf:
                kb[:, failed != 0] = 0.0
            h6 = h / 6.0
            x1 = x + h6 * k0
            x1 += (4 * h6) * ka
            x1 += h6 * kb
        x = x1
        t = t + h
    return core.final(x, S)


# --- the Fig. 8 workload's pieces (shared with bench_batched.py) -------------------------------

R_VALUES = (0.0001, 0.0002, 0.0005, 0.001, 0.002, 0.005, 0.01)
LEARNER_X0 = (np.pi / 12, 0.0, 0.0, 0.0)
_MODULES: dict = {}
_TEACHER: list = []
_OBSERVATIONS: dict = {}


def modules_at(R: float):
    """The four acrobot modules at torque cost R (cached: make_spec shares arrays by identity)."""
    from mosaic_drake import acrobot_modules

    if R not in _MODULES:
        _MODULES[R] = acrobot_modules(R)
    return _MODULES[R]


def teacher():
    """The Fig. 8 teacher: the per-trial engine's R = 0.001, θ1 = π/6, seed-0 swing-up."""
    from mosaic_drake import SwingUpConfig, SwingUpRunner, Teacher

    if not _TEACHER:
        res = SwingUpRunner(SwingUpConfig(R=0.001, initial_state=[np.pi / 6, 0, 0, 0])).run(seed=0)
        _TEACHER.append((Teacher.from_result(res), res))
    return _TEACHER[0][0]


def observation_at(R: float):
    """The teacher observed with a learner's own modules (torque cost R): ``.log_lam`` is the
    finite log λ_obs (3000, 4) used as that learner's prior table."""
    from mosaic_drake import ObserveConfig, observe

    if R not in _OBSERVATIONS:
        _OBSERVATIONS[R] = observe(teacher(), config=ObserveConfig(R=R), modules=modules_at(R))
    return _OBSERVATIONS[R]


# --- independence checks ----------------------------------------------------------------------

RESULT_KEYS = ["final_state", "first_tick", "run_at_end", "peak_torque", "fail_tick", "fail_reason", "dominant"]


def check(n_trials: int = 700, seed: int = 7) -> None:
    """A trial alone vs inside a batch of n_trials mixed trials (per-trial R, σ, ε, torque limit, x0,
    seed, log prior tables): bitwise equal statistics and final state; failing trials isolate;
    numpy == Drake bitwise; the derivative agrees with the library's. Raises AssertionError."""
    rng = np.random.default_rng(1)
    X = rng.uniform(-1, 1, (2000, 4)) * [10, 10, 30, 30]
    U = rng.normal(0, 300, 2000)
    F = prototype_derivative(X, U)
    ref = acrobot_derivative(X, U[:, None])
    worst = float(np.max(np.abs(F - ref) / np.maximum(1.0, np.abs(ref).max(axis=1, keepdims=True))))
    print(f"derivative vs mosaic_drake acrobot_derivative, 2000 random states: max rel err {worst:.3g}")
    assert worst <= 1e-12

    lp = observation_at(0.001).log_lam
    assert np.all(np.isfinite(lp)), "log prior has non-finite entries"
    rng = np.random.default_rng(seed)
    lp_short = lp[:150]                                       # a second, shorter table (held after its end)
    nan_prior = lp[:10].copy(); nan_prior[5:, :] = np.nan     # NaN-producing prior from tick 5 on
    tables = [lp, lp_short, nan_prior]
    trials = []
    for j in range(n_trials):
        trials.append(dict(modules=modules_at(R_VALUES[j % 7]),
                           x0=[rng.uniform(-0.5, 0.5) + np.pi / 12, rng.uniform(-.2, .2), 0, 0],
                           seed=int(rng.integers(1 << 31)), sigma=float(rng.choice([0.5, 1, 2])),
                           epsilon=float(rng.choice([0, 0.01, 0.02])),
                           torque_limit=[None, 50.0, 200.0][j % 3], prior=[None, 0, 1][j % 4 % 3]))
    BIG, NANP = 123 % n_trials, 456 % n_trials
    trials[BIG]["x0"] = [0.1, 0.0, 1e5, -1e5]     # blows up within a few ticks
    trials[NANP]["prior"] = 2                      # NaN-producing prior

    def same(a, b, i, j):
        return all(np.array_equal(a[k][i], b[k][j]) for k in RESULT_KEYS)

    for update in ("unrestricted", "discrete"):
        t = time.perf_counter()
        full = run_batched(make_spec(trials, tables), update=update, record_dominant=True)
        print(update, f"batch of {n_trials}:", round(time.perf_counter() - t, 2), "s; failed trials:",
              np.flatnonzero(full["failed"]).tolist(), "ticks", full["fail_tick"][full["failed"]].tolist(),
              "reasons", full["fail_reason"][full["failed"]].tolist())
        assert full["fail_reason"][BIG] == FAIL_STATE and full["fail_reason"][NANP] == FAIL_TORQUE
        assert full["fail_tick"][NANP] == 5
        for j in sorted({0, 5, 77 % n_trials, BIG, NANP, n_trials - 1}):
            alone = run_batched(make_spec([trials[j]], tables), update=update, record_dominant=True)
            assert same(full, alone, j, 0), (update, j)
        perm = rng.permutation(n_trials)[:max(1, n_trials * 333 // 700)]
        sub = run_batched(make_spec([trials[p] for p in perm], tables), update=update, record_dominant=True)
        assert all(same(full, sub, p, q) for q, p in enumerate(perm)), update
        keep = [j for j in range(n_trials) if j not in (BIG, NANP)]
        clean = run_batched(make_spec([trials[j] for j in keep], tables), update=update, record_dominant=True)
        assert all(same(full, clean, p, q) for q, p in enumerate(keep)), update
        print(update, f"alone / {len(perm)}-subset / without-failures: bitwise equal; final state of failed",
              full["final_state"][BIG], full["final_state"][NANP])
    nb = numpy_baseline(make_spec(trials, tables), record_dominant=True)
    eq = all(same(full, nb, j, j) for j in range(n_trials))
    print(f"numpy baseline == BatchedMosaic bitwise on all {n_trials}:", eq)
    assert eq
    print("OK")


if __name__ == "__main__":
    if "--check" in sys.argv[1:]:
        check()
    else:
        print(__doc__)

"""The batched engine's tick compiled by numba (the optional ``fast`` extra): the compiled path of
:class:`~mosaic_drake.systems.batched.BatchedMosaic` (``kernel="compiled"``, or ``"auto"``).

:mod:`mosaic_drake.core.tick`'s equations are not restated here: its array functions are compiled from
their own code objects (:func:`compile_source`), each with a namespace in which the functions it calls
are their compiled forms, except six array primitives, which are loops here that give the same bits:
``_min0`` and ``_max0`` (a reduction over axis 0, which numba lacks), ``_ordered_sum``, ``_add_product``
and ``_min_allowed`` (which numba would run with temporary arrays), and ``_exp`` (which skips the calls
whose result is exact without them). The plant's ẋ is its file's elementwise
equations (e.g. :func:`~mosaic_drake.plants.acrobot.acrobot_accelerations`, which its numpy derivative
calls too), run trial by trial by the loop the plant file declares beside its numpy derivative
(``derivative.compiled``). What this module writes out again, as loops, is what
:class:`~mosaic_drake.systems.batched._Tick` computes besides core.tick: the wrapped differences, the
modules' residuals r_i = c_i + A_i·d_i + B_i·u − ẋ and torques u_i = −K_i·d_i (the same terms in the
same order, skipping those that are 0.0 in every trial as the numpy path does), the frozen trials and
the statistics' rows.

**Steps inside the kernel.** Where the caller's ``Simulator`` takes one fixed step of a scheme in
:data:`SCHEMES` per tick, the kernel takes that step itself (:func:`_step_kernel`, one variant per
plant, :func:`plant_step`): the trials' states are discrete state, and a tick is one call into compiled
code where Drake's integrator would call back three times per tick (one per stage) and do its own vector
work. Otherwise Drake's integrator steps continuous state, calling the compiled derivative.

Within the compiled path a trial's numbers depend only on its own parameters and seed: every loop runs
over one trial's numbers in a fixed order and numba contracts no multiply-add (no ``fastmath``), so a
trial is bitwise the same alone and anywhere in any batch. Between the paths the numbers agree to
floating-point tolerance: numpy's and the C library's sin, cos and exp may round differently. The
kernel's Runge–Kutta step is Drake's own to the bit (its step h = (k + 1)·dt − k·dt between the event
times, its sums in Drake's order), so where the math libraries agree the paths agree bit for bit.

Compiled code is cached next to the sources (``cache=True``), so only the first run after an edit
compiles. numba checks a cached function against its own source file only: after editing this module's
primitives, delete the ``*.nbi``/``*.nbc`` files of ``mosaic_drake/core/__pycache__`` too.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import types
from collections import namedtuple

import numpy as np

from ..core import tick as _tick_module
from ..core.modules import HYSTERESIS

#: BatchedMosaic's ``kernel`` choices: "auto" (compiled where it can run, else numpy), or one forced.
KERNELS = ("auto", "compiled", "numpy")
#: The environment variable that gives ``kernel`` when a caller passes none (e.g. a sweep's batches).
KERNEL_VARIABLE = "MOSAIC_DRAKE_KERNEL"
#: The fixed-step schemes the compiled path can take its steps with itself, one step per tick
#: (:func:`_step_kernel`), and their numbers there: Drake's ``RungeKutta3Integrator``'s and
#: ``RungeKutta5Integrator``'s stages, in their order of operations (:func:`_tableau`).
SCHEMES = {"runge_kutta3": 1, "runge_kutta5": 2}
_TWO_PI = 2.0 * np.pi
_BAND = np.pi + HYSTERESIS  # how far a "hysteresis" branch follows its signal


_NUMBA = []  # numba, or None where it does not import; imported on first use, never by the numpy path


def _numba():
    if not _NUMBA:
        try:  # the optional extra: without it the numpy path runs
            import numba
        except ImportError:  # pragma: no cover - exercised where numba is missing
            numba = None
        _NUMBA.append(numba)
    return _NUMBA[0]


def available() -> bool:
    """Whether numba imports here (the ``fast`` extra), so that ``kernel="auto"`` compiles."""
    return _numba() is not None


def compile_source(function, namespace: dict, variant: str = ""):
    """``function``'s own code compiled by numba, with its globals looked up in ``namespace`` (where the
    functions it calls are compiled ones). ``variant`` names one namespace of several for the same code
    (numba's disk cache tells compiled functions apart by name, not by the functions they call)."""
    rebound = types.FunctionType(function.__code__, namespace, function.__name__, function.__defaults__,
                                 function.__closure__)
    if variant:
        rebound.__qualname__ = f"{function.__qualname__}__{variant}"
    return _numba().njit(cache=True, error_model="numpy")(rebound)


def _extreme0_loop(a, larger):
    """a.max(axis=0) (``larger``) or a.min(axis=0) of an (n, N) array as numpy's sequential np.maximum or
    np.minimum gives it: a NaN propagates, and of two equal entries (0.0 and −0.0) the later one is kept."""
    n, N = a.shape
    m = np.empty(N)
    for t in range(N):
        v = a[0, t]
        for i in range(1, n):
            w = a[i, t]
            if not ((v > w if larger else v < w) or np.isnan(v)):
                v = w
        m[t] = v
    return m


def _min0_loop(a):
    return _extreme0_loop(a, False)


def _max0_loop(a):
    return _extreme0_loop(a, True)


def _ordered_sum_loop(terms):
    """terms[0] + terms[1] + … over axis 0, left to right, trial by trial (an (n, N) array; others as
    core.tick's)."""
    if terms.ndim == 2:
        n, N = terms.shape
        total = np.empty(N)
        for t in range(N):
            v = terms[0, t]
            for i in range(1, n):
                v += terms[i, t]
            total[t] = v
        return total
    total = terms[0].copy()
    for i in range(1, terms.shape[0]):
        total += terms[i]
    return total


def _exp_loop(z):
    """exp(z) of an (n, N) array, as core.tick's: 1 for ±0 and 0 for z ≤ −750 without calling exp (the
    values exp gives there), exp(z) else (a NaN stays NaN)."""
    n, N = z.shape
    out = np.empty((n, N))
    for i in range(n):
        for t in range(N):
            v = z[i, t]
            if v == 0.0:
                out[i, t] = 1.0
            elif v <= -750.0:
                out[i, t] = 0.0
            else:
                out[i, t] = np.exp(v)
    return out


def _min_allowed_loop(E, log_prior):
    """core.tick's _min_allowed without temporaries: the smallest E_i over the modules whose log λ̂ is
    finite, +inf for none, NaN when one of theirs is NaN (np.minimum's sequential rule, as _extreme0_loop)."""
    n, N = E.shape
    m = np.empty(N)
    for t in range(N):
        v = np.inf
        for i in range(n):
            if np.isfinite(log_prior[i, t]):
                w = E[i, t]
                if not (v < w or np.isnan(v)):
                    v = w
        m[t] = v
    return m


def _add_product_loop(total, a, b):
    """total += a·b in place, as core.tick's, without the temporary."""
    n, N = total.shape
    for i in range(n):
        for t in range(N):
            total[i, t] += a[i, t] * (b[t] if b.ndim == 1 else b[i, t])


_TICK = None


def tick_functions() -> dict:
    """The compiled :mod:`mosaic_drake.core.tick` functions (compiled lazily, on first call)."""
    global _TICK
    if _TICK is None:
        namespace = dict(vars(_tick_module))
        namespace["_extreme0_loop"] = compile_source(_extreme0_loop, namespace)
        namespace["_min0"] = compile_source(_min0_loop, namespace)
        namespace["_max0"] = compile_source(_max0_loop, namespace)
        namespace["_add_product"] = compile_source(_add_product_loop, namespace)
        namespace["_exp"] = compile_source(_exp_loop, namespace)
        namespace["_min_allowed"] = compile_source(_min_allowed_loop, namespace)
        namespace["_ordered_sum"] = compile_source(_ordered_sum_loop, namespace)
        for name in ("_per_input", "residuals", "module_torques", "squared_errors", "brief_average",
                     "logits", "softmax", "mixed_torque", "clip_torque"):
            namespace[name] = compile_source(getattr(_tick_module, name), namespace)
        _TICK = namespace
    return _TICK


_RATES = {}


def plant_rates(plant):
    """(rates, parameters): the plant's compiled ``rates(X, U, parameters, out)`` and the numbers it
    takes, or None when its derivative declares none (``derivative.compiled``). Compiled once per
    process (and cached on disk)."""
    declared = getattr(plant.derivative, "compiled", None)
    if declared is None:
        return None
    key = id(plant.derivative)
    if key not in _RATES:
        loop, equations, parameters = declared
        namespace = dict(loop.__globals__)
        for name, fn in equations.items():
            namespace[name] = compile_source(fn, dict(fn.__globals__))
        _RATES[key] = (plant.derivative, compile_source(loop, namespace), _numbers(parameters))
    return _RATES[key][1:]


def _numbers(parameters):
    """A plant's parameters (a dataclass) as a named tuple of floats, which numba types (0.0: none).
    The tuple's class lives in this module, so that numba's cache can name it."""
    p = None if parameters is None else parameters()
    if p is None:
        return 0.0
    fields = dataclasses.asdict(p)
    name = type(p).__name__ + "Numbers"
    if name not in globals():
        cls = namedtuple(name, list(fields))
        cls.__module__ = __name__
        globals()[name] = cls
    return globals()[name](*(float(v) for v in fields.values()))


# --- The engine's bookkeeping (what _Tick.tick does besides core.tick's equations) ----------------


def _freeze(x, S, FCODE, state_limit):
    """(the state to tick from, newly failed, frozen): a trial non-finite or beyond the limit now is
    newly failed; a failed one keeps its last finite state (rows 0..nx−1 of S)."""
    nx, N = x.shape
    xk = x.copy()
    newly = np.zeros(N, dtype=np.bool_)
    frozen = np.zeros(N, dtype=np.bool_)
    for t in range(N):
        failed = S[FCODE, t] != 0
        bad = False
        for j in range(nx):
            v = x[j, t]
            if not np.isfinite(v) or abs(v) > state_limit:
                bad = True
        newly[t] = bad and not failed
        frozen[t] = failed or newly[t]
        if frozen[t]:
            for j in range(nx):
                xk[j, t] = S[j, t]
    return xk, newly, frozen


def _mod_two_pi(a):
    """numpy's mod(a, 2π), to the same bits: C's fmod (exact), plus 2π when negative, +0.0 for a zero.

    The fmod of |a| < 64·2π is taken by subtracting 32·2π, 16·2π, …, 2π where they fit: each
    subtraction is exact (Sterbenz: b ∈ [k·2π, 2k·2π)), so the remainder is fmod's. A call to fmod
    instead costs every wrap, even those that never reach this branch (the compiler evaluates it
    ahead of the branch)."""
    b = abs(a)
    if b >= 64.0 * _TWO_PI:
        m = np.fmod(a, _TWO_PI)
    else:
        k = 32.0
        while k >= 1.0:
            if b >= k * _TWO_PI:
                b -= k * _TWO_PI
            k *= 0.5
        m = b if a >= 0.0 else -b
    if m == 0.0:
        return 0.0
    return m + _TWO_PI if m < 0.0 else m


def _wrap(w):
    """w wrapped into (−π, π] as :func:`batched._wrap`, π − mod(π − w, 2π), to the same bits; a number in
    [−2π, 2π) is shifted at most once, the rest through :func:`_mod_two_pi`."""
    a = np.pi - w
    if 0.0 <= a < _TWO_PI:
        r = a
    elif -_TWO_PI <= a < 0.0:
        r = a + _TWO_PI
    else:
        r = _mod_two_pi(a)
    return np.pi - r


def shared_wraps(xi: np.ndarray) -> np.ndarray:
    """(n, nx) ints: for module i and component j the first module q < i whose x_qj equals x_ij in every
    trial of the batch (xi: (n, nx, N)), −1 for none: :func:`_differences` reuses that module's wrap (the
    same numbers give the same bits, so sharing changes no number)."""
    n, nx = xi.shape[:2]
    shared = np.full((n, nx), -1, dtype=np.intp)
    for i in range(n):
        for j in range(nx):
            shared[i, j] = next((q for q in range(i) if np.array_equal(xi[q, j], xi[i, j])), -1)
    return shared


def _differences(m, xi, angle, shared, bound, S, branches, BRANCH, signal, position):
    """wrap(m − x_i) per module (n, nx, N), the angle rows wrapped (:func:`_wrap`) and held within
    ±bound (inf: not held; a NaN stays NaN, as ``core.modules.saturate``); a module whose x_ij another
    shares in every trial (:func:`shared_wraps`) reuses that one's wrap. With BRANCH ≥ 0 (the
    ``"hysteresis"`` wrap), the angle rows are m_j − x_ij − 2π·branch instead, the branch as
    ``core.modules.hysteresis_branch`` moves it from the signal's row of S, written into ``branches``
    (the rows of :meth:`batched._Tick._branch_setup`; ``position``: each angle's a, −1 else)."""
    n, nx, N = xi.shape
    angles = 0
    for j in range(nx):
        if position[j] >= 0:
            angles += 1
    d = np.empty((n, nx, N))
    for j in range(nx):
        for i in range(n):
            q = shared[i, j]
            if q >= 0:
                d[i, j] = d[q, j]
                if BRANCH >= 0 and position[j] >= 0:
                    branches[(signal * n + i) * angles + position[j]] = branches[(signal * n + q) * angles + position[j]]
            elif angle[j] and BRANCH >= 0:
                row = (signal * n + i) * angles + position[j]
                for t in range(N):
                    w = m[j, t] - xi[i, j, t]
                    turns = S[BRANCH + row, t]
                    if not abs(w - _TWO_PI * turns) <= _BAND:
                        turns = np.floor((w - _wrap(w)) / _TWO_PI + 0.5)
                    branches[row, t] = turns
                    d[i, j, t] = w - _TWO_PI * turns
            elif angle[j]:
                for t in range(N):
                    w = _wrap(m[j, t] - xi[i, j, t])
                    if w > bound:
                        w = bound
                    elif w < -bound:
                        w = -bound
                    d[i, j, t] = w
            else:
                for t in range(N):
                    d[i, j, t] = m[j, t] - xi[i, j, t]
    return d


def _inside(x, frozen, goal, angle, counted, velocity, angle_limit, velocity_limit):
    """SuccessRegion.inside per trial: every counted position's wrapped distance to the goal below the
    angle limit and every velocity below the velocity limit; a frozen trial is never inside."""
    nx, N = x.shape
    out = np.empty(N, dtype=np.bool_)
    for t in range(N):
        out[t] = not frozen[t]
    for j in range(nx):  # row by row: each row of x is contiguous over the trials
        if not (counted[j] or velocity[j]):
            continue
        limit = angle_limit if counted[j] else np.inf
        for t in range(N):
            w = x[j, t] - goal[j]
            if angle[j]:
                w = _wrap(w)
            if not abs(w) < limit or (velocity[j] and not abs(w) < velocity_limit):
                out[t] = False
    return out


def _tick_kernel(k, xk, newly, frozen, S, S_new, xdot_exact, dt, exact, model, layout, settings, prior,
                 noise, region, dominant, states):
    """Tick k as :meth:`batched._Tick.tick`, from the state :func:`_freeze` gave; writes S_new."""
    xi, arrays, angle, shared, bound, position = model
    UPREV, UAPP, E, FIRST, RUN, PEAK, FTICK, FCODE, EXCURSION, BRANCH, branch_rows = layout
    decay, use_decay, inv2s2, limit, has_limit, x0, angle_rows, error_weight, normalized = settings
    table, prior_index, use_prior = prior
    goal, region_angle, counted, velocity, angle_limit, velocity_limit = region
    n, nx, N = xi.shape
    x_prev = S[:nx]
    u_prev = S[UPREV]
    branches = S[max(BRANCH, 0):max(BRANCH, 0) + branch_rows].copy()  # this tick's, once computed
    if exact:
        xdot = xdot_exact
        d = _differences(xk, xi, angle, shared, bound, S, branches, BRANCH, 1, position)
    else:
        xdot = (xk - x_prev) / dt
        d = _differences(0.5 * (xk + x_prev), xi, angle, shared, bound, S, branches, BRANCH, 0, position)
    e = squared_errors(residuals(d, xdot, u_prev, arrays), error_weight, normalized)
    if use_decay:
        e = brief_average(S[E:E + n], e, decay)
    if use_prior:
        row = min(k, table.shape[0] - 1)
        log_prior = np.empty((n, N))
        for i in range(n):
            for t in range(N):
                log_prior[i, t] = table[row, i, prior_index[t]]
        lam = softmax(logits(e, inv2s2, log_prior))
    else:
        lam = softmax(logits(e, inv2s2))
    dk = d if exact else _differences(xk, xi, angle, shared, bound, S, branches, BRANCH, 1, position)
    u = mixed_torque(lam, module_torques(dk, arrays))
    bad_u = np.zeros(N, dtype=np.bool_)
    for t in range(N):  # before the clip, which would make an infinite torque ±limit
        bad_u[t] = not np.isfinite(u[t]) and not frozen[t]
    if has_limit:
        u = clip_torque(u, limit)
    S_new[FIRST:] = S[FIRST:]
    if branch_rows:
        S_new[BRANCH:BRANCH + branch_rows] = branches
    for t in range(N):
        if frozen[t] or bad_u[t]:
            if newly[t] or bad_u[t]:
                S_new[FTICK, t] = k
            S_new[FCODE, t] = 1.0 if newly[t] else (2.0 if bad_u[t] else S[FCODE, t])
            frozen[t] = True
            u[t] = 0.0
            for i in range(n):
                e[i, t] = S[E + i, t]
    inside = _inside(xk, frozen, goal, region_angle, counted, velocity, angle_limit, velocity_limit)
    S_new[:nx] = xk  # row by row: each row of S is contiguous over the trials
    S_new[UPREV] = u
    S_new[E:E + n] = e
    for t in range(N):
        S_new[UAPP, t] = 0.0 if frozen[t] else u[t] + noise[k, t]
        first = S[FIRST, t]
        S_new[FIRST, t] = k if inside[t] and first < 0 else first
        S_new[RUN, t] = S[RUN, t] + 1.0 if inside[t] else 0.0
        S_new[PEAK, t] = max(S[PEAK, t], 0.0 if frozen[t] else abs(u[t]))
    for a in range(angle_rows.shape[0]):
        j, row = angle_rows[a], EXCURSION + a
        for t in range(N):
            S_new[row, t] = max(S[row, t], 0.0 if frozen[t] else abs(xk[j, t] - x0[j, t]))
    if dominant.shape[0]:
        for t in range(N):
            best = 0
            for i in range(1, n):  # argmax, ties to the lowest module
                if lam[i, t] > lam[best, t]:
                    best = i
            dominant[k, t] = best + 1
    if states.shape[0]:
        states[k] = xk


def _zero_frozen(out, S, FCODE):
    """ẋ = 0 for the failed trials (their state is frozen)."""
    for t in range(out.shape[1]):
        if S[FCODE, t] != 0:
            for j in range(out.shape[0]):
                out[j, t] = 0.0


def _tableau(h):
    """Drake's fixed-step ``RungeKutta5Integrator`` (Dormand–Prince) for the step h, as its source computes
    its products with h: (the stages' terms' coefficients a_ij·h, the stage each term takes, where each
    stage's terms start, the final sum's b_i·h and their stages). Stage 0 is ẋ at x_0; stage s evaluates
    ẋ at x_0 + Σ a_ij·h·k_j, added term by term."""
    # b2 = 0 is left out, as Drake does; so is the 7th derivative it evaluates, which feeds only the error
    # estimate (a fixed step does not use it)
    a = np.array([1.0 / 5,
                  3.0 / 40, 9.0 / 40,
                  44.0 / 45, -56.0 / 15, 32.0 / 9,
                  19372.0 / 6561, -25360.0 / 2187, 64448.0 / 6561, -212.0 / 729,
                  9017.0 / 3168, -355.0 / 33, 46732.0 / 5247, 49.0 / 176, -5103.0 / 18656]) * h
    index = np.array([0, 0, 1, 0, 1, 2, 0, 1, 2, 3, 0, 1, 2, 3, 4])
    b = np.array([35.0 / 384, 500.0 / 1113, 125.0 / 192, -2187.0 / 6784, 11.0 / 84]) * h
    return a, index, np.array([0, 0, 1, 3, 6, 10, 15]), b, np.array([0, 2, 3, 4, 5])


def _runge_kutta3(xk, u, S_new, FCODE, parameters, h, x_next):
    """One step of Drake's fixed-step ``RungeKutta3Integrator``: k1 at x_0, ka at x_0 + h/2·k1, kb at
    x_0 − h·k1 + 2h·ka, and x_1 = x_0 + h/6·k1 + 4h/6·ka + h/6·kb with h6 = h/6, each sum added term by
    term in that order."""
    nx, N = xk.shape
    h6 = h / 6.0
    k1, ka, kb, xs = np.empty((nx, N)), np.empty((nx, N)), np.empty((nx, N)), np.empty((nx, N))
    rates(xk, u, parameters, k1)
    _zero_frozen(k1, S_new, FCODE)
    for j in range(nx):
        for t in range(N):
            xs[j, t] = xk[j, t] + (h / 2) * k1[j, t]
    rates(xs, u, parameters, ka)
    _zero_frozen(ka, S_new, FCODE)
    for j in range(nx):
        for t in range(N):
            xs[j, t] = (xk[j, t] + (-h) * k1[j, t]) + (2 * h) * ka[j, t]
    rates(xs, u, parameters, kb)
    _zero_frozen(kb, S_new, FCODE)
    for j in range(nx):
        for t in range(N):
            x_next[j, t] = ((xk[j, t] + h6 * k1[j, t]) + (4 * h6) * ka[j, t]) + h6 * kb[j, t]


def _step_kernel(k, x, S, S_new, x_next, dt, exact, model, layout, settings, prior, noise, region, dominant,
                 states, state_limit, parameters, kicks, velocity, scheme):
    """Tick k, then one step of the trials' states over the tick under the torque the tick applied, as
    Drake's fixed-step integrator ``scheme`` (1: :func:`_runge_kutta3`, 2: RK5 by :func:`_tableau`) takes
    it between the event times k·dt and (k + 1)·dt: h = (k + 1)·dt − k·dt (dt only to rounding), each
    stage's state x_0 + Σ c·k added term by term in Drake's order, ẋ = 0 for the trials that have failed. ``rates`` is the plant's compiled
    derivative (one compiled variant per plant). With velocity noise (``kicks`` (ticks + 1, nv, N), nv > 0)
    the step starts from x_k plus tick k's increments of the velocities (rows ``velocity`` on), after
    the tick measured x_k, as :meth:`batched._Tick.tick`. Writes S_new and x_next; returns whether a
    trial failed at this tick."""
    FCODE, UAPP = layout[7], layout[1]
    xk, newly, frozen = _freeze(x, S, FCODE, state_limit)
    nx, N = xk.shape
    xdot = np.empty((nx, N))
    if exact:
        rates(xk, S[UAPP], parameters, xdot)
    _tick_kernel(k, xk, newly, frozen, S, S_new, xdot, dt, exact, model, layout, settings, prior, noise, region,
                 dominant, states)
    for a in range(kicks.shape[1]):
        for t in range(N):
            if S_new[FCODE, t] == 0:
                xk[velocity + a, t] += kicks[k, a, t]
    u = S_new[UAPP]
    h = (k + 1) * dt - k * dt  # the step Drake's Simulator takes between the ticks' event times k·dt
    if scheme == 1:
        _runge_kutta3(xk, u, S_new, FCODE, parameters, h, x_next)
        return newly.any()
    a, a_stage, start, b, b_stage = _tableau(h)
    stages = start.shape[0] - 1
    slopes, xs = np.empty((stages, nx, N)), np.empty((nx, N))
    for s in range(stages):
        state = xk
        if s > 0:
            xs[:] = xk
            for m in range(start[s], start[s + 1]):  # term by term, each over every number at once
                c, slope = a[m], slopes[a_stage[m]]
                for j in range(nx):
                    for t in range(N):
                        xs[j, t] = xs[j, t] + c * slope[j, t]
            state = xs
        rates(state, u, parameters, slopes[s])
        _zero_frozen(slopes[s], S_new, FCODE)
    x_next[:] = xk
    for m in range(b.shape[0]):
        c, slope = b[m], slopes[b_stage[m]]
        for j in range(nx):
            for t in range(N):
                x_next[j, t] = x_next[j, t] + c * slope[j, t]
    return newly.any()


_KERNELS = None


def kernels() -> dict:
    """The compiled engine functions (compiled lazily, on first call)."""
    global _KERNELS
    if _KERNELS is None:
        namespace = dict(globals())
        namespace.update({name: tick_functions()[name] for name in (
            "residuals", "module_torques", "squared_errors", "brief_average", "logits", "softmax", "mixed_torque",
            "clip_torque")})
        for name in ("_mod_two_pi", "_wrap", "_freeze", "_differences", "_inside", "_zero_frozen", "_tableau"):
            namespace[name] = compile_source(globals()[name], namespace)
        namespace["_tick_kernel"] = compile_source(_tick_kernel, namespace)
        _KERNELS = namespace
    return _KERNELS


_STEPS = {}


def plant_step(plant):
    """The compiled :func:`_step_kernel` of this plant (its ``rates`` the plant's compiled derivative),
    or None when the plant declares no compiled derivative. Its variant's name carries a digest of the
    plant's equations' source, so that an edited plant file is compiled afresh, not read from the cache."""
    compiled = plant_rates(plant)
    if compiled is None:
        return None
    key = id(plant.derivative)
    if key not in _STEPS:
        loop, equations, _ = plant.derivative.compiled
        source = "".join(inspect.getsource(f) for f in (loop, *equations.values()))
        digest = hashlib.sha256(source.encode()).hexdigest()[:12]
        namespace = dict(kernels())
        namespace["rates"] = compiled[0]
        variant = f"{loop.__name__}_{digest}"
        namespace["_runge_kutta3"] = compile_source(_runge_kutta3, namespace, variant=variant)
        _STEPS[key] = compile_source(_step_kernel, namespace, variant=variant)
    return _STEPS[key]

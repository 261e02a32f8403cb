"""One MOSAIC tick: the equations every engine runs, written once.

Two forms of the same equations live here. :func:`scalar_tick` is the responsibility mixer's tick for
one trial in plain Python floats, specialized to the sizes (n modules, nx states, nu inputs): its body
is straight-line code, one statement per quantity, generated once at construction (as ``dataclasses``
and ``namedtuple`` generate theirs), so a tick does no loop, slice or temporary list. The array
functions below it are the same equations for N trials at once, in numpy, modules (or positions) on
axis 0 and the trials on the last axis, as the batched engine lays them out; the responsibility
reference (:mod:`mosaic_drake.core.responsibility`) calls them with N = 1, and the batched engine's
compiled path (:mod:`mosaic_drake.systems.compiled`) compiles these same functions with numba.

The equations, in the order a tick computes them:

* the forward models' residuals r_i = ẋ̂_i − ẋ = c_i + A_i·d_i + B_i·u − ẋ, d_i the wrapped difference
  from module i's operating point (:func:`residuals`, on the modules' numbers laid out by
  :func:`module_arrays`), and the controllers' torques u_i = −K_i·d_i (Eq. 13, :func:`module_torques`):
  the batched engine's; a single run's modules are Drake's own affine systems;
* e_i = Σ_j r_ij² (Eq. 2), summed over j left to right, on the scale :data:`ERROR_SCALES` names
  (:func:`squared_errors`);
* E_i = a·E_i + (1 − a)·e_i with a = exp(−dt/ε) (Eq. 7 exactly discretized; a = 0: E = e, and the
  callers skip the step; :func:`brief_average`, a per trial by :func:`brief_average_decays`);
* without a prior, z_i = (min_j E_j − E_i)·c with c = 1/2σ²; with log λ̂,
  z_i = log λ̂_i − (E_i − min_{j allowed} E_j)·c, then shifted by max_j z_j (Eq. 4 in the log domain;
  log λ̂_j = −inf excludes module j; :func:`logits`);
* λ_i = exp(z_i) / Σ_j exp(z_j), the sum taken over the modules left to right (:func:`softmax`; log λ
  by :func:`log_softmax`);
* u_k = Σ_i λ_i·u_ik (Eq. 18), summed left to right, clipped to ±limit when there is a limit
  (:func:`mixed_torque`).

The array functions add over modules, positions and components in Python loops in a fixed order, never
with ``np.sum`` (which adds 8 or more terms pairwise, in an order that depends on the layout); minima and
maxima are exact in any order. So a trial's numbers do not depend on N or on its place among the trials,
and they are the scalar tick's numbers bit for bit (the same operations in the same order, wherever
numpy's exp is the C library's, which ``math.exp`` is; numpy's AVX-512 exp may round differently). They set no floating-point error state: an overflow
in z is a weight of exactly 0, and callers silence the warning as they see fit.

The symbolic prior's belief over positions (the four steps of :mod:`mosaic_drake.core.symbolic`) steps
by :func:`symbolic_predict` (step 1), :func:`symbolic_log_prior` (step 2, before E_k) and
:func:`symbolic_update` (step 3, the update with E_k, then step 4, :func:`symbolic_fallback`), on the
per-position tables of :class:`SymbolicTables`, positions on axis 0: the batched engine runs all four,
:class:`~mosaic_drake.core.symbolic.SymbolicBelief` step 1 (see there why not the others).
:func:`tick_source` shows the generated code of the scalar tick.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple, Optional

import numpy as np

from .errors import InvalidParameterError, check_int


#: How the prediction errors are scaled, which the paper leaves open: ``"derivative"``, e on ẋ, as
#: Eqs. 2 and 7 write it; ``"delta_x"``, e on the increment dt·ẋ a discrete-time model predicts (dt²·e);
#: ``"normalized"``, each state component's r_ij² relative to the modules' mean of it that tick, so e
#: has no unit (:func:`squared_errors`).
ERROR_SCALES = ("derivative", "delta_x", "normalized")


def check_error_scale(name) -> str:
    """``name``, after checking it is one of :data:`ERROR_SCALES`."""
    if not isinstance(name, str) or name not in ERROR_SCALES:
        raise InvalidParameterError("error_scale", f"error_scale must be one of {', '.join(ERROR_SCALES)}, "
                                                   f"got {name!r}.")
    return name


def error_scale(name: str, dt: float) -> tuple[float, bool]:
    """(weight, normalized), :func:`squared_errors`' arguments, for an :data:`ERROR_SCALES` name at tick dt."""
    check_error_scale(name)
    return (float(dt) * float(dt) if name == "delta_x" else 1.0), name == "normalized"


def _sum(terms) -> str:
    return " + ".join(terms)


def _extreme(name: str, terms: list) -> str:
    return f"{name}({', '.join(terms)})" if len(terms) > 1 else terms[0]


def tick_source(num_modules: int, num_states: int, num_inputs: int = 1, *, with_prior: bool = False,
                weight: float = 1.0, normalized: bool = False) -> str:
    """The Python source of :func:`scalar_tick`'s function for these sizes.

    The function is ``tick(v, E, a, c, limit[, p])``: ``v`` the modules' [r_i; u_i] stacked (a list of
    n·(nx + nu) floats), ``E`` the previous averaged errors (read only when a != 0), ``a`` Eq. 7's decay,
    ``c`` = 1/2σ², ``limit`` the torque limit (inf: none), ``p`` the checked log λ̂. It returns
    ``(u, lam, E, finite)``; when ``finite`` is False, ``u`` is unclipped, for the error message.
    ``weight`` and ``normalized``: the errors' scale, as :func:`squared_errors`'.
    """
    n = check_int("num_modules", num_modules, minimum=1)
    nx = check_int("num_states", num_states, minimum=1)
    nu = check_int("num_inputs", num_inputs, minimum=1)
    w = nx + nu
    e = [f"e{i}" for i in range(n)]
    weight = float(weight)
    if not (math.isfinite(weight) and weight > 0.0):
        raise InvalidParameterError("weight", f"weight must be a finite number > 0, got {weight!r}.")
    lines = [f"def tick(v, E, a, c, limit{', p' if with_prior else ''}):"]
    if normalized:  # k_j = 1/m_j, m_j the modules' mean of r_ij² (0: none errs)
        lines += [f"    m{j} = (" + _sum(f"v[{i * w + j}] * v[{i * w + j}]" for i in range(n)) + f") / {n}"
                  for j in range(nx)]
        lines += [f"    k{j} = 1.0 / m{j} if m{j} > 0.0 else 0.0" for j in range(nx)]
        terms = lambda i: [f"v[{i * w + j}] * v[{i * w + j}] * k{j}" for j in range(nx)]  # noqa: E731
    else:
        terms = lambda i: [f"v[{i * w + j}] * v[{i * w + j}]" for j in range(nx)]  # noqa: E731
    scale = "" if weight == 1.0 else f" * {weight!r}"
    lines += [f"    e{i} = " + (f"({_sum(terms(i))}){scale}" if scale else _sum(terms(i))) for i in range(n)]
    lines += ["    if a != 0.0:", "        b = 1.0 - a"]
    lines += [f"        e{i} = a * E[{i}] + b * e{i}" for i in range(n)]
    if with_prior:
        pairs = ", ".join(f"(e{i}, p[{i}])" for i in range(n))
        lines.append(f"    best = min([x for x, q in ({pairs},) if q != NEG_INF])")
        lines += [f"    z{i} = p[{i}] - (e{i} - best) * c" for i in range(n)]
        lines.append("    top = " + _extreme("max", [f"z{i}" for i in range(n)]))
        lines += [f"    w{i} = exp(z{i} - top)" for i in range(n)]
    else:
        lines.append("    best = " + _extreme("min", e))
        lines += [f"    w{i} = exp((best - e{i}) * c)" for i in range(n)]
    lines.append("    total = " + _sum(f"w{i}" for i in range(n)))
    lines += [f"    l{i} = w{i} / total" for i in range(n)]
    lines += [f"    u{k} = " + _sum(f"l{i} * v[{i * w + nx + k}]" for i in range(n)) for k in range(nu)]
    u = [f"u{k}" for k in range(nu)]
    lines.append(f"    finite = isfinite(total + ({_sum(e)}) + ({_sum(u)}))")
    lines += ["    if finite and limit != INF:"]
    lines += [f"        u{k} = min(max(u{k}, -limit), limit)" for k in range(nu)]
    lines.append(f"    return [{', '.join(u)}], [{', '.join(f'l{i}' for i in range(n))}], [{', '.join(e)}], finite")
    return "\n".join(lines) + "\n"


def scalar_tick(num_modules: int, num_states: int, num_inputs: int = 1, *, with_prior: bool = False,
                weight: float = 1.0, normalized: bool = False) -> Callable:
    """The tick of the module docstring for these sizes, as a function of plain floats (see
    :func:`tick_source` for its arguments and results)."""
    namespace = {"exp": math.exp, "isfinite": math.isfinite, "INF": math.inf, "NEG_INF": -math.inf}
    source = tick_source(num_modules, num_states, num_inputs, with_prior=with_prior, weight=weight,
                         normalized=normalized)
    exec(compile(source, f"<mosaic tick n={num_modules} nx={num_states} nu={num_inputs}>", "exec"), namespace)
    return namespace["tick"]


# --- The same equations for N trials: modules on axis 0, trials on the last axis ----------------------


def _ordered_sum(terms):
    """terms[0] + terms[1] + … over axis 0, left to right (a new array; compiled as :func:`_add_product`)."""
    total = terms[0].copy()
    for i in range(1, len(terms)):
        total += terms[i]
    return total


def _min0(a):
    """The smallest entry over axis 0 (exact in any order). The compiled path
    (:mod:`mosaic_drake.systems.compiled`) swaps in a loop for this primitive: numba's min takes no axis."""
    return a.min(axis=0)


def _max0(a):
    """The largest entry over axis 0 (exact in any order; compiled as :func:`_min0`)."""
    return a.max(axis=0)


def _exp(z):
    """exp(z) elementwise, a new array. The compiled path (:mod:`mosaic_drake.systems.compiled`) swaps in
    a loop for this primitive that skips the calls whose result is exact without them: exp(±0) = 1 and
    exp(z) = 0 for z ≤ −750 (a one-hot λ's other modules), as np.exp gives them."""
    return np.exp(z)


def _min_allowed(E, log_prior):
    """min over axis 0 of E where log λ̂ is finite (+inf where no module is; a NaN among them propagates;
    compiled as :func:`_exp`, a loop without the temporaries)."""
    return _min0(np.where(np.isfinite(log_prior), E, np.inf))


def _add_product(total, a, b):
    """total += a·b in place, elementwise (b broadcast over total's first axis when it has one axis
    less). The compiled path (:mod:`mosaic_drake.systems.compiled`) swaps in a loop for this primitive:
    the same product and sum, without numba's temporary for a·b."""
    total += a * b


def _per_input(lam, torques):
    """λ (n, N) shaped to multiply the torques u_i: (n, N) as it is, (n, 1, N) for (n, nu, N) (a
    function of its own, so that numba, which fixes ndim when it compiles, drops the branch not taken)."""
    if torques.ndim > lam.ndim:
        return lam.reshape(lam.shape[:1] + (1,) * (torques.ndim - lam.ndim) + lam.shape[1:])
    return lam


class ModuleArrays(NamedTuple):
    """The n modules' numbers for N trials, laid out for :func:`residuals` and :func:`module_torques`:
    the state components first, then the modules, the trials last, so that each term is one contiguous
    (n, N) block. Made by :func:`module_arrays`.

    Attributes:
        A: (nx, nx, n, N), A[r, j] the modules' ∂ẋ_r/∂x_j. B: (nx, n, N), B[r] ∂ẋ_r/∂u.
        c: (nx, n, N), the prediction at the operating point. K: (nx, n, N), K[j] the gains on d_j.
        A_used, B_used, c_used, K_used: which terms are nonzero in some module of some trial ((nx, nx)
            and (nx,) bools); the others are skipped (c + 0·d == c for finite d, so no number changes).
    """

    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    K: np.ndarray
    A_used: np.ndarray
    B_used: np.ndarray
    c_used: np.ndarray
    K_used: np.ndarray


def module_arrays(A: np.ndarray, B: np.ndarray, c: np.ndarray, K: np.ndarray) -> ModuleArrays:
    """:class:`ModuleArrays` from the modules' A (n, nx, nx, N), B, c and K (n, nx, N) (one input)."""
    used = lambda a, axis: np.any(a != 0, axis=axis)  # noqa: E731
    rows = lambda a: np.ascontiguousarray(np.moveaxis(a, 0, -2))  # noqa: E731  (n, …, N) → (…, n, N)
    return ModuleArrays(A=rows(A), B=rows(B), c=rows(c), K=rows(K), A_used=used(A, (0, 3)),
                        B_used=used(B, (0, 2)), c_used=used(c, (0, 2)), K_used=used(K, (0, 2)))


def residuals(d: np.ndarray, xdot: np.ndarray, u: np.ndarray, m: ModuleArrays) -> np.ndarray:
    """The forward models' residuals r_i = ẋ̂_i − ẋ = c_i + A_i·d_i + B_i·u − ẋ (the errors of Eq. 2
    before squaring), (n, nx, N), from the modules' wrapped differences d (n, nx, N), ẋ (nx, N) and the
    torque u (N,) they predict with. Row r adds its terms in order, c, A_r0·d_0, …, A_r,nx−1·d_nx−1, B·u,
    skipping those ``m`` marks unused, then subtracts ẋ_r."""
    n, nx, N = d.shape
    out = np.empty((n, nx, N))
    for r in range(nx):
        p = m.c[r].copy() if m.c_used[r] else np.zeros((n, N))
        for j in range(nx):
            if m.A_used[r, j]:
                _add_product(p, m.A[r, j], d[:, j])
        if m.B_used[r]:
            _add_product(p, m.B[r], u)
        out[:, r] = p - xdot[r]
    return out


def module_torques(d: np.ndarray, m: ModuleArrays) -> np.ndarray:
    """The controllers' torques u_i = −K_i·d_i (Eq. 13), (n, N), from the wrapped differences d
    (n, nx, N); the columns j added in order, skipping those ``m`` marks unused."""
    n, nx, N = d.shape
    s = np.zeros((n, N))
    for j in range(nx):
        if m.K_used[j]:
            _add_product(s, m.K[j], d[:, j])
    return -s


def squared_errors(residuals: np.ndarray, weight=1.0, normalized=False) -> np.ndarray:
    """e_i = w·Σ_j r_ij² (Eq. 2): residuals (n, nx, N) → errors (n, N), j summed left to right.

    ``weight`` w scales every error (:data:`ERROR_SCALES`' ``"delta_x"``: w = dt², the error of the
    increment dt·ẋ); w = 1 multiplies nothing. ``normalized``: each term r_ij² is divided by the modules'
    mean of it that tick, m_j = (Σ_i r_ij²)/n, as r_ij²·(1/m_j) (a component no module errs in, m_j = 0,
    adds 0), so every component weighs alike and e has no unit (a non-finite residual still gives a
    non-finite e).
    """
    if normalized:
        n = residuals.shape[0]
        e = np.zeros_like(residuals[:, 0])
        for j in range(residuals.shape[1]):
            r = residuals[:, j]
            square = r * r
            mean = _ordered_sum(square) / n
            e = e + square * np.where(mean > 0.0, 1.0 / np.where(mean > 0.0, mean, 1.0), 0.0)
    else:
        r = residuals[:, 0]
        e = r * r
        for j in range(1, residuals.shape[1]):
            r = residuals[:, j]
            e = e + r * r
    if weight != 1.0:
        e = e * weight
    return e


def brief_average_decays(dt: float, epsilon: np.ndarray) -> np.ndarray:
    """Eq. 7's factor a = exp(−dt/ε) per trial, (N,) from ε (N,); 0 where ε = 0 (no averaging)."""
    return np.where(epsilon > 0, np.exp(-dt / np.where(epsilon > 0, epsilon, 1.0)), 0.0)


def brief_average(previous: np.ndarray, e: np.ndarray, a) -> np.ndarray:
    """Eq. 7's brief average over one tick, a·E + (1 − a)·e (a: a number or one per trial, (N,))."""
    return a * previous + (1.0 - a) * e


def logits(E: np.ndarray, c, log_prior: Optional[np.ndarray] = None) -> np.ndarray:
    """z (n, N) from the errors E (n, N), c = 1/2σ² (a number or (N,)) and optionally log λ̂ (n, N).

    Without a prior z_i = −(E_i − min_j E_j)·c; with one, z_i = log λ̂_i − (E_i − min_{j allowed} E_j)·c
    shifted by max_j z_j (a module is allowed where log λ̂ is finite; at least one must be). Either way
    the largest z is 0 where the numbers are finite.
    """
    if log_prior is None:
        return -(E - _min0(E)) * c
    best = _min_allowed(E, log_prior)
    z = log_prior - (E - best) * c
    z -= _max0(z)
    return z


def softmax(z: np.ndarray) -> np.ndarray:
    """λ_i = exp(z_i) / Σ_j exp(z_j) over axis 0 (z from :func:`logits`: its largest entry 0)."""
    w = _exp(z)
    return w / _ordered_sum(w)


def log_softmax(z: np.ndarray) -> np.ndarray:
    """log λ_i = z_i − max z − log Σ_j exp(z_j − max z) over axis 0: finite wherever z is."""
    shifted = z - _max0(z)
    return shifted - np.log(_ordered_sum(np.exp(shifted)))


def mixed_torque(lam: np.ndarray, torques: np.ndarray, limit=None) -> np.ndarray:
    """u = Σ_i λ_i·u_i (Eq. 18), summed over the modules left to right, then clipped to ±limit.

    ``lam`` is (n, N); ``torques`` the modules' u_i, (n, N) for one input or (n, nu, N); ``limit`` a
    number or one per trial (inf: none for that trial), None: no clip. Returns (N,) or (nu, N).
    """
    u = _ordered_sum(_per_input(lam, torques) * torques)
    return u if limit is None else clip_torque(u, limit)


def clip_torque(u: np.ndarray, limit) -> np.ndarray:
    """u clipped to ±limit (a number or one per trial; inf: no clip for that trial). Check u for
    finiteness before: the clip turns an infinite torque into ±limit."""
    return np.minimum(np.maximum(u, -limit), limit)


class SymbolicTables(NamedTuple):
    """The symbolic prior's per-position numbers for N beliefs, positions on axis 0 (M, N).

    A belief with m < M positions is padded past its last position j = m − 1: ``module`` −1,
    ``log_stay`` 0, ``log_move`` and ``limit`` as at its last position (−inf: no move, inf: no
    fallback); its log-belief there stays −inf.

    Attributes:
        module: s_j − 1, the 0-based module of position j (int).
        log_stay: log(1 − a_j). log_move: log a_j (−inf from the last position on).
        limit: the ticks argmax ℓ may stay on position j before the clock fallback (inf from the last
            position on: it absorbs).
        last: m − 1 per belief, (N,) int.
    """

    module: np.ndarray
    log_stay: np.ndarray
    log_move: np.ndarray
    limit: np.ndarray
    last: np.ndarray


def stack_symbolic_tables(tables: Sequence[SymbolicTables]) -> SymbolicTables:
    """Several beliefs' tables side by side on the trials axis, each padded to the longest one's M."""
    M = max(t.module.shape[0] for t in tables)
    N = sum(t.module.shape[1] for t in tables)
    out = SymbolicTables(module=np.full((M, N), -1), log_stay=np.zeros((M, N)),
                         log_move=np.full((M, N), -np.inf), limit=np.full((M, N), np.inf),
                         last=np.concatenate([t.last for t in tables]))
    column = 0
    for t in tables:
        m, width = t.module.shape
        for name in ("module", "log_stay", "log_move", "limit"):
            getattr(out, name)[:m, column:column + width] = getattr(t, name)
        column += width
    return out


def symbolic_predict(ell: np.ndarray, tables: SymbolicTables) -> np.ndarray:
    """Step 1: ℓ⁻(j) = logsumexp(ℓ(j) + log(1 − a_j), ℓ(j−1) + log a_{j−1}) for ℓ (M, N)."""
    predicted = ell + tables.log_stay
    predicted[1:] = np.logaddexp(predicted[1:], ell[:-1] + tables.log_move[:-1])
    return predicted


def symbolic_log_prior(predicted: np.ndarray, tables: SymbolicTables, num_modules: int,
                       floor: float) -> np.ndarray:
    """Step 2: log λ̂ (n, N) from ℓ⁻ (M, N): λ̂_i = max(Σ_j softmax(ℓ⁻)_j·[s_j = i], floor), renormalized;
    the sums over positions and modules left to right."""
    w = np.exp(predicted - _max0(predicted))
    total = _ordered_sum(w)
    mass = np.zeros((num_modules,) + predicted.shape[1:])
    for j in range(len(predicted)):  # Σ_j softmax(ℓ⁻)_j·[s_j = i], j in order
        for i in range(num_modules):
            mass[i] += np.where(tables.module[j] == i, w[j] / total, 0.0)
    mass = np.maximum(mass, floor)
    return np.log(mass) - np.log(_ordered_sum(mass))


def symbolic_update(predicted: np.ndarray, E: np.ndarray, c, tables: SymbolicTables, position: np.ndarray,
                    ticks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps 3–4: ℓ = normalize(ℓ⁻ − E_{s_j}/2σ²), then the clock fallback (:func:`symbolic_fallback`).

    ``predicted`` is ℓ⁻ (M, N), ``E`` the errors E_k (n, N), c = 1/2σ² (a number or (N,)); ``position``
    and ``ticks`` (N,) the fallback's count before this tick. E is shifted by its smallest entry over the
    live positions (ℓ⁻ finite) and the log-sum-exp sums over the positions left to right. Returns
    (ℓ, position, ticks).
    """
    err = np.take_along_axis(E, np.maximum(tables.module, 0), axis=0)  # E_{s_j}
    smallest = _min0(np.where(np.isfinite(predicted), err, np.inf))  # over the live positions
    ell = predicted - (err - smallest) * c
    top = _max0(ell)
    return symbolic_fallback(ell - (top + np.log(_ordered_sum(np.exp(ell - top)))), tables, position, ticks)


def symbolic_fallback(ell: np.ndarray, tables: SymbolicTables, position: np.ndarray,
                      ticks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 4, the clock fallback, on the updated ℓ (M, N) and the count before this tick: the position
    (N,) argmax ℓ had been on and for how many ticks (N,).

    This tick counts one tick on argmax ℓ (1 on a new position; ties to the lowest position); when the
    count exceeds the position's limit (never on the last position), ℓ moves one position forward
    (ℓ(j) ← ℓ(j−1), ℓ(1) ← −inf, the last position absorbing what is shifted into it) and the count
    restarts at 0 on the new argmax. Returns (ℓ, position, ticks).
    """
    M, N = ell.shape[0], ell.shape[1]
    new = np.argmax(ell, axis=0)
    ticks = np.where(new == position, ticks + 1, 1.0)
    columns = np.arange(N)
    last = tables.last
    shift = (new < last) & (ticks > tables.limit[new, columns])
    if shift.any():
        moved = np.full_like(ell, -np.inf)
        moved[1:] = ell[:-1]
        moved[last, columns] = np.logaddexp(ell[last - 1, columns], ell[last, columns])
        moved[np.arange(M)[:, None] > last[None, :]] = -np.inf
        ell = np.where(shift, moved, ell)
        new = np.where(shift, np.argmax(ell, axis=0), new)
        ticks = np.where(shift, 0.0, ticks)
    return ell, new, ticks

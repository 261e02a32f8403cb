"""The symbolic prior (README, "Imitation by symbols"): imitation that follows the recognized
sequence s_1..s_m, not the teacher's clock. Plain numpy; the Drake system is
:class:`~mosaic_drake.systems.symbolic_prior.SymbolicPrior`.

Setup, from the learner's own observation of the teacher:

* :func:`symbolic_schedule`: the symbols s_j (1-based modules) and their durations D_j: the argmax of
  log λ_obs per tick, split into runs, every run shorter than ``min_duration`` (0.1 s) merged into the
  PREVIOUS run, repeats collapsed. This is the package's rule for the symbolic prior, and it differs on
  purpose from :func:`~mosaic_drake.core.symbols.symbol_runs` (which merges a short run into the longer
  of its neighbours, shortest first): here a flicker is time the previous symbol kept going.
* :func:`advance_probabilities`: a_j = min(dt/D_j, 0.5), a_m = 0 (the last position absorbs).

Then a log-belief ℓ over positions j = 1..m, one-hot at j = 1, and per tick k (:meth:`SymbolicBelief.step`):

1. predict ℓ⁻(j) = logsumexp(ℓ(j) + log(1 − a_j), ℓ(j−1) + log a_{j−1});
2. the prior λ̂_i = max(Σ_j softmax(ℓ⁻)_j·[s_j = i], 1e-300), renormalized; log λ̂ goes to the mixer,
   which forms λ = softmax(log λ̂ − E_k/2σ²): the prior is taken BEFORE E_k enters;
3. update ℓ(j) = ℓ⁻(j) − E_{s_j,k}/2σ², normalized by log-sum-exp (E_k used here, once);
4. clock fallback: when argmax ℓ has stayed on one position j for more than 4·D_j (ticks·dt > 4·D_j),
   ℓ is shifted one position forward (ℓ(j) ← ℓ(j−1), ℓ(1) ← −inf, the last position absorbs what is
   shifted into it) and the count restarts at 0 on the new argmax.

The same steps for many beliefs at once, positions on axis 0 and the beliefs on the last, are
:mod:`mosaic_drake.core.tick`'s (:func:`~mosaic_drake.core.tick.symbolic_predict`,
:func:`~mosaic_drake.core.tick.symbolic_log_prior`, :func:`~mosaic_drake.core.tick.symbolic_update`), which
the batched engine runs on the beliefs' :attr:`SymbolicBelief.tables`. :class:`SymbolicBelief` is the
one-belief form, which the per-trial engine steps every tick: step 1 is the kernel's; steps 2–4 are
its own, on 1-D arrays and Python ints (for one belief the kernel's array fallback alone took about as
long as the rest of the update). Their numbers are the kernel's bit for bit below 8 positions and 8
modules; from 8 terms on, numpy's sums in steps 2 and 3 add pairwise where the kernel adds left to
right, so they may differ in the last bits.

Choices the rule leaves open: a short FIRST run has no previous run and is merged into the next;
the tick count starts at 0 on position 1 and tick k's update counts as one tick on its argmax; the
fallback never fires on the last position (it absorbs; a shift would move nothing out of it); ties in
an argmax go to the lowest position (module) number.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InvalidParameterError, check_finite_array, check_int, check_positive
from .tick import SymbolicTables, symbolic_predict

#: The prior's floor: hard enough that the learner's own likelihood gaps (10–10³ nats per tick) cannot
#: override it (1e-6, 13.8 nats, is overridden and the imitation vanishes), still finite in log.
PRIOR_FLOOR = 1e-300

#: The clock fallback fires after argmax ℓ has stayed more than this many D_j on position j.
FALLBACK_FACTOR = 4.0


def symbolic_schedule(log_lam_obs, dt: float, min_duration: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """The symbols s_1..s_m (1-based module numbers, int array) and durations D_j [s] (float array)
    of an observation's log λ_obs, shape (ticks, modules), one row per tick of ``dt``.

    Rule: argmax per tick (ties to the lowest module), runs, each run shorter than
    ``min_duration`` merged into the previous run, repeats collapsed; so A(0.5 s)-B(0.05 s)-A(0.5 s) is
    A(1.05 s). The first run has no previous one and is kept however short: it is the module of the
    teacher's start, where a learner at rest begins too (merging it into the next run dropped module 1
    from the acrobot teacher's schedule at R = 0.0001 and 0.005, and the learner, held off its own
    module 1 by the prior's 1e-300 floor, failed more often: README, "Imitation by symbols"). D_j sums
    the ticks a symbol was given.
    """
    log_lam = np.asarray(log_lam_obs, dtype=float)
    if log_lam.ndim != 2 or log_lam.shape[0] < 1 or log_lam.shape[1] < 1:
        raise InvalidParameterError(
            "log_lam_obs", f"log_lam_obs must have shape (ticks, modules) with both >= 1, got {log_lam.shape}.")
    if np.any(np.isnan(log_lam)) or np.any(log_lam == np.inf):
        raise InvalidParameterError("log_lam_obs", "log_lam_obs must hold no NaN or +inf.")
    dt = check_positive("dt", dt)
    min_duration = check_positive("min_duration", min_duration, allow_zero=True)
    dominant = np.argmax(log_lam, axis=1) + 1
    change = np.flatnonzero(np.diff(dominant)) + 1
    starts = np.concatenate([[0], change])
    lengths = np.diff(np.concatenate([starts, [dominant.size]]))
    min_ticks = min_duration / dt - 1e-9
    kept: list[list[int]] = []  # [module, ticks]
    for module, ticks in zip(dominant[starts].tolist(), lengths.tolist()):
        if ticks < min_ticks and kept:
            kept[-1][1] += ticks
            continue
        if kept and kept[-1][0] == module:
            kept[-1][1] += ticks
        else:
            kept.append([module, ticks])
    if not kept:  # every run was short: the whole record is one symbol, its first
        kept = [[int(dominant[0]), int(dominant.size)]]
    symbols = np.array([m for m, _ in kept], dtype=int)
    durations = np.array([n for _, n in kept], dtype=float) * dt
    return symbols, durations


def advance_probabilities(durations, dt: float) -> np.ndarray:
    """a_j = min(dt/D_j, 0.5) for j < m and a_m = 0: the chance per tick of moving on from position j."""
    D = check_finite_array("durations", durations, (None,))
    if D.size < 1 or np.any(D <= 0):
        raise InvalidParameterError("durations", f"durations must be > 0, at least one, got {D.tolist()!r}.")
    dt = check_positive("dt", dt)
    a = np.minimum(dt / D, 0.5)
    a[-1] = 0.0
    return a


@dataclass(frozen=True)
class BeliefState:
    """The belief between ticks: ℓ over positions (m,), normalized; the position (0-based) argmax ℓ has
    been on, and for how many ticks (the clock fallback's count)."""

    log_belief: np.ndarray
    position: int = 0
    ticks: int = 0


def _logsumexp(values: np.ndarray) -> float:
    top = float(np.max(values))
    if top == -np.inf:
        return -np.inf
    return top + float(np.log(np.sum(np.exp(values - top))))


class SymbolicBelief:
    """The symbolic prior for one learner: the schedule, and the four steps of a tick.

    Args:
        symbols: s_1..s_m, 1-based modules in 1..``num_modules``.
        durations: D_1..D_m [s], each > 0.
        num_modules: n, the size of the prior.
        dt: the tick [s]. sigma: the learner's σ in the update's E/2σ².

    Raises:
        InvalidParameterError: naming the parameter.
    """

    def __init__(self, symbols, durations, num_modules: int, *, dt: float = 0.01, sigma: float = 1.0):
        self.num_modules = check_int("num_modules", num_modules, minimum=1)
        raw = np.asarray(symbols)
        ok = raw.ndim == 1 and raw.size >= 1 and raw.dtype.kind in "iuf"
        if ok and raw.dtype.kind == "f":
            ok = bool(np.all(np.isfinite(raw)) and np.all(raw == np.round(raw)))
        if not ok or np.any(raw < 1) or np.any(raw > self.num_modules):
            raise InvalidParameterError(
                "symbols", f"symbols must be a non-empty list of modules in 1..{self.num_modules}, "
                f"got {raw.tolist()!r}.")
        self.symbols = raw.astype(int)
        D = check_finite_array("durations", durations, (None,))
        if D.shape != self.symbols.shape or np.any(D <= 0):
            raise InvalidParameterError(
                "durations", f"durations must be {self.symbols.size} numbers > 0 (one per symbol), "
                f"got {D.tolist()!r}.")
        self.durations = D
        self.dt = check_positive("dt", dt)
        self.sigma = check_positive("sigma", sigma)
        self.num_positions = int(self.symbols.size)
        self.advance = advance_probabilities(D, self.dt)
        with np.errstate(divide="ignore"):
            self._log_stay = np.log1p(-self.advance)  # log(1 − a_j): finite, a_j <= 0.5
            self._log_move = np.log(self.advance[:-1])  # log a_j for j < m (a_j > 0 there)
        self._inv_two_sigma_sq = 1.0 / (2.0 * self.sigma**2)
        self._index = self.symbols - 1
        self._limit = FALLBACK_FACTOR * self.durations / self.dt * (1 + 1e-9)  # ticks allowed per position
        m = self.num_positions
        self._tables = SymbolicTables(  # the kernel's layout: one column (N = 1)
            module=self._index.reshape(m, 1), log_stay=self._log_stay.reshape(m, 1),
            log_move=np.append(self._log_move, -np.inf).reshape(m, 1),
            limit=np.append(self._limit[:-1], np.inf).reshape(m, 1), last=np.array([m - 1]))

    @property
    def tables(self) -> SymbolicTables:
        """This belief's per-position numbers in the layout of :mod:`mosaic_drake.core.tick` (positions
        on axis 0, one column: N = 1): the 0-based modules s_j − 1, log(1 − a_j), log a_j and the clock
        fallback's tick limits (−inf and inf at the last position: it absorbs). A copy."""
        return SymbolicTables(*(np.array(values, copy=True) for values in self._tables))

    @classmethod
    def from_observation(cls, log_lam_obs, *, dt: float = 0.01, sigma: float = 1.0,
                         min_duration: float = 0.1) -> "SymbolicBelief":
        """The belief over the sequence recognized in log λ_obs (see :func:`symbolic_schedule`)."""
        symbols, durations = symbolic_schedule(log_lam_obs, dt, min_duration)
        return cls(symbols, durations, np.shape(log_lam_obs)[1], dt=dt, sigma=sigma)

    def initial_state(self) -> BeliefState:
        """ℓ one-hot at position 1 (log 1 = 0 there, −inf elsewhere), its count at 0."""
        log_belief = np.full(self.num_positions, -np.inf)
        log_belief[0] = 0.0
        return BeliefState(log_belief=log_belief, position=0, ticks=0)

    def predict(self, log_belief) -> np.ndarray:
        """Step 1: ℓ⁻(j) = logsumexp(ℓ(j) + log(1 − a_j), ℓ(j−1) + log a_{j−1})."""
        ell = np.asarray(log_belief, dtype=float)
        return symbolic_predict(ell[:, None], self._tables)[:, 0]

    def log_prior(self, predicted) -> np.ndarray:
        """Step 2: log λ̂ (n,) from ℓ⁻: λ̂_i = max(Σ_j softmax(ℓ⁻)_j [s_j = i], 1e-300), renormalized."""
        ell = np.asarray(predicted, dtype=float)
        weights = np.exp(ell - np.max(ell))
        weights /= weights.sum()
        mass = np.zeros(self.num_modules)
        np.add.at(mass, self._index, weights)
        mass = np.maximum(mass, PRIOR_FLOOR)
        return np.log(mass) - np.log(mass.sum())

    def update(self, state: BeliefState, predicted, errors) -> BeliefState:
        """Steps 3 and 4: ℓ = normalize(ℓ⁻ − E_{s_j}/2σ²), then the clock fallback on ``state``'s count.

        ``errors`` is E_k (n,), the learner's own errors at the tick whose prior came from ``predicted``.
        """
        E = check_finite_array("errors", errors, (self.num_modules,))
        ell = np.asarray(predicted, dtype=float)
        err = E[self._index]
        alive = np.isfinite(ell)
        with np.errstate(over="ignore"):  # an overflow is a weight of exactly 0, as in the mixer
            ell = ell - (err - err[alive].min()) * self._inv_two_sigma_sq
        ell = ell - _logsumexp(ell)
        top = int(np.argmax(ell))
        ticks = state.ticks + 1 if top == state.position else 1
        if top < self.num_positions - 1 and ticks > self._limit[top]:
            shifted = np.empty_like(ell)
            shifted[0] = -np.inf
            shifted[1:] = ell[:-1]
            shifted[-1] = np.logaddexp(ell[-2], ell[-1])
            ell = shifted
            top, ticks = int(np.argmax(ell)), 0
        return BeliefState(log_belief=ell, position=top, ticks=ticks)

    def step(self, state: BeliefState, errors) -> tuple[np.ndarray, BeliefState]:
        """One tick: (log λ̂_k, the belief after E_k). log λ̂_k comes from ``state`` alone (predicted,
        before E_k); E_k = ``errors`` then updates the belief, once."""
        predicted = self.predict(state.log_belief)
        return self.log_prior(predicted), self.update(state, predicted, errors)

    def run(self, errors) -> tuple[np.ndarray, list[BeliefState]]:
        """:meth:`step` over errors (ticks, n) from :meth:`initial_state`: log λ̂ (ticks, n) per tick and
        the belief after each tick."""
        E = check_finite_array("errors", errors, (None, self.num_modules))
        state = self.initial_state()
        priors, states = [], []
        for row in E:
            prior, state = self.step(state, row)
            priors.append(prior)
            states.append(state)
        return np.array(priors).reshape(len(priors), self.num_modules), states

"""MOSAIC that learns its modules (Sec. 2.1 step 3; Haruno, Wolpert & Kawato 2001; Doya et al. 2002).

Each module's forward model ẋ ≈ c_i + A_i·wrap(x − x_i) + B_i·u is learned from samples (x, u, ẋ) in
proportion to its responsibility λ_i, by recursive least squares with exponential forgetting
(:class:`ResponsibilityWeightedRLS`). The same estimator runs offline over a recorded run
(:meth:`ResponsibilityWeightedRLS.fit`) and online inside a diagram (:class:`~mosaic_drake.systems.learner.ModuleLearner`), where the
samples are the controller's own: ẋ is the backward difference over the tick just ended, x its
midpoint, u the torque that acted over it (noise included: it is what excites the model), and the
weight the responsibility the module held over that tick. Controllers are re-derived from the learned
models by Drake's LQR with the same sign trick and checks (:func:`resynthesize`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from .errors import InvalidParameterError, check_finite_array, check_positive, check_seed
from .modules import Module, check_modules, synthesize_controller, wrap_angles


def check_forgetting(forgetting) -> float:
    try:
        value = float("nan") if isinstance(forgetting, (bool, np.bool_)) else float(forgetting)
    except (TypeError, ValueError):
        value = float("nan")
    if not (0.0 < value <= 1.0):
        raise InvalidParameterError(
            "forgetting", f"forgetting must lie in (0, 1] (1 = no forgetting), got {forgetting!r}."
        )
    return value


def check_perturb(relative_error) -> float:
    """A relative model error in [0, 1): at 1 or more a coefficient can be zeroed or flip its sign."""
    value = check_positive("perturb", relative_error, allow_zero=True)
    if value >= 1.0:
        raise InvalidParameterError(
            "perturb", f"perturb must be < 1 (a relative error of 1 or more can zero or flip a "
            f"coefficient), got {relative_error!r}.")
    return value


def _rows(name: str, value, n: int, width: int) -> np.ndarray:
    """``value`` as an (n, width) array; a flat array of n entries is accepted when width is 1."""
    array = check_finite_array(name, value)
    if array.ndim == 1 and width == 1:
        array = array[:, None]
    return check_finite_array(name, array, (n, width))


def check_widths(name: str, widths, size: int) -> np.ndarray:
    """Returns ``widths`` as an array after checking there are ``size`` of them, finite and > 0."""
    rho = check_finite_array(name, widths, (size,))
    if np.any(rho <= 0):
        raise InvalidParameterError(name, f"{name} widths must be > 0, got {rho.tolist()!r}.")
    return rho


@dataclass(frozen=True)
class LinearModel:
    """A learned forward model ẋ ≈ c + A·wrap(x − x_i) + B·u."""

    A: np.ndarray
    B: np.ndarray
    c: np.ndarray


class ResponsibilityWeightedRLS:
    """Recursive least squares per module, each sample weighted by the module's responsibility.

    For module i the regressor is φ = [wrap(x − x_i); u; 1] and the parameters Θ_i = [A_i B_i c_i]ᵀ.
    A sample (x, u, ẋ) with weight w = λ_i updates

        k = P φ / (γ_w / w + φᵀ P φ),   Θ ← Θ + k (ẋ − Θᵀφ)ᵀ,   P ← (P − k φᵀ P) / γ_w,

    with the forgetting factor applied in proportion to the weight, γ_w = 1 − (1 − γ)·w, so a module
    that holds no responsibility neither moves nor forgets. Samples with w below ``min_weight`` are
    skipped. The state is one flat vector (see :meth:`pack`), so a Drake context can hold it.

    Args:
        modules: the starting models (and their operating points and angle indices).
        forgetting: γ in (0, 1]; 1 = ordinary RLS.
        initial_covariance: P_0 = this × I: how little the starting model is trusted.
        min_weight: the smallest weight (λ_i times the receptive field) that counts as a sample, in [0, 1).
        learn_kinematics: also learn the rows of ẋ that are velocities (θ̇ = velocity is known, so by
            default those rows keep their starting values).
        receptive_field: optional radii ρ (nx) of a receptive field around each operating point.
        torque_field: optional radii ρ_u (nu) of the receptive field in the torque, around the
            linearization's u = 0.

    The receptive field (either radius given) multiplies the weight by the Epanechnikov kernel
    max(0, 1 − r²), r² = Σ_j (wrap(x − x_i)_j / ρ_j)² + Σ_j (u_j / ρ_u,j)², the compact kernel of
    locally weighted regression: a sample outside the field does not count at all. (A Gaussian field's
    tails let the many samples of an oscillation a radian wide pull the slope to that of the swing,
    and the acrobot's errors grew.) A linear model about (x_i, 0) is local in the torque too: the
    acrobot's B(x)·u changes with θ2, and a swing's 1000 N·m a few tenths of a radian off x_i would
    otherwise dominate the fit. Without a field (the default) the weight is λ_i alone, as in the
    paper's MOSAIC.
    """

    def __init__(self, modules: Sequence[Module], *, forgetting: float = 0.9995,
                 initial_covariance: float = 100.0, min_weight: float = 1e-3,
                 learn_kinematics: bool = False, receptive_field=None, torque_field=None):
        self.modules = check_modules(modules)
        self.forgetting = check_forgetting(forgetting)
        self.initial_covariance = check_positive("initial_covariance", initial_covariance)
        self.min_weight = check_positive("min_weight", min_weight, allow_zero=True)
        if self.min_weight >= 1.0:
            raise InvalidParameterError(
                "min_weight", f"min_weight must be < 1 (a weight is at most 1), got {min_weight!r}.")
        if not isinstance(learn_kinematics, (bool, np.bool_)):
            raise InvalidParameterError(
                "learn_kinematics", f"learn_kinematics must be True or False, got {learn_kinematics!r}.")
        m0 = self.modules[0]
        self.nx, self.nu = m0.num_states, m0.num_inputs
        self.p = self.nx + self.nu + 1
        nq = self.nx // 2
        self.rows = np.arange(self.nx) if learn_kinematics else np.arange(nq, self.nx)
        self.receptive_field = None if receptive_field is None else check_widths(
            "receptive_field", receptive_field, self.nx)
        self.torque_field = None if torque_field is None else check_widths(
            "torque_field", torque_field, self.nu)
        self.theta = np.stack([np.hstack([m.A, m.B, m.c[:, None]]).T for m in self.modules])
        self.P = np.stack([np.eye(self.p) * self.initial_covariance for _ in self.modules])
        self.samples = np.zeros(len(self.modules))

    # -- the flat state a Drake context holds ------------------------------------------------------
    def pack(self) -> np.ndarray:
        return np.concatenate([self.theta.ravel(), self.P.ravel(), self.samples])

    def unpack(self, vector) -> None:
        """Loads a state :meth:`pack` made (checked: its size, finite)."""
        n, p, nx = len(self.modules), self.p, self.nx
        self.unpack_unchecked(check_finite_array("vector", vector, (n * p * nx + n * p * p + n,)))

    def unpack_unchecked(self, v: np.ndarray) -> None:
        """:meth:`unpack` without its checks, for a caller that holds only states :meth:`pack` made
        (a Drake context's, every sample checked on entry)."""
        n, p, nx = len(self.modules), self.p, self.nx
        self.theta = v[: n * p * nx].reshape(n, p, nx).copy()
        self.P = v[n * p * nx: n * p * nx + n * p * p].reshape(n, p, p).copy()
        self.samples = v[n * p * nx + n * p * p:].copy()

    # -- learning -----------------------------------------------------------------------------------
    def update(self, x, u, xdot, lam) -> None:
        """One sample: state x (nx), torque u (nu), derivative ẋ (nx), responsibilities λ (n) in [0, 1]."""
        self.update_unchecked(check_finite_array("x", x, (self.nx,)), check_finite_array("u", u, (self.nu,)),
                     check_finite_array("xdot", xdot, (self.nx,)), self.check_responsibility(lam))

    def check_responsibility(self, lam, shape=None) -> np.ndarray:
        """λ as an array after checking its shape (default (n,)) and that every entry lies in [0, 1]."""
        lam = check_finite_array("lam", lam, (len(self.modules),) if shape is None else shape)
        if np.any((lam < 0.0) | (lam > 1.0)):
            raise InvalidParameterError("lam", "lam (the responsibilities) must lie in [0, 1].")
        return lam

    def update_unchecked(self, x, u, xdot, lam) -> None:
        """:meth:`update` without its checks, for a caller that has made them (once per batch, or per
        tick inside a Drake system)."""
        r2_torque = 0.0 if self.torque_field is None else float(np.sum((u / self.torque_field) ** 2))
        fielded = self.receptive_field is not None or self.torque_field is not None
        for i, w in enumerate(lam):
            if w < self.min_weight or w <= 0.0:
                continue
            m = self.modules[i]
            dx = wrap_angles(x - m.x, m.angle_indices)
            if fielded:
                r2 = r2_torque if self.receptive_field is None else (
                    r2_torque + float(np.sum((dx / self.receptive_field) ** 2)))
                w *= max(0.0, 1.0 - r2)
                if w < self.min_weight:
                    continue
            phi = np.concatenate([dx, u, [1.0]])
            P, theta = self.P[i], self.theta[i]
            gamma = 1.0 - (1.0 - self.forgetting) * w
            Pphi = P @ phi
            k = Pphi / (gamma / w + phi @ Pphi)
            error = xdot[self.rows] - phi @ theta[:, self.rows]
            theta[:, self.rows] += np.outer(k, error)
            self.P[i] = (P - np.outer(k, Pphi)) / gamma
            self.samples[i] += w

    def fit(self, x, u, xdot, lam) -> "ResponsibilityWeightedRLS":
        """Runs :meth:`update` over a batch (rows are samples, in time order); returns self."""
        x = check_finite_array("x", x, (None, self.nx))
        n = x.shape[0]
        u = _rows("u", u, n, self.nu)
        xdot = check_finite_array("xdot", xdot, (n, self.nx))
        lam = self.check_responsibility(lam, (n, len(self.modules)))
        for k in range(n):
            self.update_unchecked(x[k], u[k], xdot[k], lam[k])
        return self

    def fit_run(self, x, u_applied, lam, dt: float) -> "ResponsibilityWeightedRLS":
        """Learns from a recorded run exactly as :class:`ModuleLearner` does online.

        Rows k of ``x``, ``u_applied`` (the torque that acted over [t_k, t_k + dt)) and ``lam`` are
        ticks; sample k ≥ 1 is (½(x_k + x_{k−1}), u_{k−1}, (x_k − x_{k−1})/dt) weighted by λ_{k−1}.
        """
        x = check_finite_array("x", x, (None, self.nx))
        dt = check_positive("dt", dt)
        u = _rows("u_applied", u_applied, len(x), self.nu)
        lam = self.check_responsibility(lam, (len(x), len(self.modules)))
        return self.fit(0.5 * (x[1:] + x[:-1]), u[:-1], (x[1:] - x[:-1]) / dt, lam[:-1])

    def models(self) -> list[LinearModel]:
        """The current models, one per module."""
        nx, nu = self.nx, self.nu
        return [LinearModel(A=t[:nx].T.copy(), B=t[nx:nx + nu].T.copy(), c=t[nx + nu].copy())
                for t in self.theta]


def model_errors(learned: Sequence, truth: Sequence[Module]) -> list[float]:
    """‖Â_i − A_i‖_F / ‖A_i‖_F per module."""
    return [float(np.linalg.norm(a.A - m.A) / np.linalg.norm(m.A)) for a, m in zip(learned, truth)]


def resynthesize(modules: Sequence[Module], learned: Sequence[LinearModel]) -> list[Module]:
    """Modules whose forward models are ``learned`` and whose K_i come from them by LQR (sign trick).

    The reward models Q_i and R are kept; :func:`~mosaic_drake.core.modules.synthesize_controller` checks
    the learned matrices (finite, shapes, Q̃ ⪰ 0) and names the module when LQR fails.
    """
    out = []
    for m, model in zip(modules, learned):
        K, S, Q_lqr, flipped = synthesize_controller(
            model.A, model.B, m.Q, m.R, module=f"module {m.index} (learned)", q_name=f"Q of module {m.index}")
        out.append(replace(m, A=model.A, B=model.B, c=model.c, K=K, S=S, Q_lqr=Q_lqr, flipped_joints=flipped))
    return out


def perturb_modules(modules: Sequence[Module], relative_error: float, seed: int) -> list[Module]:
    """The modules with each coefficient of [A_i B_i] off by up to ``relative_error``, K_i re-derived.

    Every entry is scaled by (1 + relative_error·ξ), ξ ~ U(−1, 1) independently (seeded: the same seed
    gives the same models), so each coefficient is wrong by at most that fraction while the models keep
    their structure: exact zeros (no damping, the kinematic rows θ̇ = velocity) stay exact.
    """
    relative_error = check_perturb(relative_error)
    modules = check_modules(modules)
    rng = np.random.default_rng(check_seed("seed", seed))
    learned = []
    for m in modules:
        factor_A = 1.0 + relative_error * rng.uniform(-1.0, 1.0, m.A.shape)
        factor_B = 1.0 + relative_error * rng.uniform(-1.0, 1.0, m.B.shape)
        nq = m.num_states // 2
        factor_A[:nq] = 1.0  # kinematics: θ̇ is the velocity, not a model
        learned.append(LinearModel(A=m.A * factor_A, B=m.B * factor_B, c=m.c.copy()))
    return resynthesize(modules, learned)

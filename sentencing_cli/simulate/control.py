"""Adaptive tracking control of the paper's simulation example, closed loop, compiled.

The system (Liu, Zheng, Liu and Guo, Section 4.2 "Prediction and Control for a Simulation Example",
equation (38)) is

    y_{k+1} = tanh(phi_k' theta*) + w_{k+1},   phi_k = [y_k, y_{k-1}, y_{k-2}, u_k, u_{k-1}]',

with ``theta* = [0.01, 3, -0.1, 0.6, -0.3]``, ``y_k = u_k = w_{k+1} = 0`` for ``k < 0`` (so
``y_0 = 0``) and ``w_{k+1} ~ N(0, 0.05^2)`` i.i.d. At every step ``k`` the certainty-equivalence
control (equation (21)) picks ``u_k`` so that the *estimated* one-step prediction hits the target:

    f(phi_k, theta_k) = tanh(phi_k' theta_k) = y*_{k+1}
    <=>  u_k = (atanh(y*_{k+1}) - a_k) / theta_{k,4},
    a_k = theta_{k,1} y_k + theta_{k,2} y_{k-1} + theta_{k,3} y_{k-2} + theta_{k,5} u_{k-1}.

Then ``y_{k+1}`` is drawn from the true system and ``theta`` is updated by the engine's SG recursion
(equation (6)) with the tanh model and the squared loss, ``dL/dx = 2 (x - y)``, through the
replay kernel's own compiled functions: the link :func:`sentencing_cli.engine.models.link` and
the learning step :func:`sentencing_cli.engine.kernel.sg_update` (``r_k``, ``mu_k`` and the
``theta`` update, shared with the batch replay). Because ``u_k`` depends on ``theta_k`` the loop
cannot be the batch replay kernel; it is its own numba loop (:func:`control_loop`) around that
step.

Safeguard (the paper gives none). When the estimated input gain ``theta_{k,4}`` is near zero the
equation has no usable solution (``u_k`` explodes, or is undefined at 0). If
``|theta_{k,4}| < gain_floor`` the law divides by ``copysign(gain_floor, theta_{k,4})`` instead
(``+gain_floor`` at exactly 0); the step is flagged and the equation is then *not* solved
exactly. ``atanh`` needs ``|y*| < 1``, which is checked once (the target is constant), so no
clipping of its argument is ever needed. The default floor ``1e-3`` is below ``theta_{0,4} = 0.01``,
so the paper's initial estimate is used as is.

The regret term is ``(f(phi_k, theta*) - f(phi_k, theta_k))^2``; wherever the safeguard is inactive
``f(phi_k, theta_k) = y*`` and it equals the control error ``(E[y_{k+1} | F_k] - y*)^2`` of
Theorem 2.

>>> res = simulate_control(ControlConfig(n=200), seed=0)
>>> sorted(res)
['classical', 'proposed']
>>> run = res["proposed"]
>>> run.y.shape, run.theta.shape
((200,), (200, 5))
>>> bool(abs(run.residual[~run.guarded]).max() < 1e-12)
True
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numba
import numpy as np

from sentencing_cli.engine.config import EngineConfig
from sentencing_cli.engine.kernel import Hyper, sg_update
from sentencing_cli.engine.models import link
from sentencing_cli.engine.presets import PAPER_ALGORITHMS
from sentencing_cli.errors import ConfigError, DivergenceError
from sentencing_cli.simulate.presets import CONTROL_PRESET

__all__ = [
    "THETA_STAR",
    "ControlConfig",
    "ControlRun",
    "certainty_equivalence_input",
    "control_loop",
    "simulate_control",
]

#: The paper's true parameter ``theta* = [0.01, 3, -0.1, 0.6, -0.3]``.
THETA_STAR = (0.01, 3.0, -0.1, 0.6, -0.3)

#: 0-based index of the input gain ``theta_4``: ``phi_k = [y_k, y_{k-1}, y_{k-2}, u_k, u_{k-1}]``.
INPUT = 3


#: Loop exit statuses.
OK, DIVERGED = 0, 1


@dataclass(frozen=True)
class ControlConfig:
    """The control experiment; defaults are the paper's.

    Attributes:
        n: number of steps (samples ``y_1 .. y_n``).
        target: the constant target ``y*``; ``|target| < 1`` (the range of tanh).
        noise_sd: standard deviation of ``w_{k+1}``.
        mu: the step-size scalar of both algorithms.
        beta1, beta2, beta3: the proposed rule's exponents and ``r_0``.
        r0: the classical rule's ``r_0``.
        theta0: every coordinate of ``theta_0`` (the paper: 0.01).
        gain_floor: the safeguard's floor on ``|theta_4|`` (see the module docstring).
        theta_star: the true parameter.
    """

    n: int = CONTROL_PRESET["n"]
    target: float = CONTROL_PRESET["target"]
    noise_sd: float = CONTROL_PRESET["noise_sd"]
    mu: float = CONTROL_PRESET["mu"]
    beta1: float = CONTROL_PRESET["beta1"]
    beta2: float = CONTROL_PRESET["beta2"]
    beta3: float = CONTROL_PRESET["beta3"]
    r0: float = CONTROL_PRESET["r0"]
    theta0: float = CONTROL_PRESET["theta0"]
    gain_floor: float = CONTROL_PRESET["gain_floor"]
    theta_star: tuple[float, ...] = field(default=THETA_STAR)

    def __post_init__(self) -> None:
        if isinstance(self.n, bool) or not isinstance(self.n, int) or self.n < 1:
            raise ConfigError(f"n must be a positive integer, got {self.n!r}")
        if not (math.isfinite(self.target) and abs(self.target) < 1.0):
            raise ConfigError(f"target must be in (-1, 1), the range of tanh, got {self.target:g}")
        if not (math.isfinite(self.noise_sd) and self.noise_sd >= 0):
            raise ConfigError(f"noise_sd must be >= 0, got {self.noise_sd:g}")
        if not (math.isfinite(self.gain_floor) and self.gain_floor > 0):
            raise ConfigError(f"gain_floor must be > 0, got {self.gain_floor:g}")
        if not math.isfinite(self.theta0):
            raise ConfigError(f"theta0 must be finite, got {self.theta0:g}")
        if len(self.theta_star) != 5:
            raise ConfigError("theta_star must have 5 entries (y_k, y_k-1, y_k-2, u_k, u_k-1)")
        # the SG hyper-parameters are validated by the engine's own configuration
        self.engine_config("proposed")
        self.engine_config("classical")

    def engine_config(self, algorithm: str) -> EngineConfig:
        """The engine configuration of one algorithm (tanh model, squared loss).

        >>> ControlConfig().engine_config("classical").r_initial
        1.0
        """
        if algorithm not in PAPER_ALGORITHMS:
            raise ConfigError(f"unknown algorithm {algorithm!r}; choose proposed or classical")
        return EngineConfig(
            model="tanh",
            loss="squared",
            rule=algorithm,
            mu=self.mu,
            beta1=self.beta1,
            beta2=self.beta2,
            beta3=self.beta3,
            r0=self.r0,
            theta0=self.theta0,
        )

    def to_dict(self) -> dict[str, object]:
        """JSON-ready fields."""
        out = asdict(self)
        out["theta_star"] = list(self.theta_star)
        return out


@dataclass
class ControlRun:
    """One closed-loop run of one algorithm; arrays indexed by step ``k = 0 .. n-1``.

    Attributes:
        algorithm: ``"proposed"`` or ``"classical"``.
        y: the output ``y_{k+1}`` produced by step ``k``.
        u: the input ``u_k``.
        regret: ``(f(phi_k, theta*) - f(phi_k, theta_k))^2``.
        theta: ``theta_k``, the estimate used at step ``k`` (before its update), shape ``(n, 5)``.
        theta_error: ``|theta_k - theta*|``.
        grad_sq: ``|grad f(phi_k, theta_k)|^2``.
        r: ``r_k`` (including step ``k``'s gradient).
        gains: ``mu_k``.
        residual: ``f(phi_k, theta_k) - y*`` (0 up to rounding where not guarded).
        guarded: whether the safeguard replaced ``theta_{k,4}`` at step ``k``.
        theta_final: ``theta_n`` after the last update.
    """

    algorithm: str
    y: np.ndarray
    u: np.ndarray
    regret: np.ndarray
    theta: np.ndarray
    theta_error: np.ndarray
    grad_sq: np.ndarray
    r: np.ndarray
    gains: np.ndarray
    residual: np.ndarray
    guarded: np.ndarray
    theta_final: np.ndarray


@numba.njit(cache=True, inline="always")
def certainty_equivalence_input(
    theta: np.ndarray, y0: float, y1: float, y2: float, u1: float, target: float, floor: float
) -> tuple[float, bool]:
    """Solve ``tanh(phi_k' theta) = target`` for ``u_k`` (equation (21)); returns ``(u, guarded)``.

    ``y0, y1, y2`` are ``y_k, y_{k-1}, y_{k-2}`` and ``u1`` is ``u_{k-1}``. If
    ``|theta_4| < floor``, ``copysign(floor, theta_4)`` is divided by instead and ``guarded`` is
    true.

    >>> th = np.array([0.0, 0.0, 0.0, 2.0, 0.0])
    >>> u, guarded = certainty_equivalence_input(th, 0.0, 0.0, 0.0, 0.0, 0.5, 1e-3)
    >>> round(math.tanh(2.0 * u), 12), guarded
    (0.5, False)
    """
    # a_k = theta_1 y_k + theta_2 y_{k-1} + theta_3 y_{k-2} + theta_5 u_{k-1}
    a = theta[0] * y0 + theta[1] * y1 + theta[2] * y2 + theta[4] * u1
    b = theta[INPUT]
    guarded = False
    if abs(b) < floor:
        b = math.copysign(floor, b)
        guarded = True
    # tanh(a + b u) = y*  <=>  u = (atanh(y*) - a) / b
    return (math.atanh(target) - a) / b, guarded


@numba.njit(cache=True, nogil=True)
def control_loop(
    theta_star: np.ndarray,
    theta: np.ndarray,
    noise: np.ndarray,
    target: float,
    hyper: Hyper,
    floor: float,
    r: float,
    out_y: np.ndarray,
    out_u: np.ndarray,
    out_regret: np.ndarray,
    out_theta: np.ndarray,
    out_grad_sq: np.ndarray,
    out_r: np.ndarray,
    out_gain: np.ndarray,
    out_residual: np.ndarray,
    out_guarded: np.ndarray,
) -> tuple[int, int]:
    """Run the closed loop for ``n = len(noise)`` steps; ``theta`` is updated in place.

    Args:
        theta_star: the true parameter, float64 ``(5,)``.
        theta: ``theta_0``, float64 ``(5,)``; holds ``theta_n`` on return.
        noise: ``w_1 .. w_n``, float64 ``(n,)``.
        target: ``y*`` with ``|y*| < 1``.
        hyper: the learner's codes and hyper-parameters (tanh model, squared loss), as the
            replay kernel takes them (:class:`sentencing_cli.engine.kernel.Hyper`).
        floor: the safeguard's floor on ``|theta_4|``.
        r: ``r_0``.
        out_*: per-step outputs (see :class:`ControlRun`); ``out_theta`` is ``(n, 5)``.

    Returns:
        ``(stop, status)``: ``(n, OK)``, or the step whose estimate became non-finite and
        ``DIVERGED``.
    """
    n = noise.shape[0]
    phi = np.zeros(5)
    work = np.empty(5)
    aux = np.empty(0)  # the paper's two rules keep no state beyond theta and r
    # zero initial conditions: y_k = u_k = w_{k+1} = 0 for k < 0, hence y_0 = 0
    y0 = 0.0  # y_k
    y1 = 0.0  # y_{k-1}
    y2 = 0.0  # y_{k-2}
    u1 = 0.0  # u_{k-1}
    for k in range(n):
        for j in range(5):
            out_theta[k, j] = theta[j]
        # certainty equivalence: f(phi_k, theta_k) = y*_{k+1}  (equation (21))
        u, guarded = certainty_equivalence_input(theta, y0, y1, y2, u1, target, floor)
        phi[0] = y0
        phi[1] = y1
        phi[2] = y2
        phi[3] = u
        phi[4] = u1
        z = 0.0
        z_star = 0.0
        norm_sq = 0.0
        for j in range(5):
            z += phi[j] * theta[j]
            z_star += phi[j] * theta_star[j]
            norm_sq += phi[j] * phi[j]
        x, slope = link(hyper.model, z, 0.0, 0.0, 1.0)  # f(phi_k, theta_k), h'(z)
        x_star = math.tanh(z_star)  # f(phi_k, theta*) = E[y_{k+1} | F_k]
        # y_{k+1} = tanh(phi_k' theta*) + w_{k+1}
        y_next = x_star + noise[k]
        out_u[k] = u
        out_y[k] = y_next
        out_regret[k] = (x_star - x) ** 2  # (f(phi_k, theta*) - f(phi_k, theta_k))^2
        out_residual[k] = x - target
        out_guarded[k] = guarded
        grad_sq = slope * slope * norm_sq  # |grad f|^2 = h'(z)^2 |phi_k|^2
        out_grad_sq[k] = grad_sq
        # r_k = r_{k-1} + |grad f|^2 and theta_{k+1} = theta_k - mu_k grad f dL/dx(y_{k+1}, f),
        # dL/dx = 2 (x - y): the replay kernel's step
        r, mu_k, finite = sg_update(hyper, theta, aux, work, phi, y_next, x, slope, grad_sq, r)
        out_r[k] = r
        out_gain[k] = mu_k
        if not (finite and math.isfinite(u)):
            return k, DIVERGED
        y2 = y1
        y1 = y0
        y0 = y_next
        u1 = u
    return n, OK


def control_noise(config: ControlConfig, seed: int) -> np.ndarray:
    """The disturbance ``w_1 .. w_n`` of one seed, shared by both algorithms.

    >>> control_noise(ControlConfig(n=3), 0).round(4).tolist()
    [0.0063, -0.0066, 0.032]
    """
    return np.random.default_rng(seed).normal(0.0, config.noise_sd, config.n)


def run_algorithm(config: ControlConfig, algorithm: str, noise: np.ndarray) -> ControlRun:
    """One closed-loop run of ``algorithm`` driven by the disturbance ``noise``.

    Raises:
        DivergenceError: the estimate or the input became non-finite.
    """
    cfg = config.engine_config(algorithm)
    n = noise.shape[0]
    theta_star = np.asarray(config.theta_star, dtype=np.float64)
    theta = np.full(5, config.theta0)
    out = {name: np.empty(n) for name in ("y", "u", "regret", "grad_sq", "r", "gains", "res")}
    out_theta = np.empty((n, 5))
    guarded = np.zeros(n, dtype=np.bool_)
    stop, status = control_loop(
        theta_star,
        theta,
        np.ascontiguousarray(noise, dtype=np.float64),
        float(config.target),
        cfg.hyper,
        float(config.gain_floor),
        cfg.r_initial,
        out["y"],
        out["u"],
        out["regret"],
        out_theta,
        out["grad_sq"],
        out["r"],
        out["gains"],
        out["res"],
        guarded,
    )
    if status != OK:
        raise DivergenceError(
            f"the {algorithm} closed loop diverged at step {stop}: estimate or input not finite",
            case_index=int(stop),
            last_state=None,
        )
    return ControlRun(
        algorithm=algorithm,
        y=out["y"],
        u=out["u"],
        regret=out["regret"],
        theta=out_theta,
        theta_error=np.linalg.norm(out_theta - theta_star, axis=1),
        grad_sq=out["grad_sq"],
        r=out["r"],
        gains=out["gains"],
        residual=out["res"],
        guarded=guarded,
        theta_final=theta,
    )


def simulate_control(config: ControlConfig, seed: int) -> dict[str, ControlRun]:
    """Both algorithms on the same disturbance sequence (common random numbers).

    >>> runs = simulate_control(ControlConfig(n=50), seed=1)
    >>> bool(np.array_equal(runs["proposed"].u[:1], runs["classical"].u[:1]))  # same theta_0
    True
    """
    noise = control_noise(config, seed)
    return {alg: run_algorithm(config, alg, noise) for alg in PAPER_ALGORITHMS}

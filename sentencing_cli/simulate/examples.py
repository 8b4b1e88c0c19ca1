"""Prediction-only streams for the paper's model classes (Examples 1-4) and a feedback-loop stream.

Each generator draws one stream ``(phi_k, y_{k+1})`` with a known ``theta*``, the engine
configuration that fits it, and the optimal predictor ``f(phi_k, theta*)``. :func:`run_example`
replays the *same* stream through the proposed and the classical rule with the engine's
:func:`~sentencing_cli.engine.online.replay` and measures the regret against the true predictor,
``L(f(phi_k, theta*), f(phi_k, theta_k))``, with ``theta_k`` the estimate *before* case ``k``.

Streams (Liu, Zheng, Liu and Guo, Remark 3, Examples 1-4):

``hinge`` (Example 1)
    ``phi ~ N(0, I_3)``, labels ``y = sgn(phi' theta*)``, linear model, squared hinge loss
    ``J_k(theta) = max(0, 1 - y phi' theta)^2``. The paper's ``J_k(theta*) = 0`` holds only when
    ``|phi' theta*| >= 1``, so regressors with a smaller margin are rejected (redrawn); the regret
    is then ``J_k(theta_k) - J_k(theta*) = J_k(theta_k)``.
``saturated`` (Example 2)
    ``phi = [1, N(0, 1), N(0, 1)]``, ``y = clip(phi' theta* + e, L, U)`` with ``e ~ N(0, 1)``,
    ``L = -1``, ``U = 2``; the engine's saturated model with ``sigma = 1``, i.e. the paper's
    ``G(x) = E[clip(x + e, L, U)]``, and the squared loss; regret ``(G(phi' theta*) - G(phi'
    theta_k))^2``.
``logistic`` (Example 3)
    ``phi = [1, N(0, 1), N(0, 1)]``, ``p* = s(phi' theta*)`` with ``s`` the sigmoid. The paper
    writes ``y = s(phi' theta*) + e``, ``e ~ N(0, 1)``, which is not a probability; by default the
    labels are Bernoulli(``p*``) (``labels="bernoulli"``), whose conditional mean is the same
    ``p*``; ``labels="paper"`` uses the literal Gaussian version (the engine's cross-entropy
    gradient ``x - y`` is defined for any real ``y``). Logistic model, cross-entropy loss. The
    paper's ``J_k(theta) = CE(p*, s(phi' theta))`` does not vanish at ``theta*`` (it equals the
    entropy of ``p*``), so the regret reported is its excess over ``theta*``, the Kullback-Leibler
    divergence ``KL(p* || p_k) = CE(p*, p_k) - CE(p*, p*)``.
``quadratic_network`` (Example 4)
    ``phi ~ U[-1, 1]^3``, ``y = sum_i a_i (sum_j b_ij (c_ij' phi)^2)^2 + w``, ``w ~ N(0, 0.1^2)``,
    with ``m1 = m2 = 2`` fixed weights; lifted by :func:`~sentencing_cli.engine.models.kron_lift`
    (twice)
    to ``81`` features ``Phi = (phi (x) phi) (x) (phi (x) phi)`` and
    ``theta* = sum_i a_i theta_i (x) theta_i``, ``theta_i = sum_j b_ij c_ij (x) c_ij``, so that
    ``y = theta*' Phi + w`` is a linear model (squared loss). ``theta*`` is not identifiable here
    (``Phi`` has repeated entries): only ``theta*' Phi`` is.
``feedback``
    A regressor stream from a feedback loop, without persistent excitation:
    ``y_{k+1} = 0.9 y_k + 0.5 u_k + w_{k+1}`` with the fixed feedback ``u_k = -0.6 y_k`` and
    ``w ~ N(0, 0.5^2)``; ``phi_k = [y_k, u_k]`` always lies on one line, so ``theta*`` is not
    identifiable in the orthogonal direction. Linear model, squared loss. The theory covers it:
    the regret still vanishes, ``|theta_k - theta*|`` converges to a non-zero limit.

>>> stream = saturated_stream(500, np.random.default_rng(0))
>>> bool(stream.y.min() >= -1.0 and stream.y.max() <= 2.0)
True
>>> runs = run_example(stream, ExampleSettings())
>>> sorted(runs), runs["proposed"].regret.shape
(['classical', 'proposed'], (500,))
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from sentencing_cli.engine.config import EngineConfig
from sentencing_cli.engine.models import kron_lift
from sentencing_cli.engine.online import oracle_predict, replay
from sentencing_cli.engine.presets import PAPER_ALGORITHMS
from sentencing_cli.engine.state import EngineState
from sentencing_cli.errors import ConfigError
from sentencing_cli.simulate.diagnostics import theorem1_ratio
from sentencing_cli.simulate.presets import EXAMPLES_PRESET

__all__ = [
    "EXAMPLES",
    "ExampleRun",
    "ExampleSettings",
    "ExampleStream",
    "feedback_stream",
    "hinge_stream",
    "logistic_stream",
    "make_stream",
    "network_output",
    "quadratic_network_stream",
    "run_example",
    "saturated_stream",
]

LABELS = ("bernoulli", "paper")


@dataclass(frozen=True)
class ExampleSettings:
    """Hyper-parameters shared by every example (defaults: the paper's control experiment).

    Attributes:
        mu, beta1, beta2, beta3: the proposed rule (``r_0 = beta3``); ``mu`` also for classical.
        r0: the classical rule's ``r_0``.
        theta0: every coordinate of ``theta_0``.
        labels: Example 3's label generator, ``"bernoulli"`` or ``"paper"``.
        checkpoints: how many points of ``|theta_k - theta*|`` to record per run.
    """

    mu: float = EXAMPLES_PRESET["mu"]
    beta1: float = EXAMPLES_PRESET["beta1"]
    beta2: float = EXAMPLES_PRESET["beta2"]
    beta3: float = EXAMPLES_PRESET["beta3"]
    r0: float = EXAMPLES_PRESET["r0"]
    theta0: float = EXAMPLES_PRESET["theta0"]
    labels: str = EXAMPLES_PRESET["labels"]
    checkpoints: int = EXAMPLES_PRESET["checkpoints"]

    def __post_init__(self) -> None:
        if self.labels not in LABELS:
            raise ConfigError(f"unknown label generator {self.labels!r}; choose bernoulli or paper")
        if self.checkpoints < 1:
            raise ConfigError(f"checkpoints must be >= 1, got {self.checkpoints}")
        self.engine_config("linear", "squared", "proposed")  # validates the hyper-parameters

    def engine_config(
        self, model: str, loss: str, rule: str, noise_sd: float = 1.0
    ) -> EngineConfig:
        """The engine configuration of one algorithm on one stream."""
        return EngineConfig(
            model=model,
            loss=loss,
            rule=rule,
            mu=self.mu,
            beta1=self.beta1,
            beta2=self.beta2,
            beta3=self.beta3,
            r0=self.r0,
            theta0=self.theta0,
            noise_sd=noise_sd,
        )

    def to_dict(self) -> dict[str, object]:
        """JSON-ready fields."""
        return asdict(self)


@dataclass(frozen=True)
class ExampleStream:
    """One generated stream.

    Attributes:
        name: the key in :data:`EXAMPLES`.
        title: a human title (figure panels, summary table).
        phi: regressors, shape ``(n, d)``.
        y: observations ``y_{k+1}``, shape ``(n,)``.
        theta_star: the true parameter, shape ``(d,)``.
        model, loss: the engine's model and loss for this stream.
        oracle: ``f(phi_k, theta*)``, shape ``(n,)``.
        regret_kind: ``"squared"`` (``(f* - f)^2``), ``"hinge"`` or ``"kl"``.
        lower, upper: saturation bounds (saturated model only).
    """

    name: str
    title: str
    phi: np.ndarray
    y: np.ndarray
    theta_star: np.ndarray
    model: str
    loss: str
    oracle: np.ndarray
    regret_kind: str
    lower: float | None = None
    upper: float | None = None


@dataclass
class ExampleRun:
    """One algorithm on one stream.

    Attributes:
        algorithm: ``"proposed"`` or ``"classical"``.
        predictions: ``f(phi_k, theta_k)``.
        regret: the regret term per case (see :class:`ExampleStream`).
        grad_sq: ``|grad f(phi_k, theta_k)|^2``.
        r: ``r_k``.
        theorem1: the Theorem-1 ratio per ``n``
            (:func:`~sentencing_cli.simulate.diagnostics.theorem1_ratio`).
        checkpoint_k: the ``n`` at which ``theta_n`` was recorded, shape ``(c,)``.
        theta_error: ``|theta_n - theta*|`` at those ``n``.
    """

    algorithm: str
    predictions: np.ndarray
    regret: np.ndarray
    grad_sq: np.ndarray
    r: np.ndarray
    theorem1: np.ndarray
    checkpoint_k: np.ndarray
    theta_error: np.ndarray


# ---------------------------------------------------------------------------------------------
# generators


def hinge_stream(n: int, rng: np.random.Generator) -> ExampleStream:
    """Example 1: labels ``sgn(phi' theta*)`` with margin ``|phi' theta*| >= 1`` (rejection).

    >>> s = hinge_stream(100, np.random.default_rng(0))
    >>> sorted(set(s.y.tolist())), bool(np.all(np.abs(s.phi @ s.theta_star) >= 1))
    ([-1.0, 1.0], True)
    """
    theta_star = np.array([1.0, -1.0, 0.5])
    rows: list[np.ndarray] = []
    have = 0
    while have < n:
        cand = rng.normal(size=(2 * (n - have) + 16, 3))
        keep = cand[np.abs(cand @ theta_star) >= 1.0]  # margin: J_k(theta*) = 0
        rows.append(keep)
        have += keep.shape[0]
    phi = np.concatenate(rows)[:n]
    y = np.sign(phi @ theta_star)  # y_{k+1} = sgn(phi_k' theta*)
    return ExampleStream(
        "hinge",
        "Example 1: squared hinge",
        phi,
        y,
        theta_star,
        "linear",
        "squared_hinge",
        y.copy(),
        "hinge",
    )


def saturated_stream(n: int, rng: np.random.Generator) -> ExampleStream:
    """Example 2: ``y = clip(phi' theta* + e, L, U)``, ``e ~ N(0, 1)``, ``L = -1``, ``U = 2``.

    >>> s = saturated_stream(5, np.random.default_rng(1))
    >>> s.phi[:, 0].tolist()
    [1.0, 1.0, 1.0, 1.0, 1.0]
    """
    L, U = -1.0, 2.0
    theta_star = np.array([0.5, 1.0, -1.0])
    phi = np.column_stack([np.ones(n), rng.normal(size=(n, 2))])
    e = rng.normal(size=n)
    y = np.clip(phi @ theta_star + e, L, U)  # y_{k+1} = g(phi_k' theta* + e_{k+1})
    cfg = EngineConfig(model="saturated", noise_sd=1.0)
    oracle = oracle_predict(phi, theta_star, cfg, lower=L, upper=U)  # G(phi_k' theta*)
    return ExampleStream(
        "saturated",
        "Example 2: saturated observations",
        phi,
        y,
        theta_star,
        "saturated",
        "squared",
        oracle,
        "squared",
        L,
        U,
    )


def logistic_stream(n: int, rng: np.random.Generator, labels: str = "bernoulli") -> ExampleStream:
    """Example 3: ``p* = s(phi' theta*)``; labels Bernoulli(``p*``) or ``p* + N(0, 1)``.

    >>> s = logistic_stream(50, np.random.default_rng(0))
    >>> sorted(set(s.y.tolist()))
    [0.0, 1.0]
    """
    if labels not in LABELS:
        raise ConfigError(f"unknown label generator {labels!r}; choose bernoulli or paper")
    theta_star = np.array([-0.5, 1.5, -1.0])
    phi = np.column_stack([np.ones(n), rng.normal(size=(n, 2))])
    p = 1.0 / (1.0 + np.exp(-(phi @ theta_star)))  # f(phi_k' theta*), the sigmoid
    # Bernoulli: E[y | F_k] = p*;  paper: the literal y = f(phi' theta*) + e, e ~ N(0, 1)
    bernoulli = labels == "bernoulli"
    y = (rng.random(n) < p).astype(np.float64) if bernoulli else p + rng.normal(size=n)
    return ExampleStream(
        "logistic",
        "Example 3: logistic, cross-entropy",
        phi,
        y,
        theta_star,
        "logistic",
        "cross_entropy",
        p,
        "kl",
    )


#: Example 4's fixed network weights (m1 = 2 outer units, m2 = 2 inner units, d = 3).
NETWORK_A = np.array([1.0, -0.5])
NETWORK_B = np.array([[1.0, 0.5], [-0.8, 1.2]])
NETWORK_C = np.array(
    [
        [[0.6, -0.4, 0.3], [0.2, 0.7, -0.5]],
        [[-0.3, 0.5, 0.8], [0.9, -0.1, 0.4]],
    ]
)


def network_output(phi: np.ndarray) -> np.ndarray:
    """``sum_i a_i (sum_j b_ij (c_ij' phi)^2)^2`` for rows ``phi`` of shape ``(n, 3)``.

    >>> float(network_output(np.zeros((1, 3)))[0])
    0.0
    """
    inner = np.einsum("ijd,nd->nij", NETWORK_C, phi) ** 2  # (c_ij' phi)^2
    hidden = np.einsum("ij,nij->ni", NETWORK_B, inner)  # sum_j b_ij (c_ij' phi)^2
    return (hidden**2) @ NETWORK_A  # sum_i a_i (...)^2


def network_theta_star() -> np.ndarray:
    """``theta* = sum_i a_i theta_i (x) theta_i``, ``theta_i = sum_j b_ij c_ij (x) c_ij``."""
    out = np.zeros(81)
    for i in range(NETWORK_A.size):
        theta_i = sum(NETWORK_B[i, j] * np.kron(NETWORK_C[i, j], NETWORK_C[i, j]) for j in range(2))
        out += NETWORK_A[i] * np.kron(theta_i, theta_i)
    return out


def quadratic_network_stream(n: int, rng: np.random.Generator) -> ExampleStream:
    """Example 4: the quadratic two-layer network as a linear model in ``kron_lift(phi, 2)``.

    >>> s = quadratic_network_stream(10, np.random.default_rng(0))
    >>> s.phi.shape, bool(np.allclose(s.oracle, s.phi @ network_theta_star()))
    ((10, 81), True)
    """
    base = rng.uniform(-1.0, 1.0, size=(n, 3))
    big_phi = kron_lift(base, times=2)  # Phi_k = (phi_k (x) phi_k) (x) (phi_k (x) phi_k)
    theta_star = network_theta_star()
    oracle = big_phi @ theta_star  # theta*' Phi_k = the network's output
    y = network_output(base) + 0.1 * rng.normal(size=n)  # y_{k+1} = network(phi_k) + w_{k+1}
    return ExampleStream(
        "quadratic_network",
        "Example 4: quadratic network (Kronecker lift)",
        big_phi,
        y,
        theta_star,
        "linear",
        "squared",
        oracle,
        "squared",
    )


def feedback_stream(n: int, rng: np.random.Generator) -> ExampleStream:
    """``y_{k+1} = 0.9 y_k + 0.5 u_k + w``, ``u_k = -0.6 y_k``: regressors on one line (no PE).

    >>> s = feedback_stream(20, np.random.default_rng(0))
    >>> bool(np.allclose(s.phi[:, 1], -0.6 * s.phi[:, 0]))
    True
    """
    theta_star = np.array([0.9, 0.5])
    w = 0.5 * rng.normal(size=n)
    phi = np.empty((n, 2))
    y = np.empty(n)
    y_k = 0.0
    for k in range(n):
        u_k = -0.6 * y_k  # fixed feedback law
        phi[k] = (y_k, u_k)
        y_k = 0.9 * y_k + 0.5 * u_k + w[k]  # y_{k+1} = theta*' phi_k + w_{k+1}
        y[k] = y_k
    return ExampleStream(
        "feedback",
        "Feedback loop (no persistent excitation)",
        phi,
        y,
        theta_star,
        "linear",
        "squared",
        phi @ theta_star,
        "squared",
    )


#: Example name -> generator ``(n, rng, settings) -> ExampleStream``, in report order.
EXAMPLES: dict[str, Callable[[int, np.random.Generator, ExampleSettings], ExampleStream]] = {
    "hinge": lambda n, rng, s: hinge_stream(n, rng),
    "saturated": lambda n, rng, s: saturated_stream(n, rng),
    "logistic": lambda n, rng, s: logistic_stream(n, rng, s.labels),
    "quadratic_network": lambda n, rng, s: quadratic_network_stream(n, rng),
    "feedback": lambda n, rng, s: feedback_stream(n, rng),
}


def make_stream(
    name: str, n: int, seed: int, settings: ExampleSettings | None = None
) -> ExampleStream:
    """Generate example ``name`` with ``n`` cases from ``seed`` (each example its own generator).

    >>> make_stream("feedback", 3, 0).phi.shape
    (3, 2)
    """
    if name not in EXAMPLES:
        raise ConfigError(f"unknown example {name!r}; choose from {', '.join(EXAMPLES)}")
    if n < 1:
        raise ConfigError(f"n must be >= 1, got {n}")
    # one independent generator per (seed, example), so selecting examples changes no stream
    rng = np.random.default_rng([seed, list(EXAMPLES).index(name)])
    return EXAMPLES[name](n, rng, settings or ExampleSettings())


# ---------------------------------------------------------------------------------------------
# regret and runs


def regret_terms(stream: ExampleStream, predictions: np.ndarray) -> np.ndarray:
    """``L(f(phi_k, theta*), f(phi_k, theta_k))`` per case, as defined for the stream's kind.

    >>> s = feedback_stream(3, np.random.default_rng(0))
    >>> regret_terms(s, s.oracle).tolist()
    [0.0, 0.0, 0.0]
    """
    x = np.asarray(predictions, dtype=np.float64)
    if stream.regret_kind == "hinge":
        # J_k(theta_k) = max(0, 1 - y_{k+1} phi_k' theta_k)^2  (J_k(theta*) = 0 by the margin)
        return np.maximum(0.0, 1.0 - stream.y * x) ** 2
    if stream.regret_kind == "kl":
        # KL(p* || p_k) = p* log(p*/p_k) + (1 - p*) log((1 - p*)/(1 - p_k))
        p = stream.oracle
        tiny = np.finfo(np.float64).tiny
        q = np.clip(x, tiny, 1.0 - np.finfo(np.float64).epsneg)
        return p * np.log(p / q) + (1.0 - p) * np.log((1.0 - p) / (1.0 - q))
    # (f(phi_k, theta*) - f(phi_k, theta_k))^2
    return (stream.oracle - x) ** 2


def _checkpoints(n: int, count: int) -> np.ndarray:
    return np.unique(np.linspace(1, n, min(count, n)).round().astype(np.int64))


def run_algorithm(stream: ExampleStream, settings: ExampleSettings, algorithm: str) -> ExampleRun:
    """Replay ``stream`` through one rule, in chunks so that ``theta_n`` is seen at checkpoints.

    Chunked replay is bit-identical to one pass (the engine's guarantee).
    """
    cfg = settings.engine_config(stream.model, stream.loss, algorithm)
    state = EngineState.initial(cfg, stream.phi.shape[1])
    n = stream.y.shape[0]
    ends = _checkpoints(n, settings.checkpoints)
    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    errors = np.empty(ends.size)
    start = 0
    for i, end in enumerate(ends):
        res = replay(
            stream.phi[start:end],
            stream.y[start:end],
            state,
            lower=stream.lower,
            upper=stream.upper,
        )
        state = res.state
        parts.append((res.predictions, res.grad_sq, res.r))
        errors[i] = float(np.linalg.norm(state.theta - stream.theta_star))  # |theta_n - theta*|
        start = int(end)
    predictions, grad_sq, r = (np.concatenate(col) for col in zip(*parts, strict=True))
    regret = regret_terms(stream, predictions)
    return ExampleRun(
        algorithm=algorithm,
        predictions=predictions,
        regret=regret,
        grad_sq=grad_sq,
        r=r,
        theorem1=theorem1_ratio(regret, r, grad_sq, settings.beta1, settings.beta2),
        checkpoint_k=ends,
        theta_error=errors,
    )


def run_example(stream: ExampleStream, settings: ExampleSettings) -> dict[str, ExampleRun]:
    """The proposed and the classical rule on the same stream."""
    return {alg: run_algorithm(stream, settings, alg) for alg in PAPER_ALGORITHMS}

"""The one registry of algorithm names: the learners the kernel runs and the references.

Every part of the tool that needs "which algorithms exist" (the CLI's ``--algorithms``, the
pipeline, the report, the sweeps) reads it from here.

Learners (the compiled predict-then-learn kernel, :mod:`sentencing_cli.engine.kernel`), for case
``k`` with ``g_k = grad_theta f(phi_k, theta_k)`` and ``s_k = dL/dx(y_{k+1}, f)``:

``proposed``
    the paper's rule (Liu, Zheng, Liu and Guo, equation (6)):
    ``theta <- theta - mu_k s_k g_k``, ``mu_k = mu / (r_k^b1 log^b2 r_k + |g_k|^2)``.
``classical``
    the standard SG rule, ``mu_k = mu / r_k``.
``nlms``
    the normalised gradient of adaptive filtering, ``mu_k = mu / (eps + |g_k|^2)``.
``adagrad``
    per-coordinate gains ``mu / sqrt(eps + G_{k,j})``, ``G_{k,j} = sum_{i <= k} g_{i,j}^2`` (the
    squared gradient of the *predictor*, as the paper's ``r_k`` accumulates, not of the loss).
``rls``
    recursive least squares with forgetting factor ``lambda`` and ``P_0 = delta I``, in its
    extended form for nonlinear predictors (``g_k`` in place of ``phi_k``): ``O(d^2)`` per case.

References (not learners; they ignore ``phi`` except ``hindsight_ols``, :mod:`.references`):

``mean``, ``median``
    the running mean / exact running median of the targets of past learned cases.
``group_median``
    the running median of past learned cases of the same group (the tier by default), falling
    back to ``median`` for a group's first case.
``hindsight_ols``
    one least-squares fit on the whole table (not an online predictor: the ceiling a linear model
    could reach).

>>> algorithm_code("rls") == RLS, is_learner("rls"), is_learner("median")
(True, True, False)

What runs by default is the paper's two rules,
:data:`sentencing_cli.engine.presets.PAPER_ALGORITHMS`.
"""

from __future__ import annotations

from sentencing_cli.engine.registry import lookup_code

PROPOSED = 0
CLASSICAL = 1
NLMS = 2
ADAGRAD = 3
RLS = 4
MEAN = 5
MEDIAN = 6
GROUP_MEDIAN = 7
HINDSIGHT_OLS = 8

#: Algorithm name -> integer code (the kernel's ``rule``), in the order the report lists them.
ALGORITHMS: dict[str, int] = {
    "proposed": PROPOSED,
    "classical": CLASSICAL,
    "nlms": NLMS,
    "adagrad": ADAGRAD,
    "rls": RLS,
    "mean": MEAN,
    "median": MEDIAN,
    "group_median": GROUP_MEDIAN,
    "hindsight_ols": HINDSIGHT_OLS,
}
#: The algorithms that learn ``theta`` case by case (the compiled kernel).
LEARNERS: tuple[str, ...] = ("proposed", "classical", "nlms", "adagrad", "rls")
#: The references a reader judges the learners by.
REFERENCES: tuple[str, ...] = ("mean", "median", "group_median", "hindsight_ols")
#: References that are not online predictors (they see the whole table before predicting).
NOT_ONLINE: tuple[str, ...] = ("hindsight_ols",)


def algorithm_code(name: str) -> int:
    """The integer code of an algorithm name; ``ValueError`` naming every choice otherwise.

    >>> algorithm_code("median")
    6
    """
    return lookup_code(ALGORITHMS, "algorithm", name)


def is_learner(name: str) -> bool:
    """Whether ``name`` learns ``theta`` in the compiled kernel (else it is a reference)."""
    return name in LEARNERS

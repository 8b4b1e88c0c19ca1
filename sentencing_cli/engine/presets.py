"""The paper's presets: every default value of the engine, in one place.

Plain data, no compiled code: the CLI reads its defaults and help texts from here without
importing numba. :mod:`sentencing_cli.engine.config` documents what each preset is for.

>>> SENTENCING_PRESET["model"], SENTENCING_PRESET["mu"], PAPER_ALGORITHMS
('saturated', 0.3, ('proposed', 'classical'))
"""

from __future__ import annotations

from typing import Any

__all__ = ["LEARNER_DEFAULTS", "PAPER_ALGORITHMS", "PAPER_HYPERPARAMETERS", "SENTENCING_PRESET"]

#: The paper's step-size hyper-parameters (Section 4.1), the defaults of :class:`EngineConfig`.
PAPER_HYPERPARAMETERS: dict[str, float] = {
    "mu": 0.3,
    "beta1": 0.5,
    "beta2": 0.51,
    "beta3": 2.0,
    "r0": 1.0,
    "theta0": 0.0,
}
#: The paper's sentencing configuration (Section 4.1): saturated model, noise ``N(0, 5^2)``.
SENTENCING_PRESET: dict[str, Any] = {"model": "saturated", "noise_sd": 5.0, **PAPER_HYPERPARAMETERS}
#: The paper's two step-size rules: the proposed ``mu / (r^b1 log^b2 r + |g|^2)``, the classical
#: ``mu / r``.
PAPER_ALGORITHMS: tuple[str, ...] = ("proposed", "classical")
#: Defaults of the other learners' hyper-parameters (not the paper's; issue 9): the regulariser
#: ``eps`` of ``nlms`` and ``adagrad``, ``rls``'s forgetting factor ``lambda`` (1: none) and
#: ``P_0 = delta I`` (a vague start).
LEARNER_DEFAULTS: dict[str, float] = {"eps": 1.0, "forgetting": 1.0, "rls_delta": 100.0}

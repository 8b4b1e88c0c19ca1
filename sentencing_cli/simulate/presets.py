"""The simulations' presets: the defaults of the paper's tanh tracking example (Section 4.2)
and of Examples 1-4, in one place.

Plain data, no compiled code, so that the CLI's help shows them without loading numba;
:class:`~sentencing_cli.simulate.control.ControlConfig` and
:class:`~sentencing_cli.simulate.examples.ExampleSettings` take their field defaults from here.

>>> CONTROL_PRESET["beta2"] == 2 / 3, EXAMPLES_PRESET["theta0"]
(True, 0.0)
"""

from __future__ import annotations

from typing import Any

__all__ = ["CONTROL_PRESET", "EXAMPLES_PRESET", "EXAMPLE_NAMES", "STEPS"]

#: Steps (cases) per run of either simulation.
STEPS = 5000

#: The tracking example: target ``y* = 0.5``, noise sd 0.05, ``mu = 0.3``, ``beta = (0.5, 2/3,
#: 2)``, ``theta_0 = 0.01``; the classical rule's ``r_0 = 1``; the safeguard's floor on
#: ``|theta_4|`` (ours, the paper gives none).
CONTROL_PRESET: dict[str, Any] = {
    "n": STEPS,
    "target": 0.5,
    "noise_sd": 0.05,
    "mu": 0.3,
    "beta1": 0.5,
    "beta2": 2.0 / 3.0,
    "beta3": 2.0,
    "r0": 1.0,
    "theta0": 0.01,
    "gain_floor": 1e-3,
}

#: The prediction-only streams, in the order they are run and reported: Examples 1-4 of the
#: paper and a feedback loop without persistent excitation (keys of
#: :data:`sentencing_cli.simulate.examples.EXAMPLES`).
EXAMPLE_NAMES: tuple[str, ...] = ("hinge", "saturated", "logistic", "quadratic_network", "feedback")

#: Examples 1-4: the control experiment's step-size hyper-parameters, ``theta_0 = 0``.
EXAMPLES_PRESET: dict[str, Any] = {
    "mu": 0.3,
    "beta1": 0.5,
    "beta2": 2.0 / 3.0,
    "beta3": 2.0,
    "r0": 1.0,
    "theta0": 0.0,
    "labels": "bernoulli",
    "checkpoints": 200,
}

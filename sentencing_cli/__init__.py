"""sentencing-cli: online sentence prediction with adaptive stochastic-gradient algorithms.

The engine implements the stochastic-gradient (SG) recursion of Liu, Zheng, Liu and Guo,
*Gradient-Based Adaptive Prediction and Control for Nonlinear Dynamical Systems*, equation (6):
predict each case with ``f(phi_k, theta_k)``, then update ``theta`` with the proposed gain
``mu / (r_k^b1 log^b2 r_k + |grad f|^2)`` or the classical ``mu / r_k``.

>>> import numpy as np
>>> import sentencing_cli as sc
>>> phi = np.array([[1.0, 0.0], [1.0, 1.0], [1.0, 2.0]])
>>> y = np.array([1.0, 2.0, 3.0])
>>> result = sc.replay(phi, y, config=sc.EngineConfig(model="linear"))
>>> result.predictions.round(3).tolist()
[0.0, 0.213, 0.876]
"""

from __future__ import annotations

__version__ = "0.1.0"

from sentencing_cli.engine.config import EngineConfig
from sentencing_cli.engine.models import gradient, kron_lift, predict
from sentencing_cli.engine.online import ReplayResult, oracle_predict, replay
from sentencing_cli.engine.state import EngineState
from sentencing_cli.errors import (
    ConfigError,
    DataError,
    DivergenceError,
    SentencingError,
    StateError,
    TheoremWarning,
)

__all__ = [
    "ConfigError",
    "DataError",
    "DivergenceError",
    "EngineConfig",
    "EngineState",
    "ReplayResult",
    "SentencingError",
    "StateError",
    "TheoremWarning",
    "__version__",
    "gradient",
    "kron_lift",
    "oracle_predict",
    "predict",
    "replay",
]

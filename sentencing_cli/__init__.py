"""sentencing-cli: online sentence prediction with adaptive stochastic-gradient algorithms.

The engine implements the stochastic-gradient (SG) recursion of Liu, Zheng, Liu and Guo,
*Gradient-Based Adaptive Prediction and Control for Nonlinear Dynamical Systems*, equation (sgalg):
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

from typing import TYPE_CHECKING, Any

from sentencing_cli.errors import (
    ConfigError,
    DataError,
    DivergenceError,
    SentencingError,
    StateError,
    TheoremWarning,
)

if TYPE_CHECKING:
    from sentencing_cli.engine.config import EngineConfig
    from sentencing_cli.engine.models import gradient, kron_lift, predict
    from sentencing_cli.engine.online import ReplayResult, oracle_predict, replay
    from sentencing_cli.engine.state import EngineState

#: The engine's public names, imported on first use (the engine loads numba, which
#: ``sentencing --help`` or ``sentencing validate`` never need).
_LAZY: dict[str, str] = {
    "EngineConfig": "sentencing_cli.engine.config",
    "gradient": "sentencing_cli.engine.models",
    "kron_lift": "sentencing_cli.engine.models",
    "predict": "sentencing_cli.engine.models",
    "ReplayResult": "sentencing_cli.engine.online",
    "oracle_predict": "sentencing_cli.engine.online",
    "replay": "sentencing_cli.engine.online",
    "EngineState": "sentencing_cli.engine.state",
}


def __getattr__(name: str) -> Any:
    """Import an engine name on first use (PEP 562)."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'sentencing_cli' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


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

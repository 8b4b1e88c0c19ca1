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

from typing import TYPE_CHECKING, Any

# The public API, by the module that defines each name. Imported on first use (PEP 562), so that
# ``import sentencing_cli`` and the CLI's ``--help`` do not load numba, pyarrow or matplotlib.
_API: dict[str, str] = {
    "EngineConfig": "sentencing_cli.engine.config",
    "EngineState": "sentencing_cli.engine.state",
    "OnlineRegressor": "sentencing_cli.engine.estimator",
    "ReplayResult": "sentencing_cli.engine.online",
    "oracle_predict": "sentencing_cli.engine.online",
    "replay": "sentencing_cli.engine.online",
    "gradient": "sentencing_cli.engine.models",
    "kron_lift": "sentencing_cli.engine.models",
    "predict": "sentencing_cli.engine.models",
}

from sentencing_cli.engine.codegen import (  # noqa: E402  (standard library only)
    pin_blas_core,
    pin_numba_target,
    quiet_blas_threads,
)

# One machine code for every x86-64-v3 CPU, so that a replay gives the same bits on every machine
# (engine/codegen.py); set before anything imports numba, and BLAS's kernels before numpy loads it.
pin_numba_target()
pin_blas_core()
quiet_blas_threads()  # (OpenBLAS's idle threads sleep instead of spinning: the same bits)

from sentencing_cli.errors import (  # noqa: E402  (light: no third-party imports)
    ConfigError,
    DataError,
    DivergenceError,
    SentencingError,
    StateError,
    TheoremWarning,
)

if TYPE_CHECKING:
    from sentencing_cli.engine.config import EngineConfig
    from sentencing_cli.engine.estimator import OnlineRegressor
    from sentencing_cli.engine.models import gradient, kron_lift, predict
    from sentencing_cli.engine.online import ReplayResult, oracle_predict, replay
    from sentencing_cli.engine.state import EngineState


def __getattr__(name: str) -> Any:
    if name in _API:
        import importlib

        value = getattr(importlib.import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'sentencing_cli' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))


__all__ = [
    "ConfigError",
    "DataError",
    "DivergenceError",
    "EngineConfig",
    "EngineState",
    "OnlineRegressor",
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

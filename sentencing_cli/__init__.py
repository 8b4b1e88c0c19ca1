"""sentencing-cli: online sentence prediction with adaptive stochastic-gradient algorithms.

The engine implements the stochastic-gradient (SG) recursion of Liu, Zheng, Liu and Guo,
*Gradient-Based Adaptive Prediction and Control for Nonlinear Dynamical Systems*, equation (sgalg).
"""

from __future__ import annotations

__version__ = "0.1.0"

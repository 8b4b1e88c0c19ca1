"""A plain-Python reference implementation of the SG recursion (for tests and benchmarks only).

It follows equation (6) of Liu, Zheng, Liu and Guo line by line, and the other learners'
textbook formulas, with Python floats and lists
and no numba, so that the compiled kernel can be checked against it (to ~1e-12) and its speed
compared with it. The scalar formulas (links, losses, gains) are the same functions the kernel
compiles, run here as plain Python through numba's ``py_func``; they are checked on their own
against finite differences in the tests.

>>> import numpy as np
>>> from sentencing_cli.engine.config import EngineConfig
>>> out = reference_replay([[1.0, 0.0], [0.0, 1.0]], [1.0, 2.0], EngineConfig(), [0.0, 0.0], 2.0, 0)
>>> out["predictions"]
[0.0, 0.0]
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from sentencing_cli.engine.config import EngineConfig
from sentencing_cli.engine.losses import loss_value, update_scale
from sentencing_cli.engine.models import link
from sentencing_cli.engine.stepsize import gain

# (with NUMBA_DISABLE_JIT=1, as the mutation runs use, they are plain functions already)
_link = getattr(link, "py_func", link)
_loss_value = getattr(loss_value, "py_func", loss_value)
_update_scale = getattr(update_scale, "py_func", update_scale)
_gain = getattr(gain, "py_func", gain)


def reference_replay(
    phi: Sequence[Sequence[float]],
    y: Sequence[float],
    config: EngineConfig,
    theta: Sequence[float],
    r: float,
    k: int,
    lower: Sequence[float] | None = None,
    upper: Sequence[float] | None = None,
    learn: Sequence[bool] | None = None,
    offset: Sequence[float] | None = None,
    aux: Sequence[Any] | None = None,
) -> dict[str, Any]:
    """Replay cases one by one: predict, then update. Returns plain lists and the final state.

    Every learner of :mod:`sentencing_cli.engine.algorithms`: ``aux`` is ``adagrad``'s ``G``
    (default zeros) or ``rls``'s ``P`` as a list of rows (default ``rls_delta * I``); the final
    one is returned as ``"aux"``.
    """
    model, loss, rule = config.codes
    name = config.rule
    theta = [float(t) for t in theta]
    d = len(theta)
    if name == "adagrad":
        G = [0.0] * d if aux is None else [float(v) for v in aux]
    if name == "rls":
        P = (
            [[config.rls_delta * (a == b) for b in range(d)] for a in range(d)]
            if aux is None
            else [[float(v) for v in row] for row in aux]
        )
    n = len(phi)
    lower = [-math.inf] * n if lower is None else [float(v) for v in lower]
    upper = [math.inf] * n if upper is None else [float(v) for v in upper]
    learn = [not math.isnan(float(v)) for v in y] if learn is None else list(learn)
    offset = [0.0] * n if offset is None else [float(v) for v in offset]
    preds, losses, grad_sqs, gains, rs = [], [], [], [], []
    for i in range(n):
        row = [float(v) for v in phi[i]]
        z = offset[i] + sum(p * t for p, t in zip(row, theta, strict=True))  # o_k + phi_k' theta_k
        x, slope = _link(model, z, lower[i], upper[i], config.noise_sd)  # f = h(z), h'(z)
        g = [slope * p for p in row]  # grad_theta f(phi_k, theta_k) = h'(z) phi_k
        g2 = sum(v * v for v in g)
        preds.append(x)
        grad_sqs.append(g2)
        if learn[i]:
            yi = float(y[i])
            losses.append(_loss_value(loss, yi, x, z, config.loss_param))
            r = r + g2  # r_k = r_{k-1} + |grad f|^2
            # dL/dx * h'(z), so that  mu_k * grad f * dL/dx = mu_k * (dL/dx h'(z)) * phi_k
            s = _update_scale(loss, model, yi, x, slope, config.loss_param)
            if name == "adagrad":
                # G_j += g_j^2;  theta_j -= mu / sqrt(eps + G_j) * s * phi_j
                G = [Gj + gj * gj for Gj, gj in zip(G, g, strict=True)]
                step = [config.mu / math.sqrt(config.eps + Gj) for Gj in G]
                theta = [t - m * s * p for t, m, p in zip(theta, step, row, strict=True)]
                mu_k = sum(step) / d
            elif name == "rls":
                # K = P g / (lambda + g'Pg);  theta -= (1/2) dL/dx K;  P = (P - K g'P) / lambda
                Pg = [sum(P[a][b] * g[b] for b in range(d)) for a in range(d)]
                denom = config.forgetting + sum(g[a] * Pg[a] for a in range(d))
                K = [v / denom for v in Pg]
                dldx = s / slope if slope != 0.0 else 0.0
                theta = [t - 0.5 * dldx * Kj for t, Kj in zip(theta, K, strict=True)]
                P = [
                    [(P[a][b] - K[a] * Pg[b]) / config.forgetting for b in range(d)]
                    for a in range(d)
                ]
                mu_k = 1.0 / denom
            else:
                mu_k = _gain(rule, r, g2, config.mu, config.beta1, config.beta2, config.eps)
                theta = [t - mu_k * s * p for t, p in zip(theta, row, strict=True)]
            k += 1
        else:
            losses.append(math.nan)
            mu_k = 0.0
        gains.append(mu_k)
        rs.append(r)
    return {
        "predictions": preds,
        "losses": losses,
        "grad_sq": grad_sqs,
        "gains": gains,
        "r": rs,
        "theta": theta,
        "r_final": r,
        "k": k,
        "aux": G if name == "adagrad" else (P if name == "rls" else None),
    }

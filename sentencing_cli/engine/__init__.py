"""The numerical core: the paper's models, losses and step-size rules, compiled and plain.

Nothing here imports from the other subpackages; everything else builds on it.

* :mod:`~sentencing_cli.engine.models`: predictors ``f(phi, theta) = h(o + phi' theta)`` and their
  slopes (linear, saturated, logistic, tanh, ReLU; the lifted quadratic network).
* :mod:`~sentencing_cli.engine.losses`: losses ``L(y, x)`` and ``dL/dx``.
* :mod:`~sentencing_cli.engine.algorithms`: the one registry of algorithm names (learners and
  references) and their codes.
* :mod:`~sentencing_cli.engine.stepsize`: the proposed gain ``mu / (r^b1 log^b2 r + |g|^2)``,
  the classical ``mu / r`` and nlms ``mu / (eps + |g|^2)``.
* :mod:`~sentencing_cli.engine.config`: :class:`EngineConfig`, its checks, the paper's presets.
* :mod:`~sentencing_cli.engine.state`: :class:`EngineState`, JSON round trips.
* :mod:`~sentencing_cli.engine.kernel`: the compiled predict-then-learn loop.
* :mod:`~sentencing_cli.engine.codegen`: the CPU numba compiles for (x86-64-v3 where it runs).
* :mod:`~sentencing_cli.engine.online`: :func:`replay` and :func:`oracle_predict` on arrays.
* :mod:`~sentencing_cli.engine.reference`: the same recursion in plain Python, for tests.
* :mod:`~sentencing_cli.engine.references`: the running mean, median, group median and the
  hindsight least-squares fit a learner is judged by.
* :mod:`~sentencing_cli.engine.estimator`: :class:`OnlineRegressor`, scikit-learn's and River's
  interfaces over any algorithm.
"""

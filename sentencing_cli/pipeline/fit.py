"""``fit``: learn from a table without per-case output and save the final states as a model file
(:mod:`sentencing_cli.pipeline.fitted`), which a later ``fit`` can resume on newer cases.

Fitting a table in two parts, the second resumed from the first, equals one pass bit for bit.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from sentencing_cli.data.limits import DEFAULT_BATCH_SIZE
from sentencing_cli.engine.config import EngineConfig, engine_configs
from sentencing_cli.errors import ConfigError, DataError, StateError
from sentencing_cli.io.atomic import check_absent, output_lock, write_text
from sentencing_cli.io.progress import progress
from sentencing_cli.pipeline.replay import (
    ReplayCounts,
    _featurised,
    _featuriser,
    _open,
    _with_meta,
    hindsight_pass,
    initial_states,
    replay_batches,
)

__all__ = ["fit", "fit_unlocked"]


def fit(
    cases: str | Path, out: str | Path, configs: dict[str, EngineConfig] | None = None, **kw: Any
) -> dict[str, Any]:
    """:func:`fit_unlocked` while holding the lock of ``out`` (one writer per model file)."""
    with output_lock(out):
        return fit_unlocked(cases, out, configs, **kw)


def fit_unlocked(
    cases: str | Path,
    out: str | Path,
    configs: dict[str, EngineConfig] | None = None,
    *,
    resume: str | Path | None = None,
    features: str | Path | None = None,
    allow_older: bool = False,
    batch_size: int = DEFAULT_BATCH_SIZE,
    force: bool = False,
    show_progress: bool = False,
    encoding: str | None = None,
) -> dict[str, Any]:
    """Replay a table without keeping per-case output and save the final states as a model file.

    With ``resume``, start from an earlier model instead of ``theta_0`` (its configuration,
    featuriser vocabulary, feature spec and states): a model file from ``fit``, a replay's
    ``state_<algorithm>.json`` or a replay folder
    (:func:`~sentencing_cli.pipeline.fitted.load_model`); ``features``, if given, must describe
    the same features. Cases dated before the model's last case (or on the same
    date with a ``case_id`` not after it) are refused unless ``allow_older``. Fitting a table in
    two parts, the second resumed from the first, equals fitting it in one pass, bit for bit.

    Returns:
        A summary dict (algorithms, rows, final k, r and coefficients by name).
    """
    from sentencing_cli.data.features import parse_feature_spec, spec_difference
    from sentencing_cli.pipeline.fitted import FittedModel, load_model

    if not Path(cases).exists():
        raise DataError(f"{cases}: no such file")
    previous: FittedModel | None = None
    if resume is not None:
        previous = load_model(resume)
    check_absent(out, force)
    saved = previous.feature_spec if previous is not None else None
    spec_arg: Any = features
    if features is None and saved is not None:
        try:
            spec_arg = parse_feature_spec(saved)
        except DataError as exc:
            raise StateError(f"{resume}: the saved feature spec is unusable ({exc})") from None
    spec, stream = _open(cases, spec_arg, batch_size, encoding)
    if features is not None and saved is not None:
        diff = spec_difference(spec, saved)
        if diff is not None:
            raise StateError(f"{features}: not the feature spec {resume} was fitted with ({diff})")
    counts = ReplayCounts()
    if previous is not None:
        if configs is not None and configs != previous.configs:
            raise ConfigError(
                f"{resume}: the resumed model's configuration differs from the one given;"
                " drop the engine options when resuming"
            )
        try:
            feat = _featuriser(spec, previous.featuriser, stream.path)
        except (KeyError, TypeError, ValueError) as exc:
            raise StateError(f"{resume}: featuriser state does not fit this spec ({exc})") from None
        states = previous.states
        if any(s.dim != feat.dim for s in states.values()):
            raise StateError(
                f"{resume}: the model has {next(iter(states.values())).dim} coefficients"
                f" but this feature spec gives {feat.dim}"
            )
    else:
        feat = _featuriser(spec, source=stream.path)
        states = initial_states(configs or engine_configs(), feat.dim, list(feat.names))

    def ordered(batches: Iterable[Any]) -> Iterable[Any]:
        first = True
        for batch in batches:
            if first and previous is not None and not allow_older and len(batch.y):
                _check_newer(batch, previous, cases)
            first = False
            yield batch

    states = hindsight_pass(cases, features, batch_size, states)
    with progress(stream.n_rows, show_progress, "fitting") as bar:
        states = replay_batches(ordered(_featurised(stream, feat, counts, bar)), states)
    if counts.read == 0:
        raise DataError(f"{cases}: the table has no cases")
    states = _with_meta(states, feat, counts, stream.source_sha256)
    prev_rows = previous.n_cases if previous is not None else 0
    model = FittedModel(
        states=states,
        featuriser=feat.to_dict(),
        last_judgment_date=counts.last_date,
        last_case_id=counts.last_case_id,
        n_cases=prev_rows + counts.read,
        sources=[*(previous.sources if previous else []), stream.source_sha256],
    )
    write_text(out, model.to_json(), force=force)
    return {
        "model": str(out),
        "resumed_from": None if resume is None else str(resume),
        "rows": counts.to_dict(),
        "algorithms": {
            a: {"k": s.k, "n_seen": s.n_seen, "r": s.r, "coefficients": s.coefficients()}
            for a, s in states.items()
        },
    }


def _check_newer(batch: Any, previous: Any, cases: str | Path) -> None:
    if batch.judgment_date is None:  # a table without dates: its file order is the replay order
        return
    date = str(np.asarray(batch.judgment_date).astype("datetime64[D]")[0])
    case_id = str(batch.case_id[0])
    last_date, last_id = previous.last_judgment_date, previous.last_case_id
    if last_date is None:
        return
    if getattr(batch, "ids_are_rows", False):  # row numbers restart in every file: dates only
        if date < last_date:
            raise DataError(
                f"{cases}: the first case ({date}) is dated before the model's last case"
                f" ({last_date}); resume only on newer cases, or pass --allow-older"
            )
        return
    if (date, case_id) <= (last_date, last_id or ""):
        raise DataError(
            f"{cases}: case {case_id} ({date}) is not after the model's last case"
            f" {last_id} ({last_date}); resume only on newer cases, or pass --allow-older"
        )

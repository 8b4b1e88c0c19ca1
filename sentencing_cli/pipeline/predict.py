"""``predict``: apply a fitted model to new cases, without learning from them.

What is accepted as the model (:func:`~sentencing_cli.pipeline.fitted.load_model`): a model file
written by ``sentencing fit``, one ``state_<algorithm>.json`` of a replay folder, or the replay
folder itself. The featuriser is restored from the model exactly as the fit left it (the same
feature layout, categorical vocabulary, bounds and offset, from the feature spec saved with it)
and is then frozen: a level of a categorical column that the fit never met takes the slot it would
have taken next (the first free slot, whose coefficient no case has moved from ``theta_0``, or
``<other>`` once the slots are full), and is counted in the summary. Every case is predicted from
the same ``theta``: the predictions do not depend on the order of the cases or on each other.

Each prediction is the one the replay would have made for that case next,
``f(phi_k, theta) = h(o_k + phi_k' theta)``; for the saturated model this is the mean
``G(z) = E[clip(z + sigma Z, L_k, U_k)]`` with ``z = o_k + phi_k' theta`` and ``Z ~ N(0, 1)``.
With ``interval = c`` the central ``c`` interval of that predictive distribution is added: since
``clip`` is non-decreasing, the ``p``-quantile of ``clip(z + sigma Z, L, U)`` is
``clip(z + sigma Phi^{-1}(p), L, U)``, taken at ``p = (1 - c) / 2`` and ``(1 + c) / 2``. (This is
the noise of the model alone, with ``theta`` taken as known; the uncertainty of ``theta`` itself is
not included.)

>>> import numpy as np
>>> low, high = central_interval(np.array([10.0]), 5.0, 0.8, np.array([6.0]), np.array([36.0]))
>>> float(low[0]), round(float(high[0]), 4)  # 10 -/+ 5 * 1.2816, the low end clipped at L = 6
(6.0, 16.4078)
"""

from __future__ import annotations

from pathlib import Path
from statistics import NormalDist
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from sentencing_cli.data.limits import DEFAULT_BATCH_SIZE
from sentencing_cli.errors import ConfigError, DataError, StateError
from sentencing_cli.io.atomic import check_absent, output_lock, staged_file
from sentencing_cli.io.progress import progress

__all__ = ["OUTPUT_FORMATS", "central_interval", "predict_cases"]

#: Output file suffix -> format.
OUTPUT_FORMATS = {".parquet": "parquet", ".csv": "csv"}
#: The columns a table of new cases must have (no outcome is needed).
PREDICT_REQUIRED = ("case_id",)


def central_interval(
    z: np.ndarray, sigma: float, level: float, lower: np.ndarray, upper: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The central ``level`` interval of ``clip(z + sigma Z, L, U)``, ``Z ~ N(0, 1)``:
    ``clip(z -/+ sigma Phi^{-1}((1 + level) / 2), L, U)``.

    >>> lo, hi = central_interval(np.array([40.0]), 2.0, 0.5, np.array([36.0]), np.array([120.0]))
    >>> round(float(lo[0]), 4), round(float(hi[0]), 4)  # 40 -/+ 2 * 0.6745
    (38.651, 41.349)
    """
    half = sigma * NormalDist().inv_cdf(0.5 + level / 2.0)
    return np.clip(z - half, lower, upper), np.clip(z + half, lower, upper)


def _spec_for(model: Any, features: str | Path | None, model_path: str | Path) -> Any:
    from sentencing_cli.data.features import load_feature_spec, parse_feature_spec, spec_difference

    saved = model.feature_spec
    if features is not None:
        spec = load_feature_spec(features)
        diff = None if saved is None else spec_difference(spec, saved)
        if diff is not None:
            raise StateError(
                f"{features}: not the feature spec {model_path} was fitted with ({diff})"
            )
        return spec
    if saved is None:
        return load_feature_spec(None)
    try:
        return parse_feature_spec(saved)
    except DataError as exc:
        raise StateError(f"{model_path}: the saved feature spec is unusable ({exc})") from None


def missing_columns(spec: Any, mapping: dict[str, str], bounds_used: bool = True) -> list[str]:
    """The canonical columns the spec's features, bounds and offset read that ``mapping`` (the
    table's columns) lacks. Bounds fall back to the Article 234 tier, so the tier's columns are
    needed only when a bound column is absent and the bounds are used (by the saturated model or
    the ``"lower"`` offset).

    >>> from sentencing_cli.data.features import FeatureSpec
    >>> spec = FeatureSpec(flags=("surrender",), offset="lower")
    >>> missing_columns(spec, {"case_id": "id", "statutory_min_months": "a"})
    ['surrender', 'victims_serious', 'victims_dead', 'disability_grade', 'cruel_means']
    """
    from sentencing_cli.data.features import TIER_COLUMNS, feature_columns

    needed = feature_columns(spec)
    lo = spec.bounds[0] or "statutory_min_months"
    hi = spec.bounds[1] or "statutory_max_months"
    if bounds_used and (lo not in mapping or hi not in mapping):
        needed += [c for c in TIER_COLUMNS if c not in needed]
    if spec.offset not in (None, "lower") and spec.offset not in needed:
        needed.append(spec.offset)
    return [c for c in needed if c not in mapping]


def predict_cases(
    model_path: str | Path,
    cases: str | Path,
    out: str | Path,
    *,
    interval: float | None = None,
    features: str | Path | None = None,
    batch_size: int = DEFAULT_BATCH_SIZE,
    force: bool = False,
    show_progress: bool = False,
    encoding: str | None = None,
) -> dict[str, Any]:
    """Predict every case of ``cases`` with the model at ``model_path`` and write ``out``.

    ``out`` is ``.parquet`` or ``.csv``: one row per case in replay order (judgment date, then
    ``case_id``; ``row`` is the source row), with ``case_id``, ``row``, ``judgment_date``,
    ``tier``, ``province``, the bounds ``lower`` and ``upper``, ``sentence_months`` when the
    table has it, then ``pred_<algorithm>`` per algorithm of the model and, with ``interval``,
    ``pred_<algorithm>_low`` and ``pred_<algorithm>_high``.

    Checked in this order, before anything is written: the table exists, the model loads, the
    interval is usable (``0 < interval < 1``, saturated model), the output is new (or
    ``force``), the table has every column the model's features read (one line naming all that
    are missing), then the table is validated.

    Returns:
        A summary dict (cases, algorithms, levels never seen by the fit, the interval level).
    """
    from sentencing_cli.data.columns import resolve_columns, separator_problem
    from sentencing_cli.data.features import Featuriser, with_encoding
    from sentencing_cli.data.readers import source_columns
    from sentencing_cli.data.sniff import detect_format
    from sentencing_cli.data.stream import read_cases
    from sentencing_cli.engine.models import predict as model_predict
    from sentencing_cli.pipeline.fitted import load_model

    cases_path, out_path = Path(cases), Path(out)
    if not cases_path.exists():
        raise DataError(f"{cases}: no such file")
    if cases_path.is_dir():
        raise DataError(f"{cases}: is a folder, expected a case table (.csv, .parquet, .jsonl)")
    model = load_model(model_path)
    if "generic_version" in model.featuriser:
        raise StateError(
            f"{model_path}: fitted under a generic spec; `sentencing predict` applies sentencing"
            " models (article234 specs) only, for now"
        )
    fmt = OUTPUT_FORMATS.get(out_path.suffix.lower())
    if fmt is None:
        raise ConfigError(f"{out}: the output must end in .parquet or .csv")
    if interval is not None:
        if not 0.0 < interval < 1.0:
            raise ConfigError(f"--interval must be strictly between 0 and 1, got {interval:g}")
        others = sorted({c.model for c in model.configs.values()} - {"saturated"})
        if others:
            raise ConfigError(
                f"--interval needs the saturated model; {model_path} uses {', '.join(others)}"
            )
    check_absent(out_path, force)
    spec = with_encoding(_spec_for(model, features, model_path), encoding)
    try:
        feat = Featuriser.from_dict(model.featuriser, spec)
    except (KeyError, TypeError, ValueError) as exc:
        raise StateError(
            f"{model_path}: the featuriser does not fit the feature spec ({exc})"
        ) from None
    dims = {s.dim for s in model.states.values()}
    if dims != {feat.dim}:
        raise StateError(
            f"{model_path}: the model has {min(dims)} coefficients but its feature spec gives"
            f" {feat.dim}"
        )
    mapping, _ = resolve_columns(
        source_columns(cases_path, spec.encoding), spec, str(cases), required=PREDICT_REQUIRED
    )
    saturated = any(c.model == "saturated" for c in model.configs.values())
    missing = missing_columns(spec, mapping, saturated or spec.offset == "lower")
    if missing and detect_format(cases_path) == "csv":
        wrong = separator_problem(str(cases), source_columns(cases_path, spec.encoding))
        if wrong is not None:  # (a table separated by semicolons or tabs: say that instead)
            raise DataError(str(wrong))
    if missing:
        raise DataError(
            f"{cases}: the model's features need column{'s' if len(missing) > 1 else ''}"
            f" {', '.join(missing)}, which the table does not have (add"
            f" {'them' if len(missing) > 1 else 'it'}; empty cells are read as 0 or no)"
        )
    stream = read_cases(cases_path, spec, batch_size=batch_size, required=PREDICT_REQUIRED)
    with_y = "sentence_months" in mapping
    algorithms = list(model.states)
    n = 0
    last = model.last_judgment_date
    not_after = 0
    means = dict.fromkeys(algorithms, 0.0)
    with (
        output_lock(out_path),  # (one writer; a missing folder is created, as for `fit --out`)
        staged_file(out_path, force=force) as tmp,
        progress(stream.n_rows, show_progress, "predicting") as bar,
    ):
        writer: Any = None
        try:
            for table in stream:
                batch = feat.transform(table, grow=False)
                cols: dict[str, Any] = {
                    "case_id": _strings(batch.case_id),
                    "row": pa.array(batch.row, pa.int64()),
                    "judgment_date": table.column("judgment_date"),
                    "tier": _strings(batch.tier),
                    "province": table.column("province"),
                    "lower": pa.array(batch.lower, pa.float64()),
                    "upper": pa.array(batch.upper, pa.float64()),
                }
                if with_y:
                    cols["sentence_months"] = table.column("sentence_months")
                offset = batch.offset if batch.offset is not None else 0.0
                for a, st in model.states.items():
                    cfg = st.config
                    pred = np.asarray(
                        model_predict(
                            batch.phi,
                            st.theta,
                            cfg.model,
                            lower=batch.lower,
                            upper=batch.upper,
                            sigma=cfg.noise_sd,
                            offset=offset,
                        ),
                        np.float64,
                    ).reshape(-1)
                    cols[f"pred_{a}"] = pa.array(pred, pa.float64())
                    means[a] += float(pred.sum())
                    if interval is not None:
                        z = batch.phi @ st.theta + offset
                        low, high = central_interval(
                            z, cfg.noise_sd, interval, batch.lower, batch.upper
                        )
                        cols[f"pred_{a}_low"] = pa.array(low, pa.float64())
                        cols[f"pred_{a}_high"] = pa.array(high, pa.float64())
                out_table = pa.table(cols)
                if writer is None:
                    writer = _writer(tmp, fmt, out_table.schema, interval)
                writer.write_table(out_table)
                n += len(batch)
                if last is not None:
                    days = np.asarray(batch.judgment_date).astype("datetime64[D]")
                    valid = ~np.isnat(days)
                    not_after += int((days[valid] <= np.datetime64(last, "D")).sum())
                bar.advance(len(batch))
        finally:
            if writer is not None:
                writer.close()
        if n == 0:
            raise DataError(f"{cases}: the table has no cases")
    unseen = {c: sorted(v) for c, v in sorted(feat.unseen.items())}
    return {
        "model": str(model_path),
        "cases": str(cases),
        "out": str(out),
        "predicted": n,
        "algorithms": {a: {"mean_prediction": means[a] / n} for a in algorithms},
        "interval": interval,
        "unseen_levels": unseen,
        "not_after_model": not_after if last is not None else None,
        "model_last_judgment_date": last,
    }


def _strings(values: Any) -> pa.Array:
    """A text column of a featurised batch (an Arrow array, a dictionary array or a numpy
    object array) as a plain Arrow string array."""
    if isinstance(values, pa.ChunkedArray):
        values = values.combine_chunks()
    if isinstance(values, pa.Array):
        if pa.types.is_dictionary(values.type):
            values = values.cast(pa.string())
        return values.cast(pa.string())
    return pa.array(np.asarray(values, dtype=object), pa.string())


def _writer(tmp: Path, fmt: str, schema: pa.Schema, interval: float | None) -> Any:
    meta = {"sentencing_cli": "predict v1"}
    if interval is not None:
        meta["interval"] = repr(interval)
    schema = schema.with_metadata(meta)
    if fmt == "parquet":
        return _CastingWriter(
            pq.ParquetWriter(tmp, schema, compression="zstd", version="2.6"), schema
        )
    return _CastingWriter(pacsv.CSVWriter(tmp, schema), schema)


class _CastingWriter:
    """Writes every batch with the first batch's schema (its metadata included)."""

    def __init__(self, writer: Any, schema: pa.Schema) -> None:
        self._writer = writer
        self._schema = schema

    def write_table(self, table: pa.Table) -> None:
        self._writer.write_table(table.cast(self._schema))

    def close(self) -> None:
        self._writer.close()

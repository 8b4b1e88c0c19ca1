"""Replaying a case table through the SG algorithms, case by case, and saving what happened.

The pipeline, one record batch at a time (memory does not grow with the number of cases):

1. :func:`~sentencing_cli.data.stream.read_cases` yields canonical batches in replay order
   (``judgment_date`` ascending, ties by ``case_id``);
2. one causal :class:`~sentencing_cli.data.features.Featuriser` turns each batch into ``phi``, ``y``
   and the saturation bounds ``L_k, U_k``;
3. every algorithm (by default the proposed and the classical step size, Liu, Zheng, Liu and Guo,
   equation (6)) replays the *same* batch from its own state, predicting each case before
   learning from it; the states are carried over to the next batch (chunked replay equals one
   pass bit for bit, see :func:`sentencing_cli.engine.online.replay`);
4. a :class:`PredictionWriter` appends the batch's rows to ``predictions.parquet``.

:func:`replay_to_dir` writes ``predictions.parquet``, ``state_<algorithm>.json`` and
``manifest.json`` into a folder (their names: :mod:`sentencing_cli.io.runfolder`);
:func:`sentencing_cli.pipeline.fit.fit` keeps only the final states, as one model file.

The loop itself, :func:`replay_batches`, accepts any iterable of featurised batches (objects with
the fields of :class:`~sentencing_cli.data.features.CaseBatch`):

>>> import numpy as np
>>> from types import SimpleNamespace
>>> b = SimpleNamespace(
...     phi=np.ones((3, 1)),
...     y=np.array([10.0, np.nan, 12.0]),
...     lower=np.ones(3),
...     upper=np.full(3, 36.0),
...     learn=np.array([True, False, True]),
... )
>>> from sentencing_cli.engine.config import engine_configs
>>> states = initial_states(engine_configs(("proposed", "classical"), model="linear"), 1)
>>> preds = []
>>> states = replay_batches([b], states, sink=lambda batch, p: preds.append(p))
>>> preds[0]["proposed"].round(3).tolist(), states["proposed"].k, states["classical"].n_seen
([0.0, 2.13, 2.13], 2, 3)
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import platform
import shlex
from collections.abc import Callable, Generator, Iterable, Iterator
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from sentencing_cli import __version__
from sentencing_cli.data.limits import DEFAULT_BATCH_SIZE
from sentencing_cli.data.schema import NO_TERM_TYPES
from sentencing_cli.engine.config import EngineConfig
from sentencing_cli.engine.online import replay
from sentencing_cli.engine.references import GroupCodes
from sentencing_cli.engine.state import EngineState
from sentencing_cli.errors import DataError, DivergenceError
from sentencing_cli.io.atomic import StagedDir, check_absent, write_text
from sentencing_cli.io.background import Behind, ahead
from sentencing_cli.io.jsonio import write_json
from sentencing_cli.io.progress import phase, progress
from sentencing_cli.io.runfolder import (
    FLAG_PREFIX,
    MANIFEST,
    MANIFEST_FORMAT,
    MANIFEST_VERSION,
    PREDICTIONS,
    REFERENCES,
    REPLAY_OWNS,
    REPORT_OWNS,
    replay_outputs,
    state_file,
)
from sentencing_cli.pipeline.rowgroups import RowGroupWriter

__all__ = [
    "BatchLike",
    "PredictionWriter",
    "ReplayCounts",
    "carried_flags",
    "dependency_versions",
    "initial_states",
    "replay_batches",
    "replay_to_dir",
]


#: A finite prediction larger in magnitude than this multiple of the largest ``|y|`` seen so far
#: (at least 1) stops the replay as a divergence does: no sentence model predicts a million times
#: the longest term it has seen, and such values (1e246 months with ``--model linear --mu 1e9``)
#: would only turn every metric into noise. It never triggers on the bundled sample with any of
#: the five models in the paper's configuration.
ABSURD_PREDICTION_FACTOR = 1e6


class BatchLike(Protocol):
    """The fields of a featurised batch the replay uses (see ``features.CaseBatch``)."""

    phi: np.ndarray
    y: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    learn: np.ndarray


def initial_states(
    configs: dict[str, EngineConfig], dim: int, feature_names: list[str] | None = None
) -> dict[str, EngineState]:
    """The states before any case (``theta_0 = config.theta0``, ``r_0``) for each algorithm."""
    return {a: EngineState.initial(c, dim, feature_names=feature_names) for a, c in configs.items()}


def replay_batches(
    batches: Iterable[BatchLike],
    states: dict[str, EngineState],
    *,
    sink: Callable[[Any, dict[str, np.ndarray]], None] | None = None,
) -> dict[str, EngineState]:
    """Replay featurised batches through every algorithm side by side; return the final states.

    Each algorithm sees the same batches in the same order and carries its own state from one
    batch to the next. ``sink(batch, predictions)`` is called after each batch with the
    predictions made *before* each case was learned from, by algorithm. The input states are
    not modified.

    Raises:
        DivergenceError: an algorithm's prediction or estimate became non-finite, or a
            prediction exceeded :data:`ABSURD_PREDICTION_FACTOR` times the largest ``|y|`` seen
            (the message names the case counted from the start of the stream, and the input row
            and case id when the batch carries them).
    """
    states = dict(states)
    y_max = 1.0
    for batch in batches:
        preds: dict[str, np.ndarray] = {}
        with np.errstate(invalid="ignore"):
            scale = np.fmax.accumulate(np.fmax(np.abs(np.asarray(batch.y, np.float64)), y_max))
        for name, state in states.items():
            try:
                res = _replay_one(batch, state)
            except DivergenceError as exc:
                raise _at_row(exc, batch, exc.case_index - state.n_seen, name) from None
            absurd = ~(np.abs(res.predictions) <= ABSURD_PREDICTION_FACTOR * scale)
            if absurd.any():
                i = int(np.flatnonzero(absurd)[0])
                last = state if i == 0 else _replay_one(batch, state, i).state
                exc = DivergenceError(
                    f"the recursion diverged at case {state.n_seen + i} (0-based, in replay"
                    f" order): prediction {res.predictions[i]:.3g} is more than"
                    f" {ABSURD_PREDICTION_FACTOR:g} times the largest |y| seen ({scale[i]:g});"
                    f" last state after {last.n_seen} cases (k = {last.k}, r = {last.r:.6g},"
                    f" max |theta| = {np.abs(last.theta).max():.6g})",
                    case_index=state.n_seen + i,
                    last_state=last,
                )
                raise _at_row(exc, batch, i, name)
            preds[name] = res.predictions
            states[name] = res.state
        if len(scale):
            y_max = float(scale[-1])
        if sink is not None:
            sink(batch, preds)
    return states


def _replay_one(batch: BatchLike, state: EngineState, stop: int | None = None) -> Any:
    """One algorithm over one batch (its first ``stop`` cases, when given)."""
    cut = slice(None, stop)

    def part(values: Any) -> Any:
        if isinstance(values, GroupCodes) or (isinstance(values, np.ndarray) and values.ndim):
            return values[cut]
        return values

    return replay(
        batch.phi[cut],
        batch.y[cut],
        state,
        lower=part(batch.lower),
        upper=part(batch.upper),
        learn=part(batch.learn),
        offset=part(getattr(batch, "offset", None)),
        groups=part(batch_groups(batch)) if state.config.rule == "group_median" else None,
    )


def batch_groups(batch: Any) -> np.ndarray | GroupCodes | None:
    """The groups of ``group_median``: a batch's declared ``group`` column, else its tier (as
    codes when the batch holds it dictionary-encoded, as a ``CaseBatch`` does: no labels
    hashed case by case)."""
    groups = getattr(batch, "group", None)
    if groups is not None:
        return groups
    coded = batch.codes("tier") if hasattr(batch, "codes") else None
    return GroupCodes(*coded) if coded is not None else getattr(batch, "tier", None)


def fit_hindsight(
    batches: Iterable[BatchLike], states: dict[str, EngineState]
) -> dict[str, EngineState]:
    """``states`` with every unfitted ``hindsight_ols`` state fitted on all the ``batches``.

    The least-squares fit needs the whole table before its first prediction: this is the pass
    over the table that makes it a hindsight reference (not an online predictor).
    """
    from sentencing_cli.engine.online import fitted_ols_state
    from sentencing_cli.engine.references import NormalEquations

    todo = [a for a, s in states.items() if _unfitted_ols(s)]
    if not todo:
        return states
    ne = NormalEquations(next(iter(states.values())).dim)
    # (NormalEquations sums phi'phi on one BLAS thread itself: engine/references.py)
    for batch in batches:
        off = getattr(batch, "offset", None)
        if getattr(batch, "phi_learned_only", False):  # (phi: the learned rows, already packed)
            learn = np.asarray(batch.learn, np.bool_)
            y = np.asarray(batch.y, np.float64)[learn]
            o = 0.0 if off is None else np.broadcast_to(np.asarray(off, np.float64), learn.shape)
            ne.add(batch.phi, y, np.ones(y.shape[0], np.bool_), o if off is None else o[learn])
        else:
            ne.add(batch.phi, batch.y, batch.learn, 0.0 if off is None else off)
    theta = ne.solve()
    return {a: fitted_ols_state(s, theta) if a in todo else s for a, s in states.items()}


def _with_group(batches: Iterable[Any], column: str) -> Iterable[Any]:
    """A generic table's batches with ``group`` (what ``group_median`` groups by) set to the
    declared ``[report] group`` column."""
    for batch in batches:
        batch.group = batch.by.get(column)
        yield batch


def _unfitted_ols(state: EngineState) -> bool:
    return state.config.rule == "hindsight_ols" and not state.aux.get("fitted")


def hindsight_pass(
    cases: str | Path, features: str | Path | None, batch_size: int, states: dict[str, EngineState]
) -> dict[str, EngineState]:
    """Fit ``hindsight_ols`` (if asked for) in a first pass over the table, its own featuriser."""
    if not any(_unfitted_ols(s) for s in states.values()):
        return states
    spec, stream = _open(cases, features, batch_size)
    feat = _featuriser(spec, source=stream.path)
    return fit_hindsight((feat.transform(t) for t in stream), states)


def _at_row(exc: DivergenceError, batch: Any, i: int, algorithm: str) -> DivergenceError:
    """``exc`` with the input row and case id of the ``i``-th case of ``batch`` (when known)."""
    where = [f"algorithm {algorithm}"]
    rows, ids = getattr(batch, "row", None), getattr(batch, "case_id", None)
    if rows is not None and 0 <= i < len(rows):
        where.insert(0, f"input row {int(rows[i])}")
    if ids is not None and 0 <= i < len(ids):
        where.insert(1 if len(where) > 1 else 0, f"case_id {ids[i]}")
    return DivergenceError(f"{exc} [{', '.join(where)}]", exc.case_index, exc.last_state)


# ------------------------------------------------------------------------------ predictions
#: Derived flags of the built-in profile not carried as circumstances: the tier is a column.
_TIER_FLAGS = ("tier_serious", "tier_grave")


def carried_flags(spec: Any, names: list[str]) -> dict[str, int]:
    """The 0/1 flags of a feature spec that ``predictions.parquet`` carries, with their column
    in ``phi`` (``names``: the featuriser's feature names): every ``[features] flags`` entry,
    except the built-in profile's tier flags (the ``tier`` column says the same).

    >>> from sentencing_cli.data.features import FeatureSpec
    >>> carried_flags(
    ...     FeatureSpec(flags=("tier_grave", "surrender")), ["intercept", "tier_grave", "surrender"]
    ... )
    {'surrender': 2}
    """
    generic = getattr(spec, "profile", "") == "generic"
    return {f: names.index(f) for f in spec.flags if generic or f not in _TIER_FLAGS}


class PredictionWriter(RowGroupWriter):
    """Appends batches to ``predictions.parquet`` (created on the first batch), in row groups of
    :data:`~sentencing_cli.pipeline.rowgroups.PREDICTION_ROW_GROUP` rows (the last one shorter)
    whatever the batch size.

    Columns, in replay order: ``case_id``, ``judgment_date``, ``year``, ``row`` (1-based source
    row), ``y`` (months; null without a month term), ``sentence_type``, ``tier``, ``province``,
    ``learned``, one boolean ``flag:<name>`` per circumstance flag of ``flags`` (the value that
    entered ``phi``: an empty cell is not set), then ``pred_<algorithm>`` per algorithm and
    ``pred_oracle`` when the input carries the generator's ground truth. Fixed writer options
    and no timestamp anywhere, so the same input and configuration give a byte-identical file.

    ``flags``: flag name -> its column in ``phi`` (:func:`carried_flags`).
    """

    def __init__(
        self, path: str | Path, algorithms: Iterable[str], flags: dict[str, int] | None = None
    ) -> None:
        super().__init__(path)
        self.algorithms = tuple(algorithms)
        self.flags = dict(flags or {})
        self._schema: pa.Schema | None = None

    def _make_schema(self, with_oracle: bool) -> pa.Schema:
        fields = [
            pa.field("case_id", pa.string(), nullable=False),
            pa.field("judgment_date", pa.date32(), nullable=False),
            pa.field("year", pa.int32(), nullable=False),
            pa.field("row", pa.int64()),
            pa.field("y", pa.float64()),
            pa.field("sentence_type", pa.string()),
            pa.field("tier", pa.string()),
            pa.field("province", pa.string()),
            pa.field("learned", pa.bool_(), nullable=False),
            *(pa.field(FLAG_PREFIX + f, pa.bool_(), nullable=False) for f in self.flags),
            *(pa.field(f"pred_{a}", pa.float64(), nullable=False) for a in self.algorithms),
        ]
        if with_oracle:
            fields.append(pa.field("pred_oracle", pa.float64()))
        return pa.schema(fields, metadata={"sentencing_cli": "predictions v1"})

    def write(self, batch: Any, preds: dict[str, np.ndarray]) -> None:
        """Append one batch (a ``CaseBatch``) and its predictions by algorithm."""
        n = len(batch.y)
        oracle = getattr(batch, "oracle", None)
        if self._writer is None:
            self._schema = self._make_schema(oracle is not None)
            self._writer = pq.ParquetWriter(
                self.path,
                self._schema,
                compression="zstd",
                compression_level=3,
                use_dictionary=["sentence_type", "tier", "province"],
                write_statistics=True,
                version="2.6",
            )
        assert self._schema is not None
        dates = np.asarray(batch.judgment_date).astype("datetime64[D]")
        years = dates.astype("datetime64[Y]").astype(np.int64) + 1970

        def text(name: str) -> pa.Array:
            if hasattr(batch, "arrow"):  # a CaseBatch keeps its text columns in Arrow
                return batch.arrow(name)
            values = getattr(batch, name, None)
            if values is None:
                return pa.nulls(n, pa.string())
            arr = np.asarray(values, dtype=object)
            try:  # strings and None (the featuriser's output): converted without a Python loop
                return pa.array(arr, pa.string(), from_pandas=True)
            except (pa.ArrowInvalid, pa.ArrowTypeError):
                return pa.array([None if v is None else str(v) for v in arr], pa.string())

        cols: dict[str, pa.Array] = {
            "case_id": text("case_id"),
            "judgment_date": pa.array(dates, pa.date32()),
            "year": pa.array(years.astype(np.int32), pa.int32()),
            "row": pa.array(np.asarray(getattr(batch, "row", np.zeros(n)), np.int64)),
            "y": pa.array(np.asarray(batch.y, np.float64), pa.float64(), from_pandas=True),
            "sentence_type": text("sentence_type"),
            "tier": text("tier"),
            "province": text("province"),
            "learned": pa.array(np.asarray(batch.learn, np.bool_)),
        }
        # 0/1 in phi, as the model saw it: a flag that is a boolean column as it is (empty cells
        # False) is that column (``CaseBatch.flag_columns``: about 4 ms less per batch than
        # reading phi's flag columns and packing them); the others in one gather from phi
        given: dict[str, pa.Array] = getattr(batch, "flag_columns", None) or {}
        rest = {f: j for f, j in self.flags.items() if f not in given}
        if rest:
            at = list(rest.values())
            if at == list(range(at[0], at[0] + len(at))):  # adjacent (the bundled spec's): a
                block = batch.phi[:n, at[0] : at[-1] + 1]  # view, 2 ms less per batch than a gather
            else:
                block = batch.phi[:n, at]
            set_ = np.ascontiguousarray((block != 0.0).T)
            given = {**given, **{f: pa.array(v) for f, v in zip(rest, set_, strict=True)}}
        for f in self.flags:
            cols[FLAG_PREFIX + f] = given[f]
        for a in self.algorithms:
            cols[f"pred_{a}"] = pa.array(np.asarray(preds[a], np.float64))
        if "pred_oracle" in self._schema.names:
            values = np.full(n, np.nan) if oracle is None else np.asarray(oracle, np.float64)
            cols["pred_oracle"] = pa.array(values, pa.float64(), from_pandas=True)
        self._append(pa.Table.from_pydict(cols, schema=self._schema))


class ReferenceWriter(PredictionWriter):
    """Appends the references' predictions to ``references.parquet``: one ``pred_<reference>``
    column each, the rows of ``predictions.parquet`` in the same order and row groups (so that
    the file of the algorithms is exactly what it would be without the references).

    ``transform`` is a generic table's target transform: the references learn on the model's
    scale like the algorithms, and are written back on the table's own scale like them.
    """

    def __init__(
        self, path: str | Path, algorithms: Iterable[str], transform: str = "none"
    ) -> None:
        super().__init__(path, algorithms)
        self.transform = transform

    def _make_schema(self, with_oracle: bool) -> pa.Schema:
        fields = [pa.field(f"pred_{a}", pa.float64(), nullable=False) for a in self.algorithms]
        return pa.schema(fields, metadata={"sentencing_cli": "references v1"})

    def write(self, batch: Any, preds: dict[str, np.ndarray]) -> None:
        """Append one batch's predictions by reference."""
        if self._writer is None:
            self._schema = self._make_schema(False)
            self._writer = pq.ParquetWriter(
                self.path, self._schema, compression="zstd", compression_level=3,
                write_statistics=True, version="2.6",
            )  # fmt: skip
        if self.transform != "none":
            from sentencing_cli.data.generic import inverse_target

            preds = {a: inverse_target(np.asarray(preds[a]), self.transform) for a in preds}
        cols = {f"pred_{a}": pa.array(np.asarray(preds[a], np.float64)) for a in self.algorithms}
        self._append(pa.Table.from_pydict(cols, schema=self._schema))


# ------------------------------------------------------------------------------ counting
@dataclass
class ReplayCounts:
    """Row counts of one replay (all cases in the input are replayed: none is dropped)."""

    read: int = 0
    learned: int = 0
    scored: int = 0
    not_learned: dict[str, int] = field(default_factory=dict)
    first_date: str | None = None
    last_date: str | None = None
    last_case_id: str | None = None
    with_oracle: bool = False
    outside_bounds: int = 0

    def add(self, batch: Any) -> None:
        """Count one featurised batch."""
        n = len(batch.y)
        if n == 0:
            return
        learn = np.asarray(batch.learn, np.bool_)
        self.read += n
        self.learned += int(learn.sum())
        y = np.asarray(batch.y, np.float64)
        with np.errstate(invalid="ignore"):
            outside = (y < np.asarray(batch.lower)) | (y > np.asarray(batch.upper))
        self.outside_bounds += int(outside.sum())
        self.scored += int((np.asarray(getattr(batch, "y_original", batch.y)) > 0).sum())
        if hasattr(batch, "arrow"):  # a CaseBatch: count from its Arrow column, no object array
            st = batch.arrow("sentence_type").filter(pa.array(~learn))
            types = st.dictionary_encode()
            counts = np.bincount(
                pc.fill_null(types.indices, len(types.dictionary)).to_numpy(zero_copy_only=False),
                minlength=len(types.dictionary) + 1,
            )
            levels = [*types.dictionary.to_pylist(), None]
            for t, c in zip(levels, counts.tolist(), strict=True):
                if c:
                    reason = t if t in NO_TERM_TYPES else "no_month_term"
                    self.not_learned[reason] = self.not_learned.get(reason, 0) + c
            last_id = batch.arrow("case_id")[n - 1].as_py()
        else:
            st = getattr(batch, "sentence_type", None)
            types = np.asarray(st, dtype=object) if st is not None else np.full(n, None, object)
            for t in types[~learn]:
                reason = (
                    t if t in NO_TERM_TYPES else ("empty_target" if st is None else "no_month_term")
                )
                self.not_learned[reason] = self.not_learned.get(reason, 0) + 1
            last_id = batch.case_id[-1]
        if batch.judgment_date is not None:  # (a generic table may have no dates)
            dates = np.asarray(batch.judgment_date).astype("datetime64[D]")
            if self.first_date is None:
                self.first_date = str(dates[0])
            self.last_date = str(dates[-1])
        self.last_case_id = str(last_id)
        self.with_oracle = self.with_oracle or getattr(batch, "oracle", None) is not None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: read, replayed, learned from, not learned from (by reason), scored."""
        return {
            "read": self.read,
            "replayed": self.read,
            "learned_from": self.learned,
            "not_learned_from": dict(sorted(self.not_learned.items())),
            "scored_by_criterion": self.scored,
            "excluded_from_criterion": self.read - self.scored,
            "first_judgment_date": self.first_date,
            "last_judgment_date": self.last_date,
        }


def dependency_versions() -> dict[str, str]:
    """Versions of Python, sentencing-cli and its runtime dependencies."""
    out = {"python": platform.python_version(), "sentencing-cli": __version__}
    for dist in ("numpy", "pandas", "pyarrow", "numba", "matplotlib", "typer", "rich"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:  # pragma: no cover
            out[dist] = "not installed"
    return out


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


# ------------------------------------------------------------------------------ drivers
def _check_input(cases: str | Path) -> None:
    """A missing table or a folder in its place: one line naming the path as given."""
    path = Path(cases)
    if not path.exists():
        raise DataError(f"{cases}: no such file")
    if path.is_dir():
        raise DataError(f"{cases}: is a folder, expected a case table (.csv, .parquet, .jsonl)")


def _open(
    cases: str | Path,
    features: Any,
    batch_size: int,
    encoding: str | None = None,
    keys_later: bool = False,
) -> tuple[Any, Any]:
    """The feature spec (a path, None for the default, or a ``FeatureSpec`` already read; with
    ``encoding`` as its source encoding when given) and the case stream (``keys_later``: see
    :func:`~sentencing_cli.data.stream.read_cases`)."""
    from sentencing_cli.data.stream import read_cases

    path = Path(cases)
    _check_input(cases)
    spec = _spec(features, encoding)
    if getattr(spec, "profile", "article234") == "generic":
        from sentencing_cli.data.generic import read_generic

        with phase(f"checking {cases}"):
            return spec, read_generic(path, spec, batch_size=batch_size)
    try:
        # sniffing and hashing the file, then (unless keys_later) the key scan, which reads the
        # whole table once
        with phase(f"checking {cases}"):
            return spec, read_cases(path, spec, batch_size=batch_size, keys_later=keys_later)
    except DataError as exc:
        if ": missing required column" not in str(exc):
            raise
        hint = (
            f"; for a table of another kind write a generic spec:"
            f" `sentencing init {shlex.quote(str(cases))} --target COLUMN` (docs/tables.md)"
        )
        raise DataError(f"{exc}{hint}") from None


def _featuriser(
    spec: Any, saved: dict[str, Any] | None = None, source: str | Path | None = None
) -> Any:
    """The featuriser of a spec's profile, fresh or restored from its saved state; ``source``,
    the table it will featurise, is the file a generic featuriser's errors name."""
    from sentencing_cli.data.features import Featuriser
    from sentencing_cli.data.generic import GenericFeaturiser
    from sentencing_cli.data.sniff import csv_lines

    if getattr(spec, "profile", "") != "generic":
        return Featuriser(spec) if saved is None else Featuriser.from_dict(saved, spec)
    feat = GenericFeaturiser(spec) if saved is None else GenericFeaturiser.from_dict(saved, spec)
    if source is not None:
        feat.source = str(source)
        feat.lines = csv_lines(source, spec.encoding)  # (reads nothing unless asked for a line)
    return feat


def _featurised(stream: Iterable[Any], feat: Any, counts: ReplayCounts, bar: Any) -> Iterable[Any]:
    buffer = None  # phi of each batch is replayed, then dropped: one buffer serves them all
    for table in stream:
        batch = feat.transform(table, out=buffer)
        buffer = batch.phi if buffer is None else buffer
        counts.add(batch)
        yield batch
        bar.advance(len(batch.y))


#: Batches featurised ahead of the kernels, and batches the writing thread may lag behind them
#: (each batch's ``phi`` is 65,536 x ``dim`` doubles, 37 MB by default: see ``_featurised_ahead``).
READ_AHEAD = 1
WRITE_BEHIND = 1
#: Bytes of what the fit's featuriser derived (27 bytes a case, ``_kept_known``) kept in memory
#: before its spill moves to a file: little, so that the peak memory stays what it was.
KNOWN_IN_MEMORY = 4 * 2**20
#: ``phi`` buffers of the hindsight fit's pass: one being filled, one waiting, one being summed
#: (the featuriser fills batch ``i + 3`` only once the fit has taken batch ``i + 1``).
FIT_RING = 3


def _in_ring(
    feat: Any, tables: Iterable[Any], size: int, learned_only: bool = False
) -> Iterator[Any]:
    """Each of ``tables`` featurised, its ``phi`` filled into a ring of ``size`` buffers (the
    ``i``-th batch's into buffer ``i % size``): the caller must be done with a batch's ``phi``
    ``size - 1`` batches later. An item may be a pair ``(table, known)``: the table and what
    a featuriser derived from it before (``Featuriser.transform``'s ``known``). With
    ``learned_only`` (the built-in featuriser's ``transform``), ``phi`` may hold the learned
    rows only (for the hindsight fit).
    Fresh 37 MB arrays would be paged in by the kernel, batch after
    batch (a buffer above glibc's 32 MB threshold is mapped anew on every allocation).

    >>> from sentencing_cli.data.features import Featuriser, FeatureSpec
    >>> import pyarrow as pa
    >>> from sentencing_cli.data.coerce import coerce_batch
    >>> raw = pa.table(
    ...     {
    ...         "case_id": ["a", "b"],
    ...         "judgment_date": ["2020-01-01", "2020-01-02"],
    ...         "sentence_months": ["10", "12"],
    ...         "victims_minor": ["1", "2"],
    ...     }
    ... )
    >>> t, _ = coerce_batch(raw, np.array([1, 2]), {c: c for c in raw.column_names}, "x.csv")
    >>> feat = Featuriser(FeatureSpec(numeric=("victims_minor",)))
    >>> b = list(_in_ring(feat, [t.slice(0, 1), t.slice(1, 1), t.slice(0, 1)], 2))
    >>> [x.phi.tolist() for x in b]  # (read before the ring refills a buffer: one at a time)
    [[[1.0, 1.0]], [[1.0, 2.0]], [[1.0, 1.0]]]
    >>> np.shares_memory(b[0].phi, b[2].phi), np.shares_memory(b[0].phi, b[1].phi)
    (True, False)
    """
    ring: list[np.ndarray] = []
    try:
        for i, item in enumerate(tables):
            buffer = ring[i % size] if len(ring) == size else None
            if isinstance(item, tuple):  # (a table and what a featuriser derived from it)
                batch = feat.transform(item[0], out=buffer, known=item[1])
            elif learned_only:
                batch = feat.transform(item, out=buffer, learned_only=True)
            else:
                batch = feat.transform(item, out=buffer)
            if len(ring) < size:
                ring.append(batch.phi)
            yield batch
    finally:  # a generator given (another stage's thread, io/background.py) stops with this one
        if isinstance(tables, Generator):
            tables.close()


def _featurised_ahead(
    tables: Iterable[Any],
    feat: Any,
    counts: ReplayCounts,
    bar: Any,
    depth: int = READ_AHEAD,
    behind: int = WRITE_BEHIND,
) -> Iterator[Any]:
    """:func:`_featurised`, with the reading, checking and featurising of each batch done in a
    background thread, up to ``depth`` batches ahead of the replay (the same batches, in the
    same order: :func:`~sentencing_cli.io.background.ahead`).

    ``phi`` is filled into a ring of ``depth + behind + 3`` buffers, so that no buffer is
    refilled while its batch may still be read: one being filled, ``depth`` waiting, one being
    replayed, and ``behind + 1`` handed to a writer that is at most ``behind`` batches behind
    (a :class:`~sentencing_cli.io.background.Behind` of that depth; the writer may read ``phi``,
    e.g. the flag columns).
    """
    featurised = ahead(_in_ring(feat, tables, depth + behind + 3), depth, "sentencing-read")
    with contextlib.closing(featurised) as feed:
        for batch in feed:
            counts.add(batch)
            yield batch
            bar.advance(len(batch.y))


def _with_meta(
    states: dict[str, EngineState], feat: Any, counts: ReplayCounts, sha: str
) -> dict[str, EngineState]:
    out = {}
    for name, st in states.items():
        st = st.copy()
        st.feature_names = list(feat.names)
        st.meta.update(
            {
                "featuriser": feat.to_dict(),
                "last_judgment_date": counts.last_date,
                "last_case_id": counts.last_case_id,
                "source_sha256": sha,
            }
        )
        out[name] = st
    return out


def replay_to_dir(
    cases: str | Path,
    out_dir: str | Path,
    configs: dict[str, EngineConfig],
    *,
    features: str | Path | None = None,
    batch_size: int = DEFAULT_BATCH_SIZE,
    force: bool = False,
    show_progress: bool = False,
    staged: bool = True,
    encoding: str | None = None,
    references: bool = True,
) -> dict[str, Any]:
    """Replay a case table through each algorithm and write the replay folder.

    With ``references`` (the default) the references of
    :data:`sentencing_cli.engine.algorithms.REFERENCES` not among ``configs`` are replayed too,
    side by side, so that the report can rank the algorithms against them: their predictions are
    ``pred_<reference>`` columns, no state file is written for them, and the manifest lists them
    under ``config.references``. ``hindsight_ols`` costs one more pass over the table (its fit).

    Writes ``predictions.parquet``, ``state_<algorithm>.json`` and ``manifest.json`` into
    ``out_dir``. With ``staged`` (the default) everything is written into a staging folder first
    and moved into ``out_dir`` at the end (:class:`~sentencing_cli.io.atomic.StagedDir`), so an
    interrupted replay leaves ``out_dir`` as it was; ``staged=False`` writes straight into
    ``out_dir`` (for a caller that stages itself, as ``sentencing run`` does). ``encoding``: the
    text encoding of a CSV or JSON Lines table (default: the feature spec's, UTF-8).

    Returns:
        The manifest (a dict).

    Raises:
        DataError: the table or the feature spec is unusable.
        OutputExistsError: an output exists and ``force`` is false.
        DivergenceError: an algorithm diverged (nothing is written then).
    """
    started = _now()
    outputs = replay_outputs(configs, references=references)
    _check_input(cases)  # an input problem is reported before any output problem
    if staged:
        owns = (*REPLAY_OWNS, *REPORT_OWNS)
        with StagedDir(out_dir, outputs, force=force, owns=owns) as stage:
            manifest = _replay_into(
                cases, stage.path, configs, features, batch_size, show_progress, started,
                encoding, references,
            )  # fmt: skip
        return manifest
    target = Path(out_dir)
    for rel in outputs:
        check_absent(target / rel, force)
    target.mkdir(parents=True, exist_ok=True)  # (the staged path creates it too)
    return _replay_into(
        cases,
        target,
        configs,
        features,
        batch_size,
        show_progress,
        started,
        encoding,
        references,
    )


def _replay_into(
    cases: str | Path,
    folder: Path,
    configs: dict[str, EngineConfig],
    features: str | Path | None,
    batch_size: int,
    show_progress: bool,
    started: str,
    encoding: str | None = None,
    references: bool = True,
) -> dict[str, Any]:
    from sentencing_cli.data.stream import KeysFirstError

    spec = _spec(features, encoding)
    # (not a generic table: it is often out of replay order, and a fit's pass that finds so at
    # the end has read it in vain; at 10 M cases of benchmarks/bench_generic.py's table, out of
    # order on one date, the replay took 105 s that way against 53 s before; its key columns
    # alone take about 5 s to read first)
    if getattr(spec, "profile", "") != "generic" and _fits(configs, references):
        # The fit's pass learns nothing: it follows the keys as it reads (no key scan first).
        # A table it cannot take that way (out of order, a repeated id, any error) is read
        # again the ordinary way, which reports what it reports.
        try:
            return _replay_opened(
                cases, folder, configs, spec, batch_size, show_progress, started, references,
                keys_later=True,
            )  # fmt: skip
        except KeysFirstError:
            pass
    return _replay_opened(
        cases, folder, configs, spec, batch_size, show_progress, started, references
    )


def _spec(features: Any, encoding: str | None) -> Any:
    """The feature spec: a path, None for the default, or a spec already read (a
    ``FeatureSpec`` or a generic one); with ``encoding`` as its source encoding when given."""
    from sentencing_cli.data.features import load_feature_spec, with_encoding

    read = features is not None and not isinstance(features, str | Path)  # (a generic one too)
    spec = features if read else load_feature_spec(features)
    return with_encoding(spec, encoding)


def _fits(configs: dict[str, EngineConfig], references: bool) -> bool:
    """Whether a replay of the built-in profile fits ``hindsight_ols`` first."""
    from sentencing_cli.engine.config import reference_configs

    refs = reference_configs(configs) if references else {}
    return any(c.rule == "hindsight_ols" for c in (*configs.values(), *refs.values()))


def _replay_opened(
    cases: str | Path,
    folder: Path,
    configs: dict[str, EngineConfig],
    spec: Any,
    batch_size: int,
    show_progress: bool,
    started: str,
    references: bool,
    keys_later: bool = False,
) -> dict[str, Any]:
    from sentencing_cli.data.stream import KeysFirstError
    from sentencing_cli.engine.config import reference_configs

    spec, stream = _open(cases, spec, batch_size, keys_later=keys_later)
    if hasattr(stream, "spill_folder"):  # a generic table out of order spills its buckets here
        stream.spill_folder = folder
    feat = _featuriser(spec, source=stream.path)
    generic = getattr(spec, "profile", "") == "generic"
    # The references are replayed beside the algorithms, on the same batches. Not with delayed
    # labels (their predictions would need the event stream's snapshots too); on a generic table
    # group_median needs a declared `[report] group` column.
    delayed = generic and spec.predict_at is not None
    ref_configs = reference_configs(configs) if references and not delayed else {}
    group_column = getattr(spec, "report_group", None) if generic else None
    if generic and group_column is None:
        ref_configs.pop("group_median", None)
    states = initial_states({**configs, **ref_configs}, feat.dim, list(feat.names))
    if keys_later and not any(_unfitted_ols(s) for s in states.values()):
        raise KeysFirstError  # (only a pass that learns nothing may read before the keys)
    with contextlib.ExitStack() as stack:
        tables: Iterable[Any] = stream
        if any(_unfitted_ols(s) for s in states.values()):
            states, tables = _fit_first(stream, spec, folder, states, show_progress, stack)
        return _replay_pass(
            cases, folder, configs, ref_configs, spec, stream, tables, feat, states,
            batch_size, show_progress, started,
        )  # fmt: skip


def _fit_first(
    stream: Any,
    spec: Any,
    folder: Path,
    states: dict[str, EngineState],
    show_progress: bool,
    stack: contextlib.ExitStack,
) -> tuple[dict[str, EngineState], Iterable[Any]]:
    """Fit ``hindsight_ols`` in a first pass over the checked batches; return the fitted states
    and the batches again, for the replay.

    The table is read and checked once: the stream's batches (either profile's) are kept in a
    :class:`~sentencing_cli.data.spill.BatchSpill` in ``folder`` as they pass and read back
    from it, once (its file is removed as soon as the replay has read its last batch, and is
    gone when ``stack`` closes): at 2 M cases of ``benchmarks/bench_generic.py``'s table,
    writing the spill cost 0.27 s and reading it back 0.06 s, where reading, coercing and
    checking the Parquet file again cost 0.91 s (``benchmarks/RESULTS.md``). The fit featurises
    with a featuriser of its own, so the replay's featuriser starts fresh, as it would without
    the fit.
    """
    from sentencing_cli.data.features import Featuriser
    from sentencing_cli.data.spill import BatchSpill

    spill = stack.enter_context(BatchSpill(folder, read_once=True))
    again: Iterable[Any] = spill
    feat = _featuriser(spec, source=stream.path)
    # three stages, each in a thread of its own: read and check; spill and featurise (into a
    # ring of FIT_RING buffers: the fit holds no row of a batch's phi after its turn) and, for
    # the built-in profile, spill what the featuriser derived (see _kept_known); the fit's sums,
    # in this one. (The spill is written beside the featuriser, not in the checking thread, the
    # busiest of the pass.) The threads are stopped (`feed` closed, which closes the stage
    # before it) before the spills are closed, whatever happens.
    checked = ahead(stream, 1, "sentencing-check")
    builtin = type(feat) is Featuriser  # (not a generic table's: GenericFeaturiser's differ)
    kept = _spilled(checked, spill, _replay_columns(spec) if builtin else None)
    batches: Iterator[Any] = _in_ring(feat, kept, FIT_RING, builtin)
    if builtin:
        derived = stack.enter_context(
            BatchSpill(folder, memory_limit=KNOWN_IN_MEMORY, read_once=True)
        )
        levels: list[dict[str, list[str]]] = []
        batches = _kept_known(batches, feat, derived, levels)
        again = _with_known(spill, derived, levels)
    featurised = ahead(batches, 1, "sentencing-featurise")
    with (
        progress(stream.n_rows, show_progress, "fitting hindsight_ols") as bar,
        contextlib.closing(featurised) as feed,
    ):

        def counted() -> Iterator[Any]:
            for batch in feed:
                yield batch
                bar.advance(len(batch.y))

        states = fit_hindsight(counted(), states)
    return states, again


def _spilled(
    tables: Iterator[Any], spill: Any, columns: Callable[[Any], list[str]] | None = None
) -> Iterator[Any]:
    """``spill.keep(tables, columns)``, closing ``tables`` (another stage's thread) when
    stopped."""
    try:
        yield from spill.keep(tables, columns)
    finally:
        if isinstance(tables, Generator):
            tables.close()


def _replay_columns(spec: Any) -> Callable[[Any], list[str]]:
    """The columns of a canonical batch (built-in profile) that the replay's featuriser reads
    when it is given what the fit's featuriser derived (``transform(known=...)``): the keys and
    text columns the outputs carry, the features' columns, the oracle and an offset column. The
    targets, bounds and the columns no feature reads are not spilled (a quarter of the bytes
    of the bundled spec's batches)."""
    from sentencing_cli.data.features import ORACLE_COLUMN, feature_columns

    needed = {"case_id", "judgment_date", "sentence_type", "province", "row", ORACLE_COLUMN}
    needed |= set(feature_columns(spec))
    if spec.offset not in (None, "lower"):
        needed.add(spec.offset)
    return lambda table: [c for c in table.column_names if c in needed]


def _kept_known(
    batches: Iterator[Any], feat: Any, spill: Any, levels: list[dict[str, list[str]]]
) -> Iterator[Any]:
    """``batches`` (``feat``'s, in order), each one's tiers, targets, bounds and one-hot slots
    added to ``spill`` and the levels it first met to ``levels`` as it passes
    (:class:`~sentencing_cli.data.features.Known`): the replay's featuriser takes them from
    there instead of deriving them again (about 6 ms less per batch of 65,536 cases, for 1.7 MB
    of spill). The spill is sealed after the last batch."""
    from sentencing_cli.data.features import Known

    before = {c: len(v) for c, v in feat.vocabulary.items()}
    try:
        for batch in batches:
            known = Known.of(batch, feat, before)
            spill.add(known.table())
            levels.append(known.levels)
            yield batch
        spill.seal()
    finally:  # (stopped early: the stage before it stops too, as _in_ring's does)
        if isinstance(batches, Generator):
            batches.close()


def _with_known(
    tables: Iterable[Any], derived: Iterable[Any], levels: list[dict[str, list[str]]]
) -> Iterator[Any]:
    """The spilled tables again, each with what the fit's featuriser derived from it."""
    from sentencing_cli.data.features import Known

    for table, known, new in zip(tables, derived, levels, strict=True):
        yield table, Known(known, new)


def _replay_pass(
    cases: str | Path,
    folder: Path,
    configs: dict[str, EngineConfig],
    ref_configs: dict[str, EngineConfig],
    spec: Any,
    stream: Any,
    tables: Iterable[Any],
    feat: Any,
    states: dict[str, EngineState],
    batch_size: int,
    show_progress: bool,
    started: str,
) -> dict[str, Any]:
    """The replay proper over ``tables`` (the stream's batches): predictions, states, manifest."""
    generic = getattr(spec, "profile", "") == "generic"
    group_column = getattr(spec, "report_group", None) if generic else None
    counts = ReplayCounts()
    if generic:
        from sentencing_cli.pipeline.tables import GenericPredictionWriter, replay_delayed

        writer: Any = GenericPredictionWriter(
            folder / PREDICTIONS, configs, spec, dated=spec.date is not None,
            flags=carried_flags(spec, feat.names),
        )  # fmt: skip
    else:
        writer = PredictionWriter(folder / PREDICTIONS, configs, carried_flags(spec, feat.names))
    transform = getattr(spec, "target_transform", "none") if generic else "none"
    ref_writer = (
        ReferenceWriter(folder / REFERENCES, ref_configs, transform) if ref_configs else None
    )

    # each file is written in a thread of its own, at most WRITE_BEHIND batches behind (the depth
    # _featurised_ahead's ring allows: the predictions' writer reads phi, the flag columns)
    behind = Behind(lambda item: writer.write(*item), WRITE_BEHIND, "sentencing-write")
    ref_behind = (
        Behind(lambda item: ref_writer.write(*item), WRITE_BEHIND, "sentencing-write-refs")
        if ref_writer is not None
        else None
    )

    def put(batch: Any, preds: dict[str, np.ndarray]) -> None:
        behind.put((batch, preds))
        if ref_behind is not None:
            ref_behind.put((batch, preds))

    done = False
    try:
        # reading, checking and featurising run ahead, writing behind, each in a thread of its
        # own; the kernels in this one (see io/background.py)
        with (
            progress(stream.n_rows, show_progress) as bar,
            behind,
            ref_behind if ref_behind is not None else contextlib.nullcontext(),
            contextlib.closing(_featurised_ahead(tables, feat, counts, bar)) as feed,
        ):
            batches: Iterable[Any] = feed
            if group_column is not None:
                batches = _with_group(batches, group_column)
            if generic and spec.predict_at is not None:
                times = stream.predict_times()  # (every distinct day: known before the first)
                states = replay_delayed(batches, states, times, sink=put)
            else:
                states = replay_batches(batches, states, sink=put)
        done = True
    finally:
        _close_writers([(writer, behind), (ref_writer, ref_behind)], done)
    if counts.read == 0:
        raise DataError(f"{cases}: the table has no cases")
    states = _with_meta(states, feat, counts, stream.source_sha256)
    for a in ref_configs:  # references keep no state file
        del states[a]
    for name, st in states.items():
        write_text(folder / state_file(name), st.to_json(), force=True)
    manifest = {
        "format": MANIFEST_FORMAT,
        "version": MANIFEST_VERSION,
        "input": {
            "path": str(cases),
            "sha256": stream.source_sha256,
            "with_oracle": counts.with_oracle,
        },
        "config": {
            "algorithms": list(configs),
            **({"references": list(ref_configs)} if ref_configs else {}),
            "engine": {a: c.to_dict() for a, c in configs.items()},
            "feature_spec": str(spec.path) if getattr(spec, "path", None) else "default",
            "feature_names": list(feat.names),
            "offset": spec.offset,
            "dim": int(feat.dim),
            "batch_size": batch_size,
        },
        "rows": counts.to_dict(),
        "final_state": {a: {"k": st.k, "n_seen": st.n_seen, "r": st.r} for a, st in states.items()},
        **({"table": _table_info(spec, stream)} if generic else {}),
        "warnings": default_warnings(cases, spec, counts),
        "versions": dependency_versions(),
        "outputs": replay_outputs(configs, references=bool(ref_configs)),
        "started_at": started,
        "finished_at": _now(),
    }
    write_json(folder / MANIFEST, manifest, sort_keys=True)
    return manifest


def _close_writers(writers: list[tuple[Any, Behind[Any] | None]], done: bool) -> None:
    """Close each writer whose thread has stopped (one still running was interrupted mid-write:
    it is left to the staging folder, which goes whole).

    After a replay that ``done``, each file is finished (its last row group, its footer) and a
    failure is raised. After a failure the staging folder goes whole, so each writer is closed
    quietly: flushing into a file whose disk filled up fails again (Arrow: "Operation on closed
    file"), and that second error must not replace the first, which names the file and the
    cause.
    """
    for writer, behind in writers:
        if writer is None or behind is None or behind.running:
            continue
        if done:
            writer.close()
        else:
            with contextlib.suppress(Exception):
                writer.close()


#: Share of cases outside their bounds above which ``run``/``replay`` warn (built-in profile:
#: the table may not follow Article 234 at all).
OUTSIDE_BOUNDS_WARN = 0.05


def default_warnings(cases: str | Path, spec: Any, counts: ReplayCounts) -> list[str]:
    """The "no silent defaults" warnings of a replay, one line each (printed by the commands and
    shown at the top of the report).

    Built-in profile: most of the table's columns are unknown to the schema, or more than
    :data:`OUTSIDE_BOUNDS_WARN` of its cases fall outside their tier bounds (both say the table is
    of another kind and point to ``sentencing init``). Any profile: the notes of a partial spec.
    """
    out = list(getattr(spec, "notes", ()))
    name = Path(cases).name
    # the path as the user gave it, so that the command works pasted where they typed theirs
    command = f"`sentencing init {shlex.quote(str(cases))} --target COLUMN`"  # (to paste)
    if getattr(spec, "profile", "") != "generic":
        from sentencing_cli.data.readers import source_columns
        from sentencing_cli.data.schema import load_schema

        schema = load_schema()
        headers = source_columns(cases)
        unknown = [h for h in headers if spec.columns.get(h, h) not in schema]
        if headers and len(unknown) > len(headers) / 2:
            out.append(
                f"{len(unknown)} of the {len(headers)} columns of {name} are not in the built-in"
                f" schema and are ignored (e.g. {unknown[0]!r}); for a table of another kind,"
                f" write a spec with {command}"
            )
    if counts.read and counts.outside_bounds > OUTSIDE_BOUNDS_WARN * counts.read:
        share = counts.outside_bounds / counts.read
        where = "their tier bounds" if getattr(spec, "profile", "") != "generic" else "[bounds]"
        hint = (
            f"; this table may not follow Article 234: see {command}"
            if getattr(spec, "profile", "") != "generic"
            else ""
        )
        out.append(
            f"{counts.outside_bounds:,} of {counts.read:,} cases ({share:.0%}) fall outside"
            f" {where}{hint}"
        )
    return out


def _table_info(spec: Any, stream: Any) -> dict[str, Any]:
    """What the manifest records about a generic table: profile, order, target, breakdowns."""
    order = (
        f"date ({spec.date} ascending, ties by {spec.id or 'row number'})"
        if spec.order == "date"
        else "row (file order)"
    )
    return {
        "profile": "generic",
        "order": order,
        "id": spec.id,
        "date": spec.date,
        "predict_at": spec.predict_at,
        "target": spec.target,
        "target_unit": spec.target_unit,
        "target_transform": spec.target_transform,
        "scale": spec.scale,
        "bounds": {"lower": spec.lower, "upper": spec.upper},
        "report_by": list(spec.report_by),
        "report_group": spec.report_group,
        "unused_columns": list(stream.unused),
        "n_bound_warnings": len(stream.warnings),
    }

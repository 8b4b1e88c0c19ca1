"""Replaying generic tables: delayed labels and the predictions file of the generic profile.

**Delayed labels** (``predict_at`` in the spec's ``[table]``). A court wants the prediction when
the case is filed, not when it is decided. Each case ``k`` then has two events: its *prediction* at
``predict_at_k`` and its *update* (the model learns its label) at its date ``t_k``. The replay is
the stream of both kinds of events in time order (:func:`event_order`):

* a prediction at time ``T`` uses the state learned from the cases whose date is *strictly
  earlier* than ``T``; at equal times the prediction therefore comes before the updates of that
  time (a case filed and decided on the same day is never predicted with its own label, nor with
  a label decided that same day);
* updates happen in the plain replay's order (date, then id), each with the loss and gradient at
  the current ``theta``, as if the case were predicted afresh: the learning path, and so the final
  state, are exactly those of the plain replay; only the recorded predictions differ;
* predictions at the same time are taken in id order (they change no state).

:func:`replay_delayed` computes this without holding the table: it snapshots ``theta`` at each
distinct prediction time as the date-ordered replay passes it (memory: one ``theta`` per
algorithm and distinct ``predict_at`` day).

>>> event_order(np.array([3, 3, 5]), np.array([1, 3, 3]), np.array(["a", "b", "c"]))
[('predict', 'a'), ('predict', 'b'), ('predict', 'c'), ('update', 'a'), ('update', 'b'), \
('update', 'c')]
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from sentencing_cli.data.generic import inverse_target
from sentencing_cli.engine.models import predict
from sentencing_cli.engine.online import replay
from sentencing_cli.engine.state import EngineState
from sentencing_cli.io.runfolder import BY_PREFIX, FLAG_PREFIX
from sentencing_cli.pipeline.rowgroups import RowGroupWriter

__all__ = ["GenericPredictionWriter", "event_order", "replay_delayed"]


def event_order(
    dates: np.ndarray, predict_at: np.ndarray, ids: np.ndarray
) -> list[tuple[str, str]]:
    """The event stream of a delayed-label replay: ``("predict" | "update", id)`` in order.

    Sort key of a prediction: ``(predict_at, 0, id)``; of an update: ``(date, 1, id)``. So time
    first; at equal times predictions (which see only strictly earlier labels) before updates;
    then by id. This is the definition :func:`replay_delayed` implements.

    >>> event_order(np.array([2, 4]), np.array([1, 2]), np.array(["x", "y"]))
    [('predict', 'x'), ('predict', 'y'), ('update', 'x'), ('update', 'y')]
    """
    keys = [i.item() if hasattr(i, "item") else i for i in ids]  # row numbers compare as ints
    events = [(int(t), 0, i, "predict") for t, i in zip(predict_at, keys, strict=True)]
    events += [(int(t), 1, i, "update") for t, i in zip(dates, keys, strict=True)]
    events.sort(key=lambda e: e[:3])
    return [(kind, str(i)) for _, _, i, kind in events]


def _days(values: np.ndarray) -> np.ndarray:
    return np.asarray(values).astype("datetime64[D]").astype(np.int64)


def _advance(
    states: dict[str, EngineState], batch: Any, start: int, stop: int
) -> dict[str, EngineState]:
    if stop <= start:
        return states
    sl = slice(start, stop)
    off = None if batch.offset is None else batch.offset[sl]
    return {
        name: replay(
            batch.phi[sl],
            batch.y[sl],
            st,
            lower=batch.lower[sl],
            upper=batch.upper[sl],
            learn=batch.learn[sl],
            offset=off,
        ).state
        for name, st in states.items()
    }


def replay_delayed(
    batches: Iterable[Any],
    states: dict[str, EngineState],
    times: np.ndarray,
    *,
    sink: Callable[[Any, dict[str, np.ndarray]], None] | None = None,
) -> dict[str, EngineState]:
    """Replay date-ordered batches with delayed labels; return the final states.

    Args:
        batches: featurised batches in date order, each with ``judgment_date`` and
            ``predict_at`` (``datetime64[D]``), ``phi``, ``y``, bounds, ``learn``, ``offset``.
        states: the states before the first case, by algorithm.
        times: every ``predict_at`` value of the whole stream (any order, repeats allowed).
        sink: called per batch with the predictions made at ``predict_at`` (model scale).

    The final states equal those of :func:`~sentencing_cli.pipeline.replaying.replay_batches`
    on the same batches, bit for bit (the same updates in the same order and chunks).
    """
    pending = np.unique(_days(times)).tolist()  # ascending, not yet snapshotted
    snaps: dict[int, dict[str, np.ndarray]] = {}
    states = dict(states)
    for batch in batches:
        d = _days(batch.judgment_date)
        n = d.size
        if n == 0:
            continue
        cur = 0
        while pending and pending[0] <= d[-1]:
            t = pending.pop(0)
            pos = int(np.searchsorted(d, t, side="left"))  # cases dated before t: [0, pos)
            states = _advance(states, batch, cur, pos)
            cur = max(cur, pos)
            snaps[t] = {a: s.theta.copy() for a, s in states.items()}
        states = _advance(states, batch, cur, n)
        at = _days(batch.predict_at)
        preds = {a: np.empty(n) for a in states}
        for t in np.unique(at).tolist():
            idx = np.flatnonzero(at == t)
            off = None if batch.offset is None else batch.offset[idx]
            for a, st in states.items():
                cfg = st.config
                preds[a][idx] = predict(
                    batch.phi[idx],
                    snaps[t][a],
                    cfg.model,
                    lower=batch.lower[idx],
                    upper=batch.upper[idx],
                    sigma=cfg.noise_sd,
                    offset=off,
                )
        if sink is not None:
            sink(batch, preds)
    return states


class GenericPredictionWriter(RowGroupWriter):
    """``predictions.parquet`` of a generic table, in row groups of
    :data:`~sentencing_cli.pipeline.rowgroups.PREDICTION_ROW_GROUP` rows whatever the batch size.

    Columns in replay order: ``case_id``, ``judgment_date`` and ``year`` (null without dates),
    ``predict_at`` (with delayed labels), ``row``, ``y`` (the target on its original scale),
    ``learned``, one ``by:<column>`` per ``[report] by``/``group`` column, one boolean
    ``flag:<column>`` per declared flag (``flags``: its column in ``phi``; an empty cell is not
    set), then ``pred_<algorithm>`` on the original scale (back-transformed from the model's
    scale).
    """

    def __init__(
        self,
        path: str | Path,
        algorithms: Iterable[str],
        spec: Any,
        dated: bool,
        flags: dict[str, int] | None = None,
    ) -> None:
        super().__init__(path)
        self.algorithms = tuple(algorithms)
        self.spec = spec
        self.by = list(spec.report_columns)
        self.flags = dict(flags or {})
        fields = [
            pa.field("case_id", pa.string(), nullable=False),
            pa.field("judgment_date", pa.date32()),
            pa.field("year", pa.int32()),
        ]
        if spec.predict_at is not None:
            fields.append(pa.field("predict_at", pa.date32()))
        fields += [
            pa.field("row", pa.int64()),
            pa.field("y", pa.float64()),
            pa.field("learned", pa.bool_(), nullable=False),
            *(pa.field(BY_PREFIX + c, pa.string()) for c in self.by),
            *(pa.field(FLAG_PREFIX + f, pa.bool_(), nullable=False) for f in self.flags),
            *(pa.field(f"pred_{a}", pa.float64(), nullable=False) for a in self.algorithms),
        ]
        self.schema = pa.schema(fields, metadata={"sentencing_cli": "predictions v1 generic"})
        self.dated = dated

    def write(self, batch: Any, preds: dict[str, np.ndarray]) -> None:
        """Append one :class:`~sentencing_cli.data.generic.GenericBatch` and its predictions."""
        if self._writer is None:
            self._writer = pq.ParquetWriter(
                self.path,
                self.schema,
                compression="zstd",
                compression_level=3,
                use_dictionary=[BY_PREFIX + c for c in self.by],
                write_statistics=True,
                version="2.6",
            )
        n = len(batch.y)
        cols: dict[str, pa.Array] = {
            "case_id": pa.array(np.asarray(batch.case_id, dtype=object).astype(str), pa.string())
        }
        if batch.judgment_date is not None:
            dates = np.asarray(batch.judgment_date).astype("datetime64[D]")
            years = dates.astype("datetime64[Y]").astype(np.int64) + 1970
            cols["judgment_date"] = pa.array(dates, pa.date32())
            cols["year"] = pa.array(years.astype(np.int32), pa.int32())
        else:
            cols["judgment_date"] = pa.nulls(n, pa.date32())
            cols["year"] = pa.nulls(n, pa.int32())
        if "predict_at" in self.schema.names:
            cols["predict_at"] = pa.array(np.asarray(batch.predict_at), pa.date32())
        cols["row"] = pa.array(np.asarray(batch.row, np.int64))
        cols["y"] = pa.array(np.asarray(batch.y_original, np.float64), from_pandas=True)
        cols["learned"] = pa.array(np.asarray(batch.learn, np.bool_))
        for c in self.by:
            vals = np.asarray(batch.by[c], dtype=object)
            cols[BY_PREFIX + c] = pa.array(vals, pa.string(), from_pandas=True)
        if self.flags:  # 0/1 in phi, as the model saw it; one gather of the flag columns
            set_ = np.ascontiguousarray((batch.phi[:, list(self.flags.values())] != 0.0).T)
            for f, values in zip(self.flags, set_, strict=True):
                cols[FLAG_PREFIX + f] = pa.array(values)
        tf = self.spec.target_transform
        for a in self.algorithms:
            cols[f"pred_{a}"] = pa.array(inverse_target(preds[a], tf), pa.float64())
        self._append(pa.Table.from_pydict(cols, schema=self.schema))

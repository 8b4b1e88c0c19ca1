"""Sweeps and order studies: many replays over a grid of settings, orders and subsets.

One replay answers one question on one ordering with one set of hyper-parameters. A sweep runs the
cross product of a grid (``--grid mu=0.1,0.3 --grid beta1=0.5,0.75``), each *cell* on the table's
own order and on ``N`` random orders of its cases, optionally once per value of a column
(``--subsets province``), and summarises every configuration over the orders: the median and
the 5-95% range of the criterion and the MAE, the share of orders in which each algorithm wins,
a heatmap over two swept parameters, and the best configuration with its range.

Orders. Order 0 is the table's own replay order (``judgment_date``, ties by ``case_id``).
Order ``i >= 1`` is a permutation drawn from ``numpy.random.default_rng([order_seed, i])``:

* ``within-date`` (default): the cases of each judgment date are shuffled, the dates stay in
  order, so every case is still predicted from earlier judgments only;
* ``shuffle``: every case anywhere (the question "does the winner depend on the order?" for
  tables whose order carries no meaning).

Work. The table is read and validated once; each (subset, order) is featurised once, by a fresh
causal featuriser (the online vocabulary follows that order), into ``.npy`` files of the run
folder (:func:`write_dataset`). Cells only read them: memory-mapped by local workers, sent once per
worker by Dask (:mod:`sentencing_cli.pipeline.executors`). Each cell is a pure function of its data
and configuration, its result is written atomically under the SHA-256 of both
(``cells/<hash>.json``), and a rerun with the same arguments skips every cell already there.
Results are therefore identical, bit for bit, whatever the executor and the number of workers.

Any field of :class:`~sentencing_cli.engine.config.EngineConfig` except ``rule`` can be swept
(names are read from the dataclass, so a new field is sweepable without a change here), and
``algorithms`` (values separated by ``+``: ``--grid algorithms=proposed+classical,proposed``).
The paper's simulations sweep the same way (:func:`sweep_simulation`), seeds playing the part of
orders and, for Examples 1-4, the examples that of subsets.

>>> grid = parse_grid(["mu=0.1,0.3", "noise-sd=5"], sweepable("cases"))
>>> grid
{'mu': [0.1, 0.3], 'noise_sd': [5.0]}
>>> [c["mu"] for c in grid_cells(grid)]
[0.1, 0.3]
>>> order_permutation(np.array([0, 0, 1, 1, 1]), 1, 0, "within-date").tolist()
[1, 0, 4, 2, 3]
"""

from __future__ import annotations

import hashlib
import io
import itertools
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from sentencing_cli import __version__
from sentencing_cli.data.generic import ROW
from sentencing_cli.data.limits import DEFAULT_BATCH_SIZE
from sentencing_cli.engine.config import EngineConfig, engine_configs, parse_algorithms
from sentencing_cli.engine.online import replay
from sentencing_cli.engine.presets import PAPER_ALGORITHMS
from sentencing_cli.engine.state import EngineState
from sentencing_cli.engine.stepsize import ALGORITHMS
from sentencing_cli.errors import ConfigError, DataError, DivergenceError, OutputExistsError
from sentencing_cli.io.atomic import StagedDir, output_lock, write_bytes, write_text
from sentencing_cli.io.jsonio import clean_float
from sentencing_cli.io.progress import progress
from sentencing_cli.pipeline.executors import (
    DATASET_META,
    Dataset,
    Executor,
    Task,
    check_executor,
    make_executor,
)
from sentencing_cli.report.metrics import (
    READ_BATCH,
    SPECIAL_TYPES,
    GroupSums,
    cail_scores_masked,
    case_terms,
)

__all__ = [
    "CELLS",
    "ORDER_SCHEMES",
    "SUMMARY",
    "SweepPlan",
    "case_metrics",
    "grid_cells",
    "order_permutation",
    "parse_grid",
    "run_case_cell",
    "run_control_cell",
    "run_example_cell",
    "summarise",
    "sweep_cases",
    "sweep_simulation",
    "sweepable",
    "write_dataset",
]

CELLS = "cells.parquet"
SUMMARY = "summary.json"
PLAN = "sweep.json"
CACHE = "cells"
DATA = "data"
PLAN_FORMAT = "sentencing-cli/sweep"
SUMMARY_FORMAT = "sentencing-cli/sweep-summary"
FORMAT_VERSION = 1
#: Order schemes: the cases of each date shuffled among themselves, or every case anywhere.
ORDER_SCHEMES: tuple[str, ...] = ("within-date", "shuffle")
NONE_LABEL = "(none)"
#: Derived subset columns besides the canonical table's own.
DERIVED_SUBSETS: tuple[str, ...] = ("tier", "year")
OPTIMISM_WARNING = (
    "The best configuration is chosen on the same cases it is scored on, so its figures are"
    " optimistic: confirm it on cases the sweep has not seen (for example a later period)."
)
OPTIMISM_WARNING_SIMULATION = (
    "The best configuration is chosen on the same seeds it is scored on, so its figures are"
    " optimistic: confirm it on seeds the sweep has not used."
)
QUANTILES = (5.0, 95.0)


# ---------------------------------------------------------------------------------------------
# the grid
def sweepable(kind: str) -> dict[str, str]:
    """The sweepable parameters of a study and their types, read from the configuration classes.

    ``cases``: every :class:`EngineConfig` field but ``rule``, plus ``algorithms``; ``control``:
    the fields of :class:`~sentencing_cli.simulate.control.ControlConfig` but ``theta_star``;
    ``examples``: those of :class:`~sentencing_cli.simulate.examples.ExampleSettings`, plus ``n``.

    >>> sorted(sweepable("control"))[:4]
    ['beta1', 'beta2', 'beta3', 'gain_floor']
    """
    if kind == "cases":
        out = {f.name: str(f.type) for f in fields(EngineConfig) if f.name != "rule"}
        out["algorithms"] = "algorithms"
        return out
    if kind == "control":
        from sentencing_cli.simulate.control import ControlConfig

        return {f.name: str(f.type) for f in fields(ControlConfig) if f.name != "theta_star"}
    if kind == "examples":
        from sentencing_cli.simulate.examples import ExampleSettings

        return {"n": "int", **{f.name: str(f.type) for f in fields(ExampleSettings)}}
    raise ConfigError(f"unknown sweep kind {kind!r}")


def _value(name: str, kind: str, text: str) -> Any:
    text = text.strip()
    if not text:
        raise ConfigError(f"--grid {name}: empty value")
    try:
        if kind == "float":
            return float(text)
        if kind == "int":
            return int(text)
        if kind == "bool":
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError(text)
            return text.lower() in ("true", "1")
    except ValueError:
        raise ConfigError(f"--grid {name}: {text!r} is not a {kind}") from None
    if kind == "algorithms":
        return parse_algorithms(text.split("+"))
    return text


def parse_grid(items: Iterable[str], names: Mapping[str, str]) -> dict[str, list[Any]]:
    """``["mu=0.1,0.3", ...]`` -> ``{"mu": [0.1, 0.3], ...}``, typed and validated.

    Hyphens in names are underscores (``noise-sd`` is ``noise_sd``); a name given twice, an
    unknown name, a repeated value or an empty list is a :class:`ConfigError`.

    >>> parse_grid(["algorithms=proposed+classical,classical"], sweepable("cases"))
    {'algorithms': [('proposed', 'classical'), ('classical',)]}
    >>> parse_grid(["speed=1"], {"mu": "float"})
    Traceback (most recent call last):
    ...
    sentencing_cli.errors.ConfigError: --grid: unknown parameter 'speed' (choose from mu)
    """
    grid: dict[str, list[Any]] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--grid {item!r}: expected NAME=V1,V2,...")
        raw_name, raw_values = item.split("=", 1)
        name = raw_name.strip().replace("-", "_")
        if name not in names:
            raise ConfigError(
                f"--grid: unknown parameter {raw_name.strip()!r} (choose from {', '.join(names)})"
            )
        if name in grid:
            raise ConfigError(f"--grid: {name} is given twice; list all its values in one --grid")
        values = [_value(name, names[name], v) for v in raw_values.split(",")]
        if len(set(values)) != len(values):
            raise ConfigError(f"--grid {name}: a value is listed twice")
        grid[name] = values
    return grid


def grid_cells(grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """The cross product of the grid, the last parameter varying fastest (one dict per cell).

    >>> grid_cells({"a": [1, 2], "b": ["x", "y"]})
    [{'a': 1, 'b': 'x'}, {'a': 1, 'b': 'y'}, {'a': 2, 'b': 'x'}, {'a': 2, 'b': 'y'}]
    >>> grid_cells({})
    [{}]
    """
    names = list(grid)
    return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*grid.values())]


def _digest(obj: Any) -> str:
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    return value


# ---------------------------------------------------------------------------------------------
# orders and data sets
def order_permutation(dates: np.ndarray, order: int, seed: int, scheme: str) -> np.ndarray:
    """Row positions of order ``order`` for cases in replay order with day numbers ``dates``.

    Order 0 is the identity; order ``i >= 1`` draws from ``default_rng([seed, i])``: a full
    permutation (``shuffle``) or one uniform key per case with the dates kept sorted
    (``within-date``, ties of dates broken by the keys).

    >>> d = np.array([0, 0, 0, 5, 5])
    >>> p = order_permutation(d, 3, 7, "within-date")
    >>> sorted(p.tolist()) == list(range(5)), bool(np.all(np.diff(d[p]) >= 0))
    (True, True)
    >>> order_permutation(d, 0, 7, "shuffle").tolist()
    [0, 1, 2, 3, 4]
    """
    if scheme not in ORDER_SCHEMES:
        raise ConfigError(
            f"unknown order scheme {scheme!r} (choose from {', '.join(ORDER_SCHEMES)})"
        )
    n = int(np.asarray(dates).shape[0])
    if order == 0:
        return np.arange(n)
    rng = np.random.default_rng([seed, order])
    if scheme == "shuffle":
        return rng.permutation(n)
    keys = rng.random(n)
    return np.lexsort((keys, np.asarray(dates)))


def write_dataset(
    table: pa.Table, spec: Any, folder: Path, batch_size: int, source: str | Path | None = None
) -> int:
    """Featurise a canonical table (rows in the order to replay) into ``.npy`` files in ``folder``.

    A fresh causal :class:`~sentencing_cli.data.features.Featuriser` reads the rows in order, so
    the online vocabulary follows this order. The files are written into a temporary folder
    beside ``folder`` and renamed into place, so ``folder`` is complete or absent. Returns the
    feature dimension. ``source``: the table's file, named by the featuriser's errors.
    """
    from sentencing_cli.pipeline.replay import _featuriser

    generic = getattr(spec, "profile", "") == "generic"
    feat = _featuriser(spec, source=source)
    n = table.num_rows
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    try:
        mm = {
            "phi": np.lib.format.open_memmap(tmp / "phi.npy", "w+", np.float64, (n, feat.dim)),
            **{
                k: np.lib.format.open_memmap(tmp / f"{k}.npy", "w+", np.float64, (n,))
                for k in ("y", "lower", "upper")
            },
            "learn": np.lib.format.open_memmap(tmp / "learn.npy", "w+", np.bool_, (n,)),
            "sentence_type": np.lib.format.open_memmap(
                tmp / "sentence_type.npy", "w+", np.int32, (n,)
            ),
        }
        offset = np.full(n, np.nan) if spec.offset is not None else None
        oracle = np.full(n, np.nan)
        has_oracle = False
        types: dict[Any, int] = {}
        # a generic table: the target on its own scale (the metrics are computed on it) and,
        # with delayed labels, the day numbers of the two events of each case
        delayed = generic and spec.predict_at is not None
        extra = {"y_original": np.empty(n)} if generic else {}
        # the groups of group_median: the tier, or a generic table's [report] group column
        group_column = spec.report_group if generic else None
        groups: dict[Any, int] = {}
        extra["group"] = np.empty(n, np.int32)
        if delayed:
            extra.update(judgment_day=np.empty(n, np.int64), predict_day=np.empty(n, np.int64))
        for start in range(0, n, batch_size):
            b = feat.transform(table.slice(start, batch_size))
            sl = slice(start, start + len(b))
            mm["phi"][sl] = b.phi
            mm["y"][sl], mm["lower"][sl], mm["upper"][sl] = b.y, b.lower, b.upper
            mm["learn"][sl] = b.learn
            if not generic or group_column is not None:
                labels = b.by[group_column] if generic else b.tier
                extra["group"][sl] = [groups.setdefault(g, len(groups)) for g in labels]
            else:
                extra["group"][sl] = 0
            if generic:  # no sentence types: every case is a plain numeric target
                types.setdefault(None, 0)
                mm["sentence_type"][sl] = 0
                extra["y_original"][sl] = b.y_original
                if delayed:
                    extra["judgment_day"][sl] = _days(b.judgment_date)
                    extra["predict_day"][sl] = _days(b.predict_at)
            else:
                mm["sentence_type"][sl] = [types.setdefault(t, len(types)) for t in b.sentence_type]
            if offset is not None and b.offset is not None:
                offset[sl] = b.offset
            if b.oracle is not None:
                oracle[sl] = b.oracle
                has_oracle = True
        for arr in mm.values():
            arr.flush()
        del mm
        if offset is not None:
            np.save(tmp / "offset.npy", offset)
        if has_oracle:
            np.save(tmp / "oracle.npy", oracle)
        for name, arr in extra.items():
            np.save(tmp / f"{name}.npy", arr)
        meta = {
            "n": n,
            "dim": feat.dim,
            "sentence_types": list(types),
            "group_labels": [None if g is None else str(g) for g in groups],
            "target_transform": spec.target_transform if generic else "none",
        }
        (tmp / DATASET_META).write_text(json.dumps(meta) + "\n", encoding="utf-8")
        os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return feat.dim


def _days(values: np.ndarray) -> np.ndarray:
    return np.asarray(values).astype("datetime64[D]").astype(np.int64)


# ---------------------------------------------------------------------------------------------
# cells
def case_metrics(
    ds: Dataset, preds: Mapping[str, np.ndarray]
) -> dict[str, dict[str, float | int | None]]:
    """Every overall metric of a replay's ``metrics.json`` for each prediction series.

    The report's own computation (:func:`~sentencing_cli.report.metrics.case_terms` summed by
    :class:`~sentencing_cli.report.metrics.GroupSums`), in batches of
    :data:`~sentencing_cli.report.metrics.READ_BATCH` cases as the report reads
    ``predictions.parquet``, so the numbers equal those of ``sentencing report`` bit for bit. The
    generator's oracle is added as a series where the table carries it (computed once per data
    set and worker: it does not depend on the cell). A generic table is scored on its own scale,
    as its report is: the target as given and the predictions back-transformed from the model's
    scale (:func:`~sentencing_cli.data.generic.inverse_target`).
    """
    y = np.asarray(ds.y if ds.y_original is None else ds.y_original)
    types = ds.sentence_types
    codes = np.asarray(ds.sentence_type)
    special = np.array([t in SPECIAL_TYPES for t in types], dtype=np.bool_)[codes]
    exempt = np.array([t == "exempt" for t in types], dtype=np.bool_)[codes]
    oracle = None if ds.oracle is None else np.asarray(ds.oracle)
    if ds.target_transform != "none":
        from sentencing_cli.data.generic import inverse_target

        preds = {a: inverse_target(p, ds.target_transform) for a, p in preds.items()}
    series: dict[str, np.ndarray] = dict(preds)
    if oracle is not None:
        series["oracle"] = oracle
    out: dict[str, dict[str, float | int | None]] = {}
    for name, pred in series.items():
        if name == "oracle" and "oracle_metrics" in ds.cache:  # the same for every cell
            out[name] = dict(ds.cache["oracle_metrics"])
            continue
        sums = GroupSums()
        orc = oracle if name != "oracle" else None
        for start in range(0, y.shape[0], READ_BATCH):
            sl = slice(start, start + READ_BATCH)
            yb, pb = y[sl], np.asarray(pred[sl])
            cail = cail_scores_masked(yb, pb, special[sl], exempt[sl])
            terms = case_terms(yb, pb, cail, None if orc is None else orc[sl])
            names = list(terms)
            zeros = np.zeros(yb.shape[0], np.int64)
            sums.add_stacked(zeros, 1, names, np.stack([terms[k] for k in names]))
        out[name] = sums.result(0)
        if name == "oracle":
            ds.cache["oracle_metrics"] = dict(out[name])
    if oracle is not None:
        base = out["oracle"]["criterion"]
        for name in preds:
            c = out[name]["criterion"]
            out[name]["criterion_minus_oracle"] = float(c) - float(base)  # type: ignore[arg-type]
    return out


def _each_algorithm(
    algorithms: Iterable[str], run: Callable[[str], Any]
) -> tuple[dict[str, Any], dict[str, int | None]]:
    """``run(algorithm)`` for each algorithm: the results of those that did not diverge, and
    ``diverged_at`` (the 0-based case, or None) of every one. A divergent algorithm is recorded
    instead of stopping the sweep."""
    out: dict[str, Any] = {}
    diverged: dict[str, int | None] = {}
    for alg in algorithms:
        try:
            out[alg] = run(alg)
        except DivergenceError as exc:
            diverged[alg] = int(exc.case_index)
            continue
        diverged[alg] = None
    return out, diverged


def _replay_all(ds: Dataset, state: EngineState) -> np.ndarray:
    """The predictions of a replay of the whole data set from ``state`` (the model's scale);
    ``group_median`` groups by the tier, or a generic table's ``[report] group`` column."""
    groups = None
    if state.config.rule == "group_median" and ds.group is not None:
        groups = np.asarray(ds.group_labels, dtype=object)[np.asarray(ds.group)]
    return replay(
        ds.phi, ds.y, state, lower=ds.lower, upper=ds.upper, learn=ds.learn, offset=ds.offset,
        groups=groups,
    ).predictions  # fmt: skip


def run_case_cell(ds: Dataset, engine: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """One cell on one order: replay each algorithm's configuration from ``theta_0``, score it.

    A divergent algorithm is recorded (``diverged_at``: the 0-based case) instead of stopping the
    sweep; its metrics are absent. With delayed labels (a generic table's ``predict_at``) each
    case is predicted at its ``predict_at`` day with what was learned strictly before it, as
    ``sentencing replay`` does (:func:`~sentencing_cli.pipeline.tables.replay_delayed`).
    """
    predict = _replay_all if ds.predict_day is None else _delayed_predictions

    def one(alg: str) -> np.ndarray:
        cfg = EngineConfig.from_dict(dict(engine[alg]))
        return predict(ds, EngineState.initial(cfg, ds.phi.shape[1]))

    preds, diverged = _each_algorithm(engine, one)
    return {"metrics": case_metrics(ds, preds), "diverged_at": diverged}


def _delayed_predictions(ds: Dataset, state: EngineState) -> np.ndarray:
    """The predictions of a delayed-label replay of the whole data set (the model's scale)."""
    from types import SimpleNamespace

    from sentencing_cli.pipeline.tables import replay_delayed

    at = np.asarray(ds.predict_day).astype("datetime64[D]")
    batch = SimpleNamespace(
        **{k: getattr(ds, k) for k in ("phi", "y", "lower", "upper", "learn", "offset")},
        judgment_date=np.asarray(ds.judgment_day).astype("datetime64[D]"),
        predict_at=at,
    )
    out: list[np.ndarray] = []
    try:
        replay_delayed([batch], {"a": state}, at, sink=lambda _b, p: out.append(p["a"]))
    except DivergenceError:
        # the learning path is the plain replay's: replay it plainly for the case's index in
        # the whole data set (the delayed replay counts from the start of a stretch)
        _replay_all(ds, state)
        raise
    return out[0]


def run_control_cell(config: Mapping[str, Any], seed: int) -> dict[str, Any]:
    """The control experiment of one configuration and one seed; each algorithm's statistics."""
    from sentencing_cli.simulate import control
    from sentencing_cli.simulate.runner import control_run_stats

    cfg = control.ControlConfig(**config)
    noise = control.control_noise(cfg, seed)
    metrics, diverged = _each_algorithm(
        PAPER_ALGORITHMS, lambda a: control_run_stats(cfg, control.run_algorithm(cfg, a, noise))
    )
    return {"metrics": metrics, "diverged_at": diverged}


def run_example_cell(
    settings: Mapping[str, Any], n: int, seed: int, example: str
) -> dict[str, Any]:
    """One of the paper's Examples 1-4 (or the feedback stream) for one setting and seed."""
    from sentencing_cli.simulate import examples
    from sentencing_cli.simulate.runner import example_run_stats

    st = examples.ExampleSettings(**settings)
    stream = examples.make_stream(example, n, seed, st)
    metrics, diverged = _each_algorithm(
        PAPER_ALGORITHMS, lambda a: example_run_stats(examples.run_algorithm(stream, st, a))
    )
    return {"metrics": metrics, "diverged_at": diverged}


# ---------------------------------------------------------------------------------------------
# plans
@dataclass
class Unit:
    """One row of ``cells.parquet``: a cell on one replicate (order or seed) of one subset."""

    subset: str
    replicate: int
    cell: int
    key: str
    task: Task
    algorithms: tuple[str, ...]
    violations: list[str]


@dataclass
class SweepPlan:
    """What a sweep computes; ``describe`` is written to ``sweep.json`` and ``summary.json``.

    Attributes:
        kind: ``cases``, ``control`` or ``examples``.
        grid: the swept parameters and their values, in the order given.
        cells: the cross product (:func:`grid_cells`).
        params: every parameter of each cell (the swept ones and the fixed ones).
        replicate_name: ``order`` or ``seed``.
        primary, secondary: the metrics summarised (the first picks winners and the best cell).
        lower_is_better: for both metrics.
    """

    kind: str
    grid: dict[str, list[Any]]
    cells: list[dict[str, Any]]
    params: list[dict[str, Any]]
    replicate_name: str
    primary: str
    secondary: str
    describe: dict[str, Any]
    units: list[Unit] = field(default_factory=list)
    datasets: dict[str, Path] = field(default_factory=dict)
    subset_sizes: dict[str, int] = field(default_factory=dict)


def _theorem_messages(configs: Mapping[str, EngineConfig]) -> list[str]:
    out: list[str] = []
    for cfg in configs.values():
        for msg in cfg.theorem_violations():
            text = f"{cfg.rule}: {msg}"
            if text not in out:
                out.append(text)
    return out


def _case_params(
    grid: Mapping[str, Sequence[Any]], base: Mapping[str, Any], algorithms: Sequence[str]
) -> tuple[list[dict[str, Any]], list[dict[str, EngineConfig]]]:
    names = [f.name for f in fields(EngineConfig) if f.name != "rule"]
    params, configs = [], []
    for cell in grid_cells(grid):
        values = {**{k: v for k, v in base.items() if v is not None}, **cell}
        algs = tuple(values.pop("algorithms", tuple(algorithms)))
        cfgs = engine_configs(algs, **values)  # nonsense values refused here, before any work
        first = next(iter(cfgs.values()))
        p = {n: getattr(first, n) for n in names}
        p["algorithms"] = ",".join(algs)
        params.append(p)
        configs.append(cfgs)
    return params, configs


def _read_table(
    cases: str | Path, features: str | Path | None, batch_size: int, subsets: str | None
) -> Any:
    """The spec, the stream and the whole canonical table in replay order.

    A generic spec's table is read by :func:`~sentencing_cli.data.generic.read_generic`; a
    ``--subsets`` column it does not use is read with it, as a ``[report] by`` column is (text,
    which changes no feature).
    """
    from sentencing_cli.data.features import load_feature_spec
    from sentencing_cli.data.stream import read_cases

    path = Path(cases)
    if not path.exists():
        raise DataError(f"{path}: no such file")
    if path.is_dir():
        raise DataError(f"{path}: is a folder, expected a case table (.csv, .parquet, .jsonl)")
    spec = load_feature_spec(features)
    if getattr(spec, "profile", "article234") == "generic":
        import dataclasses

        from sentencing_cli.data.generic import read_generic
        from sentencing_cli.data.readers import source_columns

        derived = ("year",) if spec.date else ()
        if subsets is not None and subsets not in derived and subsets not in spec.kinds():
            headers = source_columns(path, spec.encoding)
            if subsets not in headers:
                known = ", ".join([*derived, *headers])
                raise DataError(
                    f"{path}: --subsets {subsets}: no such column (choose from {known})"
                )
            spec = dataclasses.replace(spec, report_by=(*spec.report_by, subsets))
        stream = read_generic(path, spec, batch_size=batch_size)
    else:
        stream = read_cases(path, spec, batch_size=batch_size)
    table = stream.read_all()
    if table.num_rows == 0:
        raise DataError(f"{path}: the table has no cases")
    return spec, stream, table


def _subset_rows(
    table: pa.Table, column: str | None, source: str, spec: Any = None
) -> dict[str, np.ndarray]:
    """Row positions of each subset value (sorted by label; empty cells as ``(none)``).

    A generic table's column is taken as text (``pyarrow`` casts: ``3``, ``2.5``, ``true``); its
    only derived subset is ``year``, from the spec's date column.
    """
    if column is None:
        return {"all": np.arange(table.num_rows)}
    generic = getattr(spec, "profile", "") == "generic"
    date = spec.date if generic else "judgment_date"
    if column == "tier" and not generic:
        from sentencing_cli.data.features import case_tiers

        values = np.asarray(case_tiers(table), dtype=object)
    elif column == "year" and date is not None:
        dates = table.column(date).to_numpy(zero_copy_only=False).astype("datetime64[Y]")
        values = (dates.astype(np.int64) + 1970).astype(str).astype(object)
    elif column in table.column_names and column != ROW:
        col = table.column(column)
        if generic:
            import pyarrow.compute as pc

            col = pc.cast(col, pa.string())
        values = np.asarray(col.to_pylist(), dtype=object)
    else:
        derived = ("year",) if generic and date else () if generic else DERIVED_SUBSETS
        names = [c for c in table.column_names if c != ROW]
        known = ", ".join([*derived, *names])
        raise DataError(f"{source}: --subsets {column}: no such column (choose from {known})")
    labels = np.array([NONE_LABEL if v is None else str(v) for v in values], dtype=object)
    return {lab: np.flatnonzero(labels == lab) for lab in sorted(set(labels.tolist()))}


def _spec_digest(spec: Any) -> str:
    from sentencing_cli.data.features import default_spec_path

    path = getattr(spec, "path", None) or default_spec_path()
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _check_references(spec: Any, configs: list[dict[str, EngineConfig]]) -> None:
    """Refuse what ``sentencing replay`` would not run on this table: a reference with delayed
    labels, ``group_median`` on a generic table without a ``[report] group`` column."""
    from sentencing_cli.engine.algorithms import REFERENCES

    if getattr(spec, "profile", "") != "generic":
        return
    asked = list(dict.fromkeys(a for cfgs in configs for a in cfgs))
    refs = [a for a in asked if a in REFERENCES]
    if refs and spec.predict_at is not None:
        raise ConfigError(
            f"{refs[0]}: the references are not replayed with delayed labels (predict_at ="
            f" {spec.predict_at!r}), in a sweep as in `sentencing replay`"
        )
    if "group_median" in asked and spec.report_group is None:
        raise ConfigError(
            "group_median needs a group column: declare one as [report] group in the spec"
        )


def _order_scheme(spec: Any, scheme: str | None, orders: int) -> tuple[str, str, str]:
    """The order scheme that runs (``None``: ``within-date`` for a table with dates, ``shuffle``
    without), the table's own replay order, and the sentence describing order 0.

    ``within-date`` needs dates; a full shuffle of a table with delayed labels (``predict_at``)
    is refused, since a case would be predicted after later judgments had been learned from.
    """
    generic = getattr(spec, "profile", "") == "generic"
    dated = not generic or spec.date is not None
    if scheme is None:
        scheme = "within-date" if dated else "shuffle"
    if orders and scheme == "within-date" and not dated:
        raise ConfigError(
            "--order-scheme within-date: the table has no dates (its spec has no [table] date);"
            " use --order-scheme shuffle"
        )
    if orders and scheme == "shuffle" and generic and spec.predict_at is not None:
        raise ConfigError(
            f"--order-scheme shuffle: the table has delayed labels (predict_at ="
            f" {spec.predict_at!r}), which need the cases in date order; use within-date"
        )
    if not generic:
        own = "judgment_date, then case_id"
    elif spec.order == "date":
        own = f"{spec.date} ascending, ties by {spec.id or 'row number'}"
    else:
        own = "the file's row order"
    note = f"order 0 is the table's own replay order ({own})"
    if not dated:
        note += "; the table has no dates, so its random orders are full shuffles"
    return scheme, own, note


def plan_cases(
    cases: str | Path,
    out: Path,
    *,
    grid: Mapping[str, Sequence[Any]],
    base: Mapping[str, Any],
    algorithms: Sequence[str],
    orders: int,
    order_seed: int,
    order_scheme: str | None,
    subsets: str | None,
    features: str | Path | None,
    batch_size: int,
    notify: Callable[[str], None],
) -> tuple[SweepPlan, Callable[[], None]]:
    """Validate everything, read the table; return the plan and a function that featurises
    the orders not yet in ``out/data`` (run after the output folder has been checked)."""
    if orders < 0:
        raise ConfigError(f"--orders must be >= 0, got {orders}")
    if order_seed < 0:
        raise ConfigError(f"--order-seed must be >= 0, got {order_seed}")
    if order_scheme is not None and order_scheme not in ORDER_SCHEMES:
        raise ConfigError(
            f"--order-scheme: unknown scheme {order_scheme!r}"
            f" (choose from {', '.join(ORDER_SCHEMES)})"
        )
    params, configs = _case_params(grid, base, algorithms)
    spec, stream, table = _read_table(cases, features, batch_size, subsets)
    generic = getattr(spec, "profile", "") == "generic"
    _check_references(spec, configs)
    order_scheme, own_order, order_note = _order_scheme(spec, order_scheme, orders)
    if orders:
        notify(f"orders: the table's own ({own_order}) and {orders} random, scheme {order_scheme}")
    rows_of = _subset_rows(table, subsets, str(cases), spec)
    spec_sha = _spec_digest(spec)
    date = spec.date if generic else "judgment_date"
    if date is None:  # an undated table: only the full shuffle, which needs no dates
        dates = np.zeros(table.num_rows, np.int64)
    else:
        dates = table.column(date).to_numpy(zero_copy_only=False)
        dates = dates.astype("datetime64[D]").astype(np.int64)
    plan = SweepPlan(
        kind="cases",
        grid={k: [_jsonable(v) for v in vs] for k, vs in grid.items()},
        cells=grid_cells(grid),
        params=params,
        replicate_name="order",
        primary="criterion",
        secondary="mae_months",
        describe={},
    )
    jobs: list[tuple[Path, np.ndarray]] = []
    for label, rows in rows_of.items():
        plan.subset_sizes[label] = int(rows.size)
        for order in range(orders + 1):
            dkey = _digest(
                {
                    "version": __version__,
                    "input_sha256": stream.source_sha256,
                    "feature_spec_sha256": spec_sha,
                    "subset": [subsets, label],
                    "order": [order_scheme, order_seed, order] if order else 0,
                }
            )
            folder = out / DATA / dkey[:32]
            plan.datasets[dkey] = folder
            jobs.append(
                (folder, rows[order_permutation(dates[rows], order, order_seed, order_scheme)])
            )
            for i, cfgs in enumerate(configs):
                engine = {a: c.to_dict() for a, c in cfgs.items()}
                key = _digest(
                    {"format": "case-cell", "version": __version__, "data": dkey, "engine": engine}
                )
                plan.units.append(
                    Unit(
                        label,
                        order,
                        i,
                        key,
                        Task(run_case_cell, (engine,), dkey),
                        tuple(cfgs),
                        _theorem_messages(cfgs),
                    )
                )
    plan.describe = {
        "kind": "cases",
        "input": {"path": str(cases), "sha256": stream.source_sha256, "n_cases": table.num_rows},
        "feature_spec": {
            "path": str(spec.path) if getattr(spec, "path", None) else "default",
            "sha256": spec_sha,
        },
        "grid": plan.grid,
        "fixed": {k: _jsonable(v) for k, v in params[0].items() if k not in grid},
        "orders": {
            "n_random": orders,
            "seed": order_seed,
            "scheme": order_scheme,
            "replay_order": own_order,
            "note": order_note,
        },
        "subsets": {"column": subsets, "values": plan.subset_sizes},
        "metrics": {"primary": plan.primary, "secondary": plan.secondary},
    }
    if generic:
        plan.describe["table"] = {
            "profile": "generic",
            "target": spec.target,
            "target_unit": spec.target_unit,
            "target_transform": spec.target_transform,
            "date": spec.date,
            "predict_at": spec.predict_at,
            "note": "metrics on the target's own scale (mae_months and rmse_months are in"
            f" {spec.target_unit})",
        }

    def featurise() -> None:
        todo = [(f, r) for f, r in jobs if not (f / DATASET_META).exists()]
        if todo:
            notify(f"featurising {len(todo)} order(s) of {table.num_rows:,} cases or fewer")
        for folder, rows in todo:
            write_dataset(table.take(pa.array(rows)), spec, folder, batch_size, cases)

    return plan, featurise


def plan_simulation(
    kind: str,
    *,
    grid: Mapping[str, Sequence[Any]],
    seeds: list[int],
    n: int | None,
    examples: Sequence[str] | None,
) -> SweepPlan:
    """The plan of a simulation sweep (``control`` or ``examples``)."""
    if kind == "control":
        from sentencing_cli.simulate.control import ControlConfig

        params = []
        for cell in grid_cells(grid):
            values = dict(cell)
            if n is not None and "n" not in values:
                values["n"] = n
            params.append(ControlConfig(**values).to_dict())  # validated here
        subsets = ["control"]
        primary, secondary = "average_regret_final", "tracking_mse_last_1000"
    elif kind == "examples":
        from sentencing_cli.simulate.examples import EXAMPLES, ExampleSettings
        from sentencing_cli.simulate.presets import STEPS

        params = []
        for cell in grid_cells(grid):
            values = dict(cell)
            steps = values.pop("n", n if n is not None else STEPS)
            if steps < 1:
                raise ConfigError(f"n must be >= 1, got {steps}")
            params.append({"n": steps, **ExampleSettings(**values).to_dict()})
        subsets = list(dict.fromkeys(examples)) if examples else list(EXAMPLES)
        for name in subsets:
            if name not in EXAMPLES:
                raise ConfigError(f"unknown example {name!r}; choose from {', '.join(EXAMPLES)}")
        primary, secondary = "average_regret_final", "theta_error_final"
    else:
        raise ConfigError(f"unknown simulation {kind!r} (choose control or examples)")
    plan = SweepPlan(
        kind=kind,
        grid={k: list(v) for k, v in grid.items()},
        cells=grid_cells(grid),
        params=params,
        replicate_name="seed",
        primary=primary,
        secondary=secondary,
        describe={},
    )
    for label in subsets:
        plan.subset_sizes[label] = len(seeds)
        for seed in seeds:
            for i, p in enumerate(params):
                if kind == "control":
                    task = Task(run_control_cell, (p, seed))
                else:
                    settings = {k: v for k, v in p.items() if k != "n"}
                    task = Task(run_example_cell, (settings, p["n"], seed, label))
                key = _digest(
                    {"format": f"{kind}-cell", "version": __version__, "args": [list(task.args)]}
                )
                plan.units.append(Unit(label, seed, i, key, task, PAPER_ALGORITHMS, []))
    plan.describe = {
        "kind": kind,
        "grid": plan.grid,
        "fixed": {k: v for k, v in params[0].items() if k not in grid},
        "seeds": seeds,
        "subsets": {
            "column": "example" if kind == "examples" else None,
            "values": plan.subset_sizes,
        },
        "metrics": {"primary": primary, "secondary": secondary},
    }
    return plan


# ---------------------------------------------------------------------------------------------
# results
def _load_cached(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    return data if isinstance(data, dict) and "metrics" in data else None


def _encode(result: Mapping[str, Any]) -> str:
    def clean(v: Any) -> Any:
        if isinstance(v, dict):
            return {str(k): clean(x) for k, x in v.items()}
        if isinstance(v, (float, np.floating)):
            return float(v) if math.isfinite(v) else None
        if isinstance(v, (np.integer,)):
            return int(v)
        return v

    # repr-exact floats: the cache round-trips every float64 bit for bit
    return json.dumps(clean(result), sort_keys=True) + "\n"


def _column_type(name: str) -> pa.DataType:
    if name.startswith("n_"):
        return pa.int64()
    return pa.float64()


def cells_table(plan: SweepPlan, results: Mapping[str, Mapping[str, Any]]) -> pa.Table:
    """``cells.parquet``: one row per cell x replicate x subset (subset, cell, replicate order)."""
    units = sorted(
        plan.units, key=lambda u: (list(plan.subset_sizes).index(u.subset), u.cell, u.replicate)
    )
    series: list[str] = []
    metric_names: list[str] = []
    for u in units:
        for s, m in results[u.key]["metrics"].items():
            if s not in series:
                series.append(s)
            for k in m:
                if k not in metric_names:
                    metric_names.append(k)
    algs = [a for a in ALGORITHMS if any(a in u.algorithms for u in units)]
    algs += [a for u in units for a in u.algorithms if a not in algs]
    algs = list(dict.fromkeys(algs))
    series = [*algs, *[s for s in series if s not in algs]]
    cols: dict[str, list[Any]] = {
        "subset": [],
        plan.replicate_name: [],
        "cell": [],
        "config_hash": [],
    }
    pnames = list(plan.params[0])
    for p in pnames:
        cols[p] = []
    cols["theorem1_ok"], cols["theorem1_violations"] = [], []
    for a in algs:
        cols[f"{a}_diverged_at"] = []
    for s in series:
        for k in metric_names:
            cols[f"{s}_{k}"] = []
    for u in units:
        res = results[u.key]
        cols["subset"].append(u.subset)
        cols[plan.replicate_name].append(u.replicate)
        cols["cell"].append(u.cell)
        cols["config_hash"].append(u.key)
        for p in pnames:
            v = plan.params[u.cell][p]
            cols[p].append(json.dumps(v) if isinstance(v, (list, tuple)) else v)
        cols["theorem1_ok"].append(not u.violations)
        cols["theorem1_violations"].append("; ".join(u.violations) or None)
        for a in algs:
            cols[f"{a}_diverged_at"].append(res["diverged_at"].get(a))
        for s in series:
            m = res["metrics"].get(s, {})
            for k in metric_names:
                v = m.get(k)
                cols[f"{s}_{k}"].append(None if v is None else v)
    arrays = {}
    for name, values in cols.items():
        if name in ("subset", "config_hash", "theorem1_violations"):
            arrays[name] = pa.array(values, pa.string())
        elif name in (plan.replicate_name, "cell") or name.endswith("_diverged_at"):
            arrays[name] = pa.array(values, pa.int64())
        elif name == "theorem1_ok":
            arrays[name] = pa.array(values, pa.bool_())
        elif name in pnames:
            arrays[name] = pa.array(values)
        else:
            typ = _column_type(name.split("_", 1)[1] if "_" in name else name)
            arrays[name] = pa.array([None if v is None else v for v in values], typ)
    return pa.table(arrays)


def _parquet_bytes(table: pa.Table) -> bytes:
    buf = io.BytesIO()
    pq.write_table(
        table,
        buf,
        compression="zstd",
        compression_level=3,
        version="2.6",
        write_statistics=True,
        use_dictionary=True,
    )
    return buf.getvalue()


def _quantiles(values: list[float]) -> dict[str, float | None]:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    if not finite:
        return {"median": None, "p5": None, "p95": None}
    arr = np.asarray(finite, dtype=np.float64)
    lo, med, hi = np.percentile(arr, [QUANTILES[0], 50.0, QUANTILES[1]])
    return {
        "median": clean_float(float(med)),
        "p5": clean_float(float(lo)),
        "p95": clean_float(float(hi)),
    }


def _winners(values: Mapping[str, float | None]) -> list[str]:
    """The algorithms with the lowest value (a divergent or missing one never wins)."""
    finite = {a: v for a, v in values.items() if v is not None and math.isfinite(v)}
    if not finite:
        return []
    best = min(finite.values())
    return [a for a, v in finite.items() if v == best]


def summarise(
    plan: SweepPlan, results: Mapping[str, Mapping[str, Any]], heatmap: Sequence[str] | None = None
) -> dict[str, Any]:
    """``summary.json``: per subset and configuration, each algorithm's median and 5-95% range
    of the primary and secondary metric over the replicates, win shares (ties split evenly),
    the best configuration per algorithm, and a heatmap over two swept parameters.

    The heatmap shows, for each pair of values, the median of the primary metric over the
    replicates and over every value of the other swept parameters.
    """
    metrics = (plan.primary, plan.secondary)
    hm = _heatmap_axes(plan, heatmap)
    subsets: dict[str, Any] = {}
    for label in plan.subset_sizes:
        units = [u for u in plan.units if u.subset == label]
        by_cell: dict[int, list[Unit]] = {}
        for u in units:
            by_cell.setdefault(u.cell, []).append(u)
        configurations = []
        for cell, cu in sorted(by_cell.items()):
            algs = cu[0].algorithms
            entry: dict[str, Any] = {
                "cell": cell,
                "params": {k: _jsonable(plan.cells[cell][k]) for k in plan.grid},
                "theorem1_ok": not cu[0].violations,
                "n_replicates": len(cu),
                "algorithms": {},
            }
            wins = {m: dict.fromkeys(algs, 0.0) for m in metrics}
            for u in cu:
                m_all = results[u.key]["metrics"]
                for m in metrics:
                    w = _winners({a: m_all.get(a, {}).get(m) for a in algs})
                    for a in w:
                        wins[m][a] += 1.0 / len(w)
            for a in algs:
                vals = {
                    m: [results[u.key]["metrics"].get(a, {}).get(m) for u in cu] for m in metrics
                }
                diverged = sum(results[u.key]["diverged_at"].get(a) is not None for u in cu)
                entry["algorithms"][a] = {
                    **{m: _quantiles(vals[m]) for m in metrics},
                    "theorem1_ok": not any(v.startswith(f"{a}:") for v in cu[0].violations),
                    "diverged": diverged,
                    "win_share": {m: clean_float(wins[m][a] / len(cu)) for m in metrics}
                    if len(algs) > 1
                    else None,
                }
            configurations.append(entry)
        best: dict[str, Any] = {}
        all_algs = list(dict.fromkeys(a for c in configurations for a in c["algorithms"]))
        for a in all_algs:
            cands = [
                (c["algorithms"][a][plan.primary]["median"], c["cell"], c)
                for c in configurations
                if a in c["algorithms"] and c["algorithms"][a][plan.primary]["median"] is not None
            ]
            if not cands:
                best[a] = None
                continue
            _, cell, c = min(cands, key=lambda t: (t[0], t[1]))
            best[a] = {
                "cell": cell,
                "params": c["params"],
                plan.primary: c["algorithms"][a][plan.primary],
                plan.secondary: c["algorithms"][a][plan.secondary],
                "theorem1_ok": c["algorithms"][a]["theorem1_ok"],
            }
        entry_hm = None
        if hm is not None:
            x, y = hm
            xs, ys = plan.grid[x], plan.grid[y]
            values: dict[str, list[list[float | None]]] = {}
            for a in all_algs:
                grid_vals: list[list[float | None]] = []
                for yv in ys:
                    row: list[float | None] = []
                    for xv in xs:
                        pool = [
                            results[u.key]["metrics"].get(a, {}).get(plan.primary)
                            for u in units
                            if _jsonable(plan.cells[u.cell][x]) == xv
                            and _jsonable(plan.cells[u.cell][y]) == yv
                            and a in u.algorithms
                        ]
                        row.append(_quantiles(pool)["median"])
                    grid_vals.append(row)
                values[a] = grid_vals
            entry_hm = {"x": x, "y": y, "x_values": xs, "y_values": ys, "median": values}
        subsets[label] = {
            "size": plan.subset_sizes[label],
            "configurations": configurations,
            "best": best,
            "heatmap": entry_hm,
        }
    rep = plan.replicate_name
    outside = sorted({u.cell for u in plan.units if u.violations})
    messages = list(dict.fromkeys(m for u in plan.units for m in u.violations))
    return {
        "format": SUMMARY_FORMAT,
        "version": FORMAT_VERSION,
        "sentencing_cli_version": __version__,
        "study": plan.describe,
        "replicate": plan.replicate_name,
        "n_cells": len(plan.cells),
        "n_rows": len(plan.units),
        "theorem1": {"cells_outside": len(outside), "messages": messages},
        "quantiles": f"median and 5-95% range over the {rep}s (numpy linear interpolation)",
        "heatmap_note": f"the median {plan.primary} over the {rep}s and over every value"
        " of the other swept parameters",
        "subsets": subsets,
        "warning": OPTIMISM_WARNING if plan.kind == "cases" else OPTIMISM_WARNING_SIMULATION,
    }


def _heatmap_axes(plan: SweepPlan, heatmap: Sequence[str] | None) -> tuple[str, str] | None:
    if heatmap:
        names = [h.strip().replace("-", "_") for h in heatmap]
        if len(names) != 2 or names[0] == names[1]:
            raise ConfigError("--heatmap needs two different swept parameters, e.g. mu,beta1")
        for n in names:
            if n not in plan.grid:
                raise ConfigError(
                    f"--heatmap {n}: not a swept parameter"
                    f" (swept: {', '.join(plan.grid) or 'none'})"
                )
        return names[0], names[1]
    multi = [k for k, v in plan.grid.items() if len(v) > 1]
    return (multi[0], multi[1]) if len(multi) >= 2 else None


# ---------------------------------------------------------------------------------------------
# driver
def _execute(
    plan: SweepPlan,
    out: Path,
    *,
    heatmap: Sequence[str] | None,
    executor: Executor | None,
    workers: int | None,
    scheduler: str | None,
    force: bool,
    show_progress: bool,
    notify: Callable[[str], None],
    prepare: Callable[[], None] | None = None,
) -> dict[str, Any]:
    _heatmap_axes(plan, heatmap)  # refuse a bad --heatmap before any work
    plan_text = (
        json.dumps(
            {"format": PLAN_FORMAT, "version": FORMAT_VERSION, **plan.describe},
            indent=2,
            sort_keys=True,
        )
        + "\n"
    )
    if out.exists() and not out.is_dir():
        raise OutputExistsError(f"{out} exists and is not a folder")
    # One sweep at a time computes into this folder (a second one is refused, naming the first);
    # the final outputs are then committed as a whole folder by StagedDir, under its own lock.
    with output_lock(out / CACHE):
        old = out / PLAN
        if old.exists() and old.read_text(encoding="utf-8") != plan_text and not force:
            raise OutputExistsError(
                f"{out} holds a different sweep ({PLAN} differs); use another --out, or --force to"
                " replace its results"
            )
        (out / CACHE).mkdir(parents=True, exist_ok=True)
        write_text(old, plan_text, force=True)
        results: dict[str, dict[str, Any]] = {}
        todo: list[Unit] = []
        for u in plan.units:
            cached = _load_cached(out / CACHE / f"{u.key}.json")
            if cached is not None:
                results[u.key] = cached
            else:
                todo.append(u)
        if len(results):
            notify(f"resuming: {len(results):,} of {len(plan.units):,} cells already done")
        if todo and prepare is not None:
            prepare()
        own = executor is None and bool(todo)
        ex = make_executor(workers, scheduler) if own else executor
        try:
            with progress(len(plan.units), show_progress, "sweeping", unit="cells") as bar:
                bar.advance(len(results))
                if todo:
                    assert ex is not None
                    tasks = [u.task for u in todo]
                    for i, res in ex.run(tasks, plan.datasets):
                        u = todo[i]
                        text = _encode(res)
                        write_bytes(out / CACHE / f"{u.key}.json", text.encode("utf-8"), force=True)
                        results[u.key] = json.loads(text)
                        bar.advance(1)
        finally:
            if own and ex is not None:
                ex.close()
        # every result as read back from its cache file: fresh and resumed cells give the same bytes
        for u in plan.units:
            if u.key not in results:  # pragma: no cover - the executor returned every task
                raise RuntimeError(f"cell {u.key} has no result")
        summary = summarise(plan, results, heatmap)
        shutil.rmtree(
            out / DATA, ignore_errors=True
        )  # featurised orders: reproducible, can be large
        from sentencing_cli.report.sweep_report import render_sweep, sweep_outputs

        with StagedDir(out, sweep_outputs(summary), force=force, volatile=()) as stage:
            write_bytes(stage.path / CELLS, _parquet_bytes(cells_table(plan, results)), force=True)
            write_text(
                stage.path / SUMMARY,
                json.dumps(summary, indent=2, sort_keys=True, ensure_ascii=False) + "\n",
                force=True,
            )
            render_sweep(summary, stage.path)
        return summary


def sweep_cases(
    cases: str | Path,
    out: str | Path,
    *,
    grid: Mapping[str, Sequence[Any]] | Iterable[str] = (),
    base: Mapping[str, Any] | None = None,
    algorithms: Sequence[str] | str = PAPER_ALGORITHMS,
    orders: int = 0,
    order_seed: int = 0,
    order_scheme: str | None = None,
    subsets: str | None = None,
    features: str | Path | None = None,
    heatmap: Sequence[str] | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    executor: Executor | None = None,
    batch_size: int = DEFAULT_BATCH_SIZE,
    force: bool = False,
    show_progress: bool = False,
    notify: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Sweep a case table: every grid cell on every order of every subset; write ``out``.

    Writes ``cells.parquet``, ``summary.json``, ``report.md``, ``report.html`` and the heatmap
    figures; ``cells/<hash>.json`` keeps each finished cell (a rerun skips them) and
    ``sweep.json`` the plan (a different sweep into the same folder is refused without
    ``force``). ``notify`` receives the one-line notices (Theorem 1, resuming, featurising).

    Args:
        grid: ``{"mu": [0.1, 0.3]}`` or ``["mu=0.1,0.3"]`` (see :func:`parse_grid`).
        base: fixed engine options (``None`` values ignored); a swept one is refused.
        algorithms: the step-size rules run side by side in every cell (unless swept).
        orders, order_seed, order_scheme: ``orders`` random orders besides the table's own.
        subsets: a column; one sweep per value (``tier`` and ``year`` are derived).
        workers, scheduler, executor: where cells run (:func:`~.executors.make_executor`).

    Returns:
        The summary (the content of ``summary.json``).
    """
    notify = notify or (lambda _msg: None)
    if executor is None:
        check_executor(workers, scheduler)
    if not isinstance(grid, Mapping):
        grid = parse_grid(list(grid), sweepable("cases"))
    base = dict(base or {})
    clash = sorted(k for k, v in base.items() if v is not None and k in grid)
    if clash:
        raise ConfigError(f"{clash[0]} is both swept (--grid) and fixed; give it once")
    algs = parse_algorithms(algorithms)
    out = Path(out)
    plan, featurise = plan_cases(
        cases,
        out,
        grid=grid,
        base=base,
        algorithms=algs,
        orders=orders,
        order_seed=order_seed,
        order_scheme=order_scheme,
        subsets=subsets,
        features=features,
        batch_size=batch_size,
        notify=notify,
    )
    _warn_theorem(plan, notify)
    return _execute(
        plan,
        out,
        heatmap=heatmap,
        executor=executor,
        workers=workers,
        scheduler=scheduler,
        force=force,
        show_progress=show_progress,
        notify=notify,
        prepare=featurise,
    )


def _warn_theorem(plan: SweepPlan, notify: Callable[[str], None]) -> None:
    outside = {u.cell for u in plan.units if u.violations}
    if not outside:
        return
    messages = list(dict.fromkeys(m for u in plan.units for m in u.violations))
    notify(
        f"warning: {len(outside)} of {len(plan.cells)} cells are outside Theorem 1's conditions"
        f" (run, and flagged in {CELLS}): " + "; ".join(messages)
    )


def sweep_simulation(
    kind: str,
    out: str | Path,
    *,
    grid: Mapping[str, Sequence[Any]] | Iterable[str] = (),
    seed: int = 0,
    seeds: int = 1,
    n: int | None = None,
    examples: Sequence[str] | None = None,
    heatmap: Sequence[str] | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    executor: Executor | None = None,
    force: bool = False,
    show_progress: bool = False,
    notify: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Sweep one of the paper's simulations (``control`` or ``examples``) over a grid and seeds.

    Seeds ``seed .. seed + seeds - 1`` are the replicates (both algorithms see the same
    disturbance or stream for a seed); for ``examples`` every example is a subset. The primary
    metric is the final average regret. Outputs as in :func:`sweep_cases`.
    """
    from sentencing_cli.simulate.runner import seed_list

    notify = notify or (lambda _msg: None)
    if executor is None:
        check_executor(workers, scheduler)
    if not isinstance(grid, Mapping):
        grid = parse_grid(list(grid), sweepable(kind))
    if n is not None and n < 1:
        raise ConfigError(f"--n must be >= 1, got {n}")
    if n is not None and "n" in grid:
        raise ConfigError("n is both swept (--grid) and fixed (--n); give it once")
    plan = plan_simulation(kind, grid=grid, seeds=seed_list(seed, seeds), n=n, examples=examples)
    from sentencing_cli.simulate.control import ControlConfig
    from sentencing_cli.simulate.examples import ExampleSettings

    for i, p in enumerate(plan.params):
        if kind == "control":
            cfgs = {a: ControlConfig(**p).engine_config(a) for a in PAPER_ALGORITHMS}
        else:
            st = ExampleSettings(**{k: v for k, v in p.items() if k != "n"})
            cfgs = {a: st.engine_config("linear", "squared", a) for a in PAPER_ALGORITHMS}
        msgs = _theorem_messages(cfgs)
        for u in plan.units:
            if u.cell == i:
                u.violations = msgs
    _warn_theorem(plan, notify)
    return _execute(
        plan,
        Path(out),
        heatmap=heatmap,
        executor=executor,
        workers=workers,
        scheduler=scheduler,
        force=force,
        show_progress=show_progress,
        notify=notify,
    )

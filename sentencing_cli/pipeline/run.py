"""``run``: the main job, replay plus report into one folder, with the paper's defaults.

Without a table it runs on the bundled 5,000-case synthetic sample into ``reports/sample/``;
with one, into ``reports/<table name>/``. The replay folder and the report are staged together
and committed at the end, so an interrupted run leaves the target as it was.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sentencing_cli.data.limits import DEFAULT_BATCH_SIZE
from sentencing_cli.data.paths import sample_dir
from sentencing_cli.engine.config import EngineConfig, engine_configs
from sentencing_cli.errors import DataError, OutputExistsError
from sentencing_cli.io.atomic import StagedDir
from sentencing_cli.io.runfolder import REPLAY_OWNS, replay_outputs
from sentencing_cli.pipeline.replay import replay_to_dir

__all__ = ["RunResult", "default_target", "run"]

#: Where ``run`` writes when no ``out`` is given: ``reports/<name>/``.
REPORTS_DIR = Path("reports")


def default_target(cases: str | Path | None) -> tuple[Path, Path]:
    """The table and the output folder ``run`` uses: the bundled sample into
    ``reports/sample/`` when no table is given, else ``reports/<table stem>/``.

    >>> default_target("court/2023.csv")
    (PosixPath('court/2023.csv'), PosixPath('reports/2023'))
    >>> default_target(None)[1]
    PosixPath('reports/sample')
    """
    if cases is None:
        return sample_dir() / "cases.csv", REPORTS_DIR / "sample"
    path = Path(cases)
    return path, REPORTS_DIR / path.stem


RunResult = dict[str, Any]


def _check_same_table(target: Path, table: Path) -> None:
    """The default folder ``reports/<stem>/`` of another table with the same stem (``c.csv``
    then ``c.parquet``) is not replaced silently: refuse, naming both and what to pass.

    >>> _check_same_table(Path("no/such/folder"), Path("c.csv"))  # nothing there yet: fine
    """
    from sentencing_cli.io.runfolder import MANIFEST, read_manifest

    if not (target / MANIFEST).is_file():
        return
    try:
        previous = read_manifest(target)["input"]["path"]
    except (DataError, KeyError, TypeError):
        return  # not our manifest: the staged writer refuses it as an existing output
    if Path(previous).resolve() != table.resolve():
        raise OutputExistsError(
            f"{target} holds the report of {previous}, not of {table}; give this table its own"
            f" folder with --out (or replace that report with --force)"
        )


def run(
    cases: str | Path | None = None,
    out: str | Path | None = None,
    configs: dict[str, EngineConfig] | None = None,
    *,
    features: str | Path | None = None,
    batch_size: int = DEFAULT_BATCH_SIZE,
    force: bool = False,
    show_progress: bool = False,
    encoding: str | None = None,
    references: bool = True,
) -> RunResult:
    """Replay a table through each algorithm and write the report, into one folder.

    Args:
        cases: the case table (default: the bundled sample).
        out: the output folder (default: :func:`default_target`).
        configs: one engine configuration per algorithm (default: the paper's sentencing
            configuration, proposed and classical, from
            :func:`~sentencing_cli.engine.config.engine_configs`).
        features: a TOML feature spec (default: the bundled one).
        batch_size: cases per record batch.
        force: replace existing outputs that differ.
        show_progress: draw a progress bar on standard error.
        encoding: the text encoding of a CSV or JSON Lines table (default: the spec's, UTF-8).
        references: also replay the references, for the report's league table
            (:func:`~sentencing_cli.pipeline.replay.replay_to_dir`).

    Returns:
        ``{"out": folder, "manifest": ..., "metrics": ...}``.

    Raises:
        DataError: the table is missing or unusable (checked before any output is touched).
        OutputExistsError: an output differs from what exists and ``force`` is false.
    """
    from sentencing_cli.report.figure_pool import figure_pool
    from sentencing_cli.report.render import report_outputs, write_report

    path, default = default_target(cases)
    target = Path(out) if out is not None else default
    if not path.exists():
        raise DataError(f"{path}: no such file")
    if out is None and not force:
        _check_same_table(target, path)
    configs = configs if configs is not None else engine_configs()
    outputs = replay_outputs(configs, references=references) + report_outputs()
    # the report's figure workers start now and import Matplotlib while the replay runs; they
    # are stopped before the staged folder is committed or removed
    with StagedDir(target, outputs, force=force, owns=REPLAY_OWNS) as stage, figure_pool():
        manifest = replay_to_dir(
            path,
            stage.path,
            configs,
            features=features,
            batch_size=batch_size,
            show_progress=show_progress,
            staged=False,
            encoding=encoding,
            references=references,
        )
        metrics = write_report(stage.path, stage.path, staged=False)
    return {"out": target, "manifest": manifest, "metrics": metrics}

"""The files of a run folder, written by ``sentencing replay`` and read by ``sentencing report``.

One home for their names and for the manifest's format, so that the writer
(:mod:`sentencing_cli.pipeline.replay`) and the readers (:mod:`sentencing_cli.report`) cannot
drift apart:

* ``predictions.parquet``: one row per case, the prediction each algorithm made before learning;
* ``state_<algorithm>.json``: each algorithm's final engine state (``EngineState``);
* ``manifest.json``: configuration, input SHA-256, row counts, versions and times;
* ``references.parquet``: the predictions of the references replayed beside the algorithms
  (``pred_<reference>`` columns, same rows in the same order), for the report's league table.

>>> replay_outputs(["proposed", "classical"])
['predictions.parquet', 'manifest.json', 'state_proposed.json', 'state_classical.json']
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from sentencing_cli.errors import DataError
from sentencing_cli.io.jsonio import loads

#: Prefix of the ``predictions.parquet`` columns that carry a generic table's ``[report] by``
#: and ``group`` columns (``by:charge``).
BY_PREFIX = "by:"
#: Prefix of the ``predictions.parquet`` columns that carry each case's 0/1 circumstance flags
#: (``flag:surrender``; a generic table's declared ``[features] flags``), for the report's bias
#: by circumstance and its table of the worst predictions.
FLAG_PREFIX = "flag:"

__all__ = [
    "BY_PREFIX",
    "FLAG_PREFIX",
    "MANIFEST",
    "MANIFEST_FORMAT",
    "MANIFEST_VERSION",
    "PREDICTIONS",
    "REFERENCES",
    "REPLAY_OWNS",
    "REPORT_OWNS",
    "read_manifest",
    "replay_outputs",
    "state_file",
]

PREDICTIONS = "predictions.parquet"
REFERENCES = "references.parquet"
MANIFEST = "manifest.json"
MANIFEST_FORMAT = "sentencing-cli/replay-manifest"
MANIFEST_VERSION = 1
#: The top-level names a replay owns in its folder (for any set of algorithms).
REPLAY_OWNS: tuple[str, ...] = (PREDICTIONS, MANIFEST, "state_*.json", REFERENCES)
#: The top-level names of a report (those of ``report.render.report_outputs()``, without
#: importing matplotlib here; a test keeps the two in step). A replay owns them too: a report
#: left beside new predictions would describe other data.
REPORT_OWNS: tuple[str, ...] = ("metrics.json", "report.md", "report.html", "figures", "tables")


def state_file(algorithm: str) -> str:
    """``state_<algorithm>.json``."""
    return f"state_{algorithm}.json"


def replay_outputs(algorithms: Iterable[str], references: bool = False) -> list[str]:
    """The files a replay writes, relative to its folder (``references.parquet`` too when the
    references are replayed)."""
    out = [PREDICTIONS, MANIFEST, *(state_file(a) for a in algorithms)]
    return [*out, REFERENCES] if references else out


def read_manifest(folder: str | Path) -> dict[str, Any]:
    """Read and check ``manifest.json`` of a replay folder."""
    p = Path(folder) / MANIFEST
    if not Path(folder).is_dir():
        raise DataError(f"{folder}: no such replay folder")
    try:
        data = loads(p.read_text(encoding="utf-8"), str(p))
    except FileNotFoundError:
        raise DataError(
            f"{p}: missing; is {folder} a folder written by `sentencing replay`?"
        ) from None
    except UnicodeDecodeError as exc:
        raise DataError(f"{p}: not a valid manifest ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        raise DataError(f"{p}: not a sentencing-cli replay manifest")
    if data.get("version") != MANIFEST_VERSION:
        raise DataError(
            f"{p}: unsupported manifest version {data.get('version')!r}"
            f" (this sentencing-cli reads version {MANIFEST_VERSION})"
        )
    _check_manifest(data, p)
    return data


def _check_manifest(data: dict[str, Any], p: Path) -> None:
    """The fields a report reads, with the right types (``file:field: ...`` otherwise)."""

    def need(value: Any, types: tuple[type, ...], where: str, what: str) -> Any:
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
            raise DataError(f"{p}:{where}: expected {what}, got {json.dumps(value)[:40]}")
        return value

    number = (int, float)
    need(data.get("input"), (dict,), "input", "an object")
    need(data["input"].get("path"), (str,), "input.path", "a string")
    need(data["input"].get("sha256"), (str,), "input.sha256", "a string")
    config = need(data.get("config"), (dict,), "config", "an object")
    algorithms = need(config.get("algorithms"), (list,), "config.algorithms", "a list of names")
    if not algorithms or not all(isinstance(a, str) and a.isidentifier() for a in algorithms):
        raise DataError(f"{p}:config.algorithms: expected a non-empty list of algorithm names")
    engine = need(config.get("engine", {}), (dict,), "config.engine", "an object")
    for a, c in engine.items():
        need(c, (dict,), f"config.engine.{a}", "an object")
        for key in ("model", "loss"):
            need(c.get(key), (str,), f"config.engine.{a}.{key}", "a string")
        for key in ("mu", "beta1", "beta2", "beta3", "r0", "noise_sd", "theta0"):
            need(c.get(key), number, f"config.engine.{a}.{key}", "a number")
    if engine and algorithms[0] not in engine:
        raise DataError(f"{p}:config.engine: no configuration for {algorithms[0]}")
    need(config.get("offset"), (str, type(None)), "config.offset", "a string or null")
    rows = need(data.get("rows", {}), (dict,), "rows", "an object")
    for key in ("first_judgment_date", "last_judgment_date"):
        need(rows.get(key), (str, type(None)), f"rows.{key}", "a string or null")

"""The files of a run folder, written by ``sentencing replay`` and read by ``sentencing report``.

One home for their names and for the manifest's format, so that the writer
(:mod:`sentencing_cli.pipeline.replay`) and the readers (:mod:`sentencing_cli.report`) cannot
drift apart:

* ``predictions.parquet``: one row per case, the prediction each algorithm made before learning;
* ``state_<algorithm>.json``: each algorithm's final engine state (``EngineState``);
* ``manifest.json``: configuration, input SHA-256, row counts, versions and times.

>>> replay_outputs(["proposed", "classical"])
['predictions.parquet', 'manifest.json', 'state_proposed.json', 'state_classical.json']
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from sentencing_cli.errors import DataError
from sentencing_cli.io.jsonio import loads

__all__ = [
    "MANIFEST",
    "MANIFEST_FORMAT",
    "MANIFEST_VERSION",
    "PREDICTIONS",
    "read_manifest",
    "replay_outputs",
    "state_file",
]

PREDICTIONS = "predictions.parquet"
MANIFEST = "manifest.json"
MANIFEST_FORMAT = "sentencing-cli/replay-manifest"
MANIFEST_VERSION = 1


def state_file(algorithm: str) -> str:
    """``state_<algorithm>.json``."""
    return f"state_{algorithm}.json"


def replay_outputs(algorithms: Iterable[str]) -> list[str]:
    """The files a replay writes, relative to its folder."""
    return [PREDICTIONS, MANIFEST, *(state_file(a) for a in algorithms)]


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
    return data

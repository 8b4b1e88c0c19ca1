"""Regression on the bundled sample: every number in metrics.json against the committed baseline.

Tolerance: counts and strings exactly; floats within rtol = 1e-6, atol = 1e-9. The replay is
deterministic on one machine; the tolerance only absorbs floating-point differences between
platforms. Regenerate the baseline deliberately (see reports/README.md):
``python -m sentencing_cli run --force``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from sentencing_cli.data.paths import sample_dir
from sentencing_cli.engine import config as engine_config
from sentencing_cli.pipeline import replay as rp
from sentencing_cli.report import render as rep

BASELINE = Path(__file__).resolve().parent.parent / "reports" / "sample" / "metrics.json"
RTOL, ATOL = 1e-6, 1e-9


def _leaves(obj: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(obj, dict):
        out: dict[str, Any] = {}
        for k, v in obj.items():
            out.update(_leaves(v, f"{prefix}/{k}"))
        return out
    if isinstance(obj, list):
        out = {}
        for i, v in enumerate(obj):
            out.update(_leaves(v, f"{prefix}[{i}]"))
        return out
    return {prefix: obj}


@pytest.fixture(scope="module")
def fresh(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("regression") / "sample"
    rp.replay_to_dir(sample_dir() / "cases.csv", out, engine_config.engine_configs())
    return rep.write_report(out)


def test_every_metric_matches_the_baseline(fresh: dict[str, Any]) -> None:
    base = _leaves(json.loads(BASELINE.read_text(encoding="utf-8")))
    new = _leaves(json.loads(json.dumps(fresh)))
    assert sorted(new) == sorted(base), "the set of metrics changed; regenerate the baseline"
    moved = []
    for key, b in base.items():
        v = new[key]
        if isinstance(b, float) and isinstance(v, float):
            if not math.isclose(v, b, rel_tol=RTOL, abs_tol=ATOL):
                moved.append(f"{key}: baseline {b!r}, now {v!r}")
        elif v != b:
            moved.append(f"{key}: baseline {b!r}, now {v!r}")
    assert not moved, (
        "results moved (regenerate deliberately, see reports/README.md):\n" + "\n".join(moved[:20])
    )


def test_baseline_is_the_papers_configuration() -> None:
    base = json.loads(BASELINE.read_text(encoding="utf-8"))
    for alg in ("proposed", "classical"):
        cfg = base["config"][alg]
        assert cfg["model"] == "saturated"
        assert cfg["rule"] == alg
        assert (cfg["mu"], cfg["beta1"], cfg["beta2"], cfg["beta3"]) == (0.3, 0.5, 0.51, 2.0)
        assert (cfg["noise_sd"], cfg["theta0"]) == (5.0, 0.0)

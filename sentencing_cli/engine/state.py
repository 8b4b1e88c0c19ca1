"""The engine state: ``theta``, ``r``, ``k`` and the configuration, as a small JSON document.

A state is everything needed to continue a replay: replaying a table in chunks, feeding each
chunk's final state into the next, gives results identical, bit for bit, to one pass. States are
saved as JSON (never pickle) with a format name and version; unknown versions are refused.
Floats are written with Python's shortest round-tripping ``repr``, so a saved and reloaded state
continues exactly.

>>> import numpy as np
>>> s = EngineState.initial(EngineConfig(), 3)
>>> s.theta, s.r, s.k
(array([0., 0., 0.]), 2.0, 0)
>>> EngineState.from_json(s.to_json()) == s
True
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sentencing_cli.engine.config import EngineConfig
from sentencing_cli.errors import ConfigError, StateError

FORMAT = "sentencing-cli/engine-state"
#: Version 2 adds ``aux``, the algorithm's own state (adagrad's sums, rls's ``P``, a reference's
#: multiset). A state without ``aux`` (the paper's two rules) is still written as version 1, the
#: same bytes as before, so that older readers load it; both versions are read.
VERSION = 2
VERSIONS = (1, 2)


def parse_json(text: str, source: str) -> Any:
    """``json.loads``, with a :class:`StateError` naming ``source:line:column`` on bad JSON, and
    on JSON nested too deeply for the parser or with integers of more digits than Python
    converts (a state file never holds either).

    >>> parse_json("[" * 5000 + "]" * 5000, "s.json")
    Traceback (most recent call last):
    ...
    sentencing_cli.errors.StateError: s.json: not usable JSON (values nested too deeply)
    """
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise StateError(f"{source}:{exc.lineno}:{exc.colno}: not valid JSON ({exc.msg})") from None
    except RecursionError:
        raise StateError(f"{source}: not usable JSON (values nested too deeply)") from None
    except ValueError:  # more digits than sys.get_int_max_str_digits()
        raise StateError(f"{source}: not usable JSON (a number with too many digits)") from None


def _count(value: Any, name: str) -> int:
    """A JSON count: an integer (a float with an integral value is accepted), not a bool."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__}")
    if isinstance(value, float) and not value.is_integer():
        raise ValueError(f"{name} must be an integer, got {value!r}")
    return int(value)


@dataclass
class EngineState:
    """The state of one SG algorithm after ``k`` updates.

    Attributes:
        config: the algorithm's configuration.
        theta: current estimate ``theta_k``, shape ``(d,)``.
        r: ``r_k`` of the step-size rule (``r_0`` before any update).
        k: number of updates made (cases learned from).
        n_seen: number of cases replayed, including those predicted but not learned from.
        feature_names: optional names of the ``d`` coordinates of ``theta``.
        meta: free JSON-ready data carried along (e.g. the featuriser's vocabulary, last date).
        aux: the algorithm's own state, JSON-ready (empty for the paper's two rules):
            ``adagrad`` ``{"G": [d sums of g_j^2]}``; ``rls`` ``{"P": d x d}``; ``mean``
            ``{"sum", "compensation", "count"}``; ``median`` ``{"values", "counts"}``;
            ``group_median`` ``{"overall": ..., "groups": {name: ...}}``; ``hindsight_ols``
            ``{"fitted": bool}`` (``theta`` holds the fit).
    """

    config: EngineConfig
    theta: np.ndarray
    r: float
    k: int = 0
    n_seen: int = 0
    feature_names: list[str] | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    aux: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.theta = np.array(self.theta, dtype=np.float64, copy=True).reshape(-1)
        self.r = float(self.r)
        if self.feature_names is not None and len(self.feature_names) != self.theta.size:
            raise StateError(
                f"state has {self.theta.size} coefficients"
                f" but {len(self.feature_names)} feature names"
            )

    @classmethod
    def initial(
        cls,
        config: EngineConfig,
        dim: int,
        *,
        theta0: np.ndarray | None = None,
        feature_names: list[str] | None = None,
    ) -> EngineState:
        """The state before any case: ``theta_0`` (``config.theta0`` everywhere unless given)
        and ``r_0``."""
        if dim < 1:
            raise ConfigError(f"the parameter dimension must be >= 1, got {dim}")
        if theta0 is None:
            theta = np.full(dim, config.theta0)
        else:
            theta = np.asarray(theta0, dtype=np.float64).reshape(-1)
            if theta.size != dim:
                raise ConfigError(f"theta0 has {theta.size} entries, expected {dim}")
            if not np.all(np.isfinite(theta)):
                raise ConfigError("theta0 must be finite")
        return cls(
            config, theta, config.r_initial, 0, 0, feature_names, aux=initial_aux(config, dim)
        )

    @property
    def dim(self) -> int:
        """The parameter dimension ``d``."""
        return int(self.theta.size)

    def copy(self) -> EngineState:
        """A deep copy (``theta`` and ``meta`` not shared)."""
        return EngineState.from_dict(self.to_dict())

    def coefficients(self) -> dict[str, float]:
        """``theta`` by feature name (``x0, x1, ...`` when names are unknown)."""
        names = self.feature_names or [f"x{i}" for i in range(self.dim)]
        return {n: float(v) for n, v in zip(names, self.theta, strict=True)}

    # ---------------------------------------------------------------- serialisation
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (format, version, config, theta, r, k, ...)."""
        out = {
            "format": FORMAT,
            "version": VERSION if self.aux else 1,
            "config": self.config.to_dict(),
            "theta": [float(v) for v in self.theta],
            "r": self.r,
            "k": int(self.k),
            "n_seen": int(self.n_seen),
            "feature_names": None if self.feature_names is None else list(self.feature_names),
            "meta": json.loads(json.dumps(self.meta)),
        }
        if self.aux:
            out["aux"] = _json_ready(self.aux)
        return out

    @classmethod
    def from_dict(cls, data: Any, source: str = "state") -> EngineState:
        """Rebuild a state from :meth:`to_dict` output, refusing anything malformed."""
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise StateError(f"{source}: not a sentencing-cli engine state (format != {FORMAT!r})")
        if data.get("version") not in VERSIONS:
            raise StateError(
                f"{source}: unsupported state version {data.get('version')!r}"
                f" (this sentencing-cli reads versions {', '.join(map(str, VERSIONS))})"
            )
        try:
            if not isinstance(data["config"], dict):
                raise TypeError(f"config must be an object, got {type(data['config']).__name__}")
            config = EngineConfig.from_dict(dict(data["config"]))
            if not isinstance(data["theta"], list):
                raise TypeError("theta must be a list of numbers")
            theta = np.asarray(data["theta"], dtype=np.float64)
            r = float(data["r"])
            k, n_seen = _count(data["k"], "k"), _count(data.get("n_seen", data["k"]), "n_seen")
            names = data.get("feature_names")
            if names is not None and (
                not isinstance(names, list) or not all(isinstance(n, str) for n in names)
            ):
                raise TypeError("feature_names must be a list of strings")
            if not isinstance(data.get("meta") or {}, dict):
                raise TypeError("meta must be an object")
            meta = dict(data.get("meta") or {})
            if not isinstance(data.get("aux") or {}, dict):
                raise TypeError("aux must be an object")
            aux = dict(data.get("aux") or {})
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise StateError(f"{source}: malformed state ({exc})") from None
        if theta.ndim != 1 or theta.size == 0 or not np.all(np.isfinite(theta)):
            raise StateError(f"{source}: theta must be a non-empty list of finite numbers")
        if not (math.isfinite(r) and r > 0) or k < 0 or n_seen < k:
            raise StateError(f"{source}: r must be finite and > 0, and 0 <= k <= n_seen")
        problem = _check_aux(config, theta.size, aux)
        if problem:
            raise StateError(f"{source}: malformed {config.rule} state ({problem})")
        if not aux:
            aux = initial_aux(config, theta.size)  # a version-1 state of a rule that needs none
        return cls(config, theta, r, k, n_seen, names, meta, aux)

    def to_json(self) -> str:
        """The state as a JSON document (indented, stable key order)."""
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"

    @classmethod
    def from_json(cls, text: str, source: str = "state") -> EngineState:
        """Parse :meth:`to_json` output."""
        return cls.from_dict(parse_json(text, source), source)

    @classmethod
    def load(cls, path: str | Path) -> EngineState:
        """Read a state file written by :meth:`to_json`."""
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise StateError(f"{p}: no such state file") from None
        except UnicodeDecodeError:
            raise StateError(f"{p}: not a UTF-8 JSON state file") from None
        return cls.from_json(text, str(p))

    def aux_array(self) -> np.ndarray:
        """The learner's own state as the kernel wants it (a flat float64 array, a copy)."""
        if "G" in self.aux:
            return np.array(self.aux["G"], dtype=np.float64).reshape(-1)
        if "P" in self.aux:
            return np.array(self.aux["P"], dtype=np.float64).reshape(-1)
        return np.empty(0)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, EngineState):
            return NotImplemented
        return self.to_dict() == other.to_dict()


def initial_aux(config: EngineConfig, dim: int) -> dict[str, Any]:
    """The algorithm's own state before any case (see :class:`EngineState`).

    >>> initial_aux(EngineConfig(rule="rls", rls_delta=2.0), 2)
    {'P': [[2.0, 0.0], [0.0, 2.0]]}
    """
    rule = config.rule
    if rule == "adagrad":
        return {"G": [0.0] * dim}
    if rule == "rls":
        return {"P": (config.rls_delta * np.eye(dim)).tolist()}
    if rule == "mean":
        return {"sum": 0.0, "compensation": 0.0, "count": 0}
    if rule == "median":
        return {"values": [], "counts": []}
    if rule == "group_median":
        return {"overall": {"values": [], "counts": []}, "groups": {}}
    if rule == "hindsight_ols":
        return {"fitted": False}
    return {}


def _check_aux(config: EngineConfig, dim: int, aux: dict[str, Any]) -> str | None:
    """Why ``aux`` does not fit the algorithm (``None`` if it does)."""
    from sentencing_cli.engine.references import MedianState

    rule = config.rule
    try:
        if rule == "adagrad" and aux:
            g = np.asarray(aux["G"], np.float64)
            if g.shape != (dim,) or not np.isfinite(g).all() or (g < 0).any():
                return f"G must be {dim} finite sums >= 0"
        elif rule == "rls" and aux:
            p = np.asarray(aux["P"], np.float64)
            if p.shape != (dim, dim) or not np.isfinite(p).all():
                return f"P must be a finite {dim} x {dim} matrix"
        elif rule == "mean" and aux:
            if int(aux["count"]) < 0 or not math.isfinite(float(aux["sum"])):
                return "sum must be finite and count >= 0"
            float(aux["compensation"])
        elif rule == "median" and aux:
            MedianState.from_dict(aux)
        elif rule == "group_median" and aux:
            MedianState.from_dict(aux["overall"])
            for v in dict(aux["groups"]).values():
                MedianState.from_dict(v)
        elif rule == "hindsight_ols" and aux:
            bool(aux["fitted"])
        elif aux and rule not in ("adagrad", "rls", "mean", "median", "group_median",
                                  "hindsight_ols"):  # fmt: skip
            return "this algorithm keeps no aux state"
    except (KeyError, TypeError, ValueError) as exc:
        return str(exc)
    return None


def _json_ready(value: Any) -> Any:
    """Arrays and numpy scalars to lists and Python numbers, recursively."""
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_ready(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value

"""The fitted-model file written by ``sentencing fit``: every algorithm's state plus the
featuriser. ("Model" alone, in this project, names the predictor family ``f``; see
:mod:`sentencing_cli.engine.models`.)

A JSON document (never pickle) with a format name and a version; unknown versions are refused.
It holds what a later ``sentencing fit --resume`` needs to continue exactly where the fit
stopped: one :class:`~sentencing_cli.engine.state.EngineState` per algorithm, the causal
featuriser's vocabulary, and the last case replayed (so that older cases can be refused).

>>> from sentencing_cli.engine.config import EngineConfig
>>> from sentencing_cli.engine.state import EngineState
>>> m = FittedModel(
...     {"proposed": EngineState.initial(EngineConfig(), 2)}, {}, "2020-01-01", "a", 1, []
... )
>>> FittedModel.from_json(m.to_json()).last_case_id
'a'
>>> FittedModel.from_json('{"format": "sentencing-cli/model", "version": 99}', "m.json")
Traceback (most recent call last):
...
sentencing_cli.errors.StateError: m.json: unsupported model version 99 ...
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sentencing_cli.engine.config import EngineConfig
from sentencing_cli.engine.state import EngineState
from sentencing_cli.errors import SentencingError, StateError
from sentencing_cli.io.jsonio import dumps, loads

__all__ = ["FORMAT", "VERSION", "FittedModel", "load_fitted", "load_model"]

FORMAT = "sentencing-cli/model"
VERSION = 1


@dataclass
class FittedModel:
    """A fitted model: states by algorithm, featuriser state, and where the fit stopped."""

    states: dict[str, EngineState]
    featuriser: dict[str, Any]
    last_judgment_date: str | None
    last_case_id: str | None
    n_cases: int
    sources: list[str]

    @property
    def feature_spec(self) -> dict[str, Any] | None:
        """The feature spec the model was fitted with, as its TOML dict (None in files written
        before the spec was saved with the featuriser)."""
        spec = self.featuriser.get("spec")
        return spec if isinstance(spec, dict) else None

    @classmethod
    def from_states(cls, states: dict[str, EngineState], source: str) -> FittedModel:
        """A model from a replay's final states (``state_<algorithm>.json``), which carry the
        featuriser and the last case in their ``meta``; refused if they do not."""
        first = next(iter(states.values()))
        meta = first.meta
        if not isinstance(meta.get("featuriser"), dict):
            raise StateError(
                f"{source}: this engine state carries no featuriser (it was not written by"
                " `sentencing replay`); pass a model file from `sentencing fit`"
            )
        if any(s.meta.get("featuriser") != meta["featuriser"] for s in states.values()):
            raise StateError(f"{source}: the states were written with different featurisers")
        sha = meta.get("source_sha256")
        return cls(
            states=states,
            featuriser=dict(meta["featuriser"]),
            last_judgment_date=meta.get("last_judgment_date"),
            last_case_id=meta.get("last_case_id"),
            n_cases=first.n_seen,
            sources=[str(sha)] if sha else [],
        )

    @property
    def configs(self) -> dict[str, EngineConfig]:
        """The engine configuration of each algorithm."""
        return {a: s.config for a, s in self.states.items()}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "format": FORMAT,
            "version": VERSION,
            "algorithms": {a: s.to_dict() for a, s in self.states.items()},
            "featuriser": self.featuriser,
            "last_judgment_date": self.last_judgment_date,
            "last_case_id": self.last_case_id,
            "n_cases": self.n_cases,
            "sources_sha256": list(self.sources),
        }

    def to_json(self) -> str:
        """Indented JSON; floats in shortest round-trip form (exact resume)."""
        return dumps(self.to_dict(), ensure_ascii=False)

    @classmethod
    def from_json(cls, text: str, source: str = "model") -> FittedModel:
        """Parse :meth:`to_json` output, refusing anything malformed or of another version."""
        data = loads(text, source, StateError)
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise StateError(f"{source}: not a sentencing-cli model file (format != {FORMAT!r})")
        if data.get("version") != VERSION:
            raise StateError(
                f"{source}: unsupported model version {data.get('version')!r}"
                f" (this sentencing-cli reads version {VERSION})"
            )
        try:
            algs = data["algorithms"]
            if not isinstance(algs, dict) or not algs:
                raise ValueError("no algorithm states")
            states = {str(a): EngineState.from_dict(s, f"{source}: {a}") for a, s in algs.items()}
            for key in ("last_judgment_date", "last_case_id"):
                if not isinstance(data.get(key), str | None):
                    raise StateError(f"{source}:{key}: expected a string or null")
            n_cases = data.get("n_cases", 0)
            if isinstance(n_cases, bool) or not isinstance(n_cases, int) or n_cases < 0:
                raise StateError(f"{source}:n_cases: expected a count (an integer >= 0)")
            if not isinstance(data["featuriser"], dict):
                raise StateError(f"{source}:featuriser: expected an object")
            sources = data.get("sources_sha256", [])
            if not isinstance(sources, list) or not all(isinstance(s, str) for s in sources):
                raise StateError(f"{source}:sources_sha256: expected a list of strings")
            return cls(
                states=states,
                featuriser=dict(data["featuriser"]),
                last_judgment_date=data.get("last_judgment_date"),
                last_case_id=data.get("last_case_id"),
                n_cases=n_cases,
                sources=list(sources),
            )
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, StateError):
                raise
            raise StateError(f"{source}: malformed model file ({exc})") from None


def load_fitted(path: str | Path) -> FittedModel:
    """Read a model file written by ``sentencing fit``."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise StateError(f"{p}: no such model file") from None
    except IsADirectoryError:
        raise StateError(f"{p}: is a folder, expected a model file") from None
    except UnicodeDecodeError:
        raise StateError(f"{p}: not a UTF-8 JSON model file") from None
    return FittedModel.from_json(text, str(p))


def load_model(path: str | Path) -> FittedModel:
    """Read what ``predict`` and ``fit --resume`` accept, as a :class:`FittedModel`:

    * a model file written by ``sentencing fit`` (every algorithm);
    * one ``state_<algorithm>.json`` of a replay folder (that algorithm alone);
    * a replay folder itself (every ``state_<algorithm>.json`` its manifest lists).

    Anything else is refused with a one-line :class:`StateError` that says what to pass.
    """
    from sentencing_cli.engine.state import FORMAT as STATE_FORMAT
    from sentencing_cli.io.runfolder import MANIFEST, read_manifest, state_file

    p = Path(path)
    if p.is_dir():
        if not (p / MANIFEST).is_file():
            raise StateError(
                f"{p}: is a folder without {MANIFEST}; pass a model file from `sentencing fit`,"
                " a replay folder or one of its state_<algorithm>.json"
            )
        try:
            algorithms = list(read_manifest(p)["config"]["algorithms"])
        except (KeyError, TypeError) as exc:
            raise StateError(f"{p / MANIFEST}: no algorithm list ({exc})") from None
        except SentencingError as exc:
            raise StateError(str(exc)) from None
        states = {}
        for a in algorithms:
            states[a] = _load_state(p / state_file(a))
        return FittedModel.from_states(states, str(p))
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise StateError(f"{p}: no such model file") from None
    except UnicodeDecodeError:
        raise StateError(f"{p}: not a UTF-8 JSON model file") from None
    data = loads(text, str(p), StateError)
    kind = data.get("format") if isinstance(data, dict) else None
    if kind == STATE_FORMAT:
        state = EngineState.from_dict(data, str(p))
        name = state.config.rule
        stem = p.stem
        if stem.startswith("state_") and stem[len("state_") :]:
            name = stem[len("state_") :]
        return FittedModel.from_states({name: state}, str(p))
    if kind != FORMAT:
        raise StateError(
            f"{p}: neither a model file from `sentencing fit` nor a replay's"
            f" state_<algorithm>.json (format is not {FORMAT!r})"
        )
    return FittedModel.from_json(text, str(p))


def _load_state(path: Path) -> EngineState:
    try:
        return EngineState.load(path)
    except StateError:
        raise
    except OSError as exc:
        raise StateError(f"{path}: {exc.strerror or exc}") from None

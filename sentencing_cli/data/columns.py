"""Column mapping: which source header gives which canonical column.

The feature spec's ``[columns]`` table renames source headers (for example Chinese headers) to the
schema's canonical names; :func:`resolve_columns` applies it and reports missing required columns,
two headers landing on one name, and headers the schema does not know (ignored, with a warning).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sentencing_cli.data.problems import Problem
from sentencing_cli.data.schema import Schema, load_schema

if TYPE_CHECKING:
    from sentencing_cli.data.features import FeatureSpec

__all__ = ["resolve_columns", "separator_problem"]

#: The message of a required column the header does not have.
MISSING_COLUMN = "missing required column"
#: What a CSV export may be separated by instead of commas (Excel's in many locales), by name.
OTHER_SEPARATORS = ((";", "semicolon"), ("\t", "tab"))


def resolve_columns(
    headers: list[str],
    spec: FeatureSpec | None,
    file: str,
    schema: Schema | None = None,
    required: tuple[str, ...] | None = None,
) -> tuple[dict[str, str], list[Problem]]:
    """Map canonical names to source headers through ``spec.columns``.

    Returns ``(mapping canonical -> source, problems)``: errors for a missing required column or
    two source columns landing on one canonical name; warnings for source columns not in the schema
    (ignored). A header equal to a canonical name maps to itself unless the spec renames it.
    ``required`` replaces the schema's required columns (``sentencing predict`` needs no outcome).

    >>> m, probs = resolve_columns(["案号", "判决日期", "刑期", "x"], None, "c.csv")
    >>> [str(p) for p in probs if p.severity == "error"][:1]
    ['c.csv:header:case_id: missing required column']
    >>> from sentencing_cli.data.features import load_feature_spec
    >>> resolve_columns(["案号", "判决日期", "刑期"], load_feature_spec(None), "c.csv")
    ({'case_id': '案号', 'judgment_date': '判决日期', 'sentence_months': '刑期'}, [])
    """
    schema = schema or load_schema()
    renames = spec.columns if spec is not None else {}
    mapping: dict[str, str] = {}
    problems: list[Problem] = []
    for h in headers:
        canon = renames.get(h, h)
        if canon not in schema:
            problems.append(Problem(file, 0, h, "column is not in the schema; ignored", "warning"))
            continue
        if canon in mapping:
            problems.append(
                Problem(file, 0, canon, f"columns {mapping[canon]!r} and {h!r} both give {canon}")
            )
            continue
        mapping[canon] = h
    for name in schema.required_columns if required is None else required:
        if name not in mapping:
            problems.append(Problem(file, 0, name, MISSING_COLUMN))
    return mapping, problems


def separator_problem(file: str, headers: list[str]) -> Problem | None:
    """The problem of a CSV header that is one column holding semicolons or tabs: a file
    separated by another character, which the reader sees as one column (and each row with a
    decimal comma as two fields). None for any other header.

    Asked only once columns are found missing (``init``, ``validate``, ``replay``/``run``,
    ``predict``), so that it is the one message instead of a list of missing columns.

    >>> print(separator_problem("t.csv", ["id;when;months"]))  # doctest: +NORMALIZE_WHITESPACE
    t.csv:header:-: looks like a semicolon-separated file; only commas are read: save it as
    comma-separated CSV (the header is one column, 'id;when;months')
    >>> separator_problem("t.csv", ["id", "when;months"]) is None
    True
    """
    if len(headers) != 1:
        return None
    for sep, word in OTHER_SEPARATORS:
        if sep in headers[0]:
            return Problem(
                file,
                0,
                None,
                f"looks like a {word}-separated file; only commas are read: save it as"
                f" comma-separated CSV (the header is one column, {headers[0]!r})",
            )
    return None

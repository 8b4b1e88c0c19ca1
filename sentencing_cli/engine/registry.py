"""Name -> integer-code lookup shared by the model, loss and step-size tables."""

from __future__ import annotations


def lookup_code(table: dict[str, int], what: str, name: str) -> int:
    """``table[name]``, or a ``ValueError`` that names every choice.

    >>> lookup_code({"a": 0, "b": 1}, "thing", "b")
    1
    >>> lookup_code({"a": 0}, "thing", "z")
    Traceback (most recent call last):
    ValueError: unknown thing 'z'; choose one of a
    """
    try:
        return table[name]
    except KeyError:
        raise ValueError(
            f"unknown {what} {name!r}; choose one of {', '.join(sorted(table))}"
        ) from None

"""Atomic outputs: nothing is ever half-written under its final name.

Two tools:

* :func:`write_text` / :func:`write_bytes` write one file through a temporary file in the same
  folder, then :func:`os.replace` it into place (atomic on POSIX and Windows);
* :class:`StagedDir` collects every output of a command in a temporary folder beside the final
  one and moves the files into place only when the command has finished. An interrupted run
  (Ctrl-C, kill, an error) leaves the final folder exactly as it was: earlier outputs intact and no
  partial file under a final name; the staging folder is removed on the way out (after a
  ``kill -9`` a hidden ``.<name>.staging-*`` folder may remain beside it and can be deleted).

Existing outputs are refused with :class:`~sentencing_cli.errors.OutputExistsError` unless
``force`` is given.

>>> import tempfile
>>> from pathlib import Path
>>> root = Path(tempfile.mkdtemp())
>>> write_text(root / "a.txt", "hello\\n")
>>> write_text(root / "a.txt", "again\\n")
Traceback (most recent call last):
...
sentencing_cli.errors.OutputExistsError: ... already exists (use --force to overwrite)
>>> with StagedDir(root / "out", ["metrics.json"]) as stage:
...     write_text(stage.path / "metrics.json", "{}\\n")
>>> sorted(p.name for p in (root / "out").iterdir())
['metrics.json']
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType

from sentencing_cli.errors import OutputExistsError

__all__ = ["StagedDir", "check_absent", "write_bytes", "write_text"]


def check_absent(path: str | Path, force: bool = False) -> None:
    """Refuse an existing ``path`` unless ``force``.

    Raises:
        OutputExistsError: the file exists and ``force`` is false.
    """
    p = Path(path)
    if not force and (p.exists() or p.is_symlink()):
        raise OutputExistsError(f"{p} already exists (use --force to overwrite)")


def write_bytes(path: str | Path, data: bytes, *, force: bool = False) -> None:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder + rename)."""
    p = Path(path)
    check_absent(p, force)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text(path: str | Path, text: str, *, force: bool = False) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically (``\\n`` line endings on every platform)."""
    write_bytes(path, text.encode("utf-8"), force=force)


class StagedDir:
    """A temporary folder whose files are moved into ``final`` when the ``with`` block succeeds.

    Args:
        final: the output folder (created if missing).
        outputs: relative paths (files, or ``figures/`` style folders) this command will write;
            any that already exists in ``final`` is refused before work starts, unless ``force``.
        force: overwrite existing outputs.

    The staging folder is created next to ``final`` (same file system, so the moves are renames);
    an unwritable destination therefore fails at once, before any work is done.
    """

    def __init__(self, final: str | Path, outputs: Iterable[str], *, force: bool = False) -> None:
        self.final = Path(final)
        self.outputs = list(outputs)
        self.force = force
        self.path = Path()  # set by __enter__

    def __enter__(self) -> StagedDir:
        if self.final.exists() and not self.final.is_dir():
            raise OutputExistsError(f"{self.final} exists and is not a folder")
        for rel in self.outputs:
            check_absent(self.final / rel, self.force)
        ancestor = self.final.parent
        while not ancestor.exists() and ancestor != ancestor.parent:
            ancestor = ancestor.parent
        if not ancestor.is_dir():
            raise NotADirectoryError(
                errno.ENOTDIR, "not a folder, cannot write under it", str(ancestor)
            )
        self.final.parent.mkdir(parents=True, exist_ok=True)
        self.path = Path(
            tempfile.mkdtemp(prefix=f".{self.final.name}.staging-", dir=self.final.parent)
        )
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            if exc_type is None:
                self.commit()
        finally:
            shutil.rmtree(self.path, ignore_errors=True)

    def commit(self) -> list[Path]:
        """Move every staged file into ``final`` (each an atomic rename); return the final paths.

        Staged files are moved in sorted order, so the set of files present at any moment is
        predictable; each file is either absent, its old version, or its complete new version.
        """
        moved: list[Path] = []
        self.final.mkdir(parents=True, exist_ok=True)
        for src in sorted(p for p in self.path.rglob("*") if p.is_file()):
            rel = src.relative_to(self.path)
            dst = self.final / rel
            check_absent(dst, self.force)
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, dst)
            moved.append(dst)
        return moved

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
``force`` is given. One exception, since it loses nothing: a :class:`StagedDir` output that already
exists *with exactly the bytes the command produced* is left as it is. Deterministic outputs can
therefore be regenerated in place (``sentencing run`` on the bundled sample rewrites the
committed ``reports/sample/`` only if something in it would change, and then only with
``--force``); outputs that differ on every run (``manifest.json``, with its timestamps) are
refused before any work starts.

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
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType

from sentencing_cli.errors import OutputExistsError

__all__ = ["StagedDir", "check_absent", "staged_file", "write_bytes", "write_text"]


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
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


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
        volatile: outputs that differ on every run (timestamps); an existing one is refused at
            once. Any other existing output is compared when the command has finished: identical
            bytes are kept, different ones refused (nothing is moved then), unless ``force``.

    The staging folder is created next to ``final`` (same file system, so the moves are renames);
    an unwritable destination therefore fails at once, before any work is done.
    """

    def __init__(
        self,
        final: str | Path,
        outputs: Iterable[str],
        *,
        force: bool = False,
        volatile: Iterable[str] = ("manifest.json",),
    ) -> None:
        self.final = Path(final)
        self.outputs = list(outputs)
        self.force = force
        self.volatile = set(volatile)
        self.path = Path()  # set by __enter__

    def __enter__(self) -> StagedDir:
        if self.final.exists() and not self.final.is_dir():
            raise OutputExistsError(f"{self.final} exists and is not a folder")
        for rel in self.outputs:
            if rel in self.volatile:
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
        predictable; each file is either absent, its old version, or its complete new version. An
        existing file with the same bytes is kept; one with other bytes is refused, before any
        file is moved, unless ``force``.
        """
        moves: list[tuple[Path, Path]] = []
        for src in sorted(p for p in self.path.rglob("*") if p.is_file()):
            dst = self.final / src.relative_to(self.path)
            if not self.force and (dst.exists() or dst.is_symlink()):
                if dst.is_file() and _same_bytes(src, dst):
                    continue  # regenerated identically: nothing to overwrite
                check_absent(dst, self.force)  # raises OutputExistsError
            moves.append((src, dst))
        self.final.mkdir(parents=True, exist_ok=True)
        for src, dst in moves:
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, dst)
        return [dst for _, dst in moves]


def _same_bytes(a: Path, b: Path) -> bool:
    if a.stat().st_size != b.stat().st_size:
        return False
    with a.open("rb") as fa, b.open("rb") as fb:
        while True:
            ca, cb = fa.read(1 << 20), fb.read(1 << 20)
            if ca != cb:
                return False
            if not ca:
                return True


@contextmanager
def staged_file(path: str | Path, *, force: bool = False) -> Iterator[Path]:
    """A temporary path beside ``path`` that is renamed to ``path`` when the block succeeds
    (for writers that stream into a file); removed if the block fails.

    >>> import tempfile
    >>> target = Path(tempfile.mkdtemp()) / "p.bin"
    >>> with staged_file(target) as tmp:
    ...     _ = tmp.write_bytes(b"x")
    >>> target.read_bytes()
    b'x'
    """
    p = Path(path)
    check_absent(p, force)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        check_absent(p, force)  # created meanwhile by someone else: do not clobber it
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, p)
    finally:
        Path(tmp).unlink(missing_ok=True)

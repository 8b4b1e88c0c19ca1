"""Atomic outputs: a folder is committed whole or not at all, by one writer at a time.

The one mechanism every command uses to write (replay, report, run, fit and the simulations):

* :func:`write_text` / :func:`write_bytes` write one file through a temporary file in the same
  folder, then :func:`os.replace` it into place (atomic on POSIX and Windows);
* :class:`StagedDir` has a command write the complete new version of its output folder in a
  hidden staging folder beside it (``.<name>.staging-XXXXXXXX``), then **swaps the two folders**:
  one ``renameat2(RENAME_EXCHANGE)`` system call on Linux, or, where that is not available, two
  renames (old folder aside to ``.<name>.old-XXXXXXXX``, new folder in) with SIGINT and SIGTERM
  held back in between. The old folder is deleted only after the swap has succeeded. Anyone looking
  at the folder sees the old version or the new one, never a mixture;
* :func:`output_lock` lets one command at a time write an output: a lock file ``.<name>.lock``
  beside it holds the owner's pid, host, start time and command line and an advisory ``flock``
  (released by the kernel when the owner dies, however it dies). A second writer is refused with
  :class:`~sentencing_cli.errors.OutputLockedError` naming the owner; a lock whose owner is gone
  is removed with a note. While holding the lock, the writer removes what interrupted writers
  (``kill -9``, a power cut) left beside the output (staging folders, half-written temporary
  files), saying which and how much space they held, and puts back an old folder that a swap
  interrupted between its two renames.

What the new folder holds: the files the command wrote; the files of the old folder that the
command does not own (a replay's predictions when ``report`` writes into the replay folder, a
``.gitignore``, notes of the user), carried over as hard links (copies where the file system has
none); and nothing else. Files the command owns but did not rewrite (an earlier report, when
``replay --force`` writes new predictions into its folder) are dropped with ``--force`` and
refused without it, since they would describe other data.

Existing outputs are refused with :class:`~sentencing_cli.errors.OutputExistsError` unless
``force`` is given. One exception, since it loses nothing: a :class:`StagedDir` output that already
exists *with exactly the bytes the command produced* is accepted as it is. Deterministic outputs
can therefore be regenerated in place (``sentencing run`` on the bundled sample rewrites the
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
>>> sorted(p.name for p in root.iterdir())  # no staging folder, no lock file left
['a.txt', 'out']
"""

from __future__ import annotations

import contextlib
import ctypes
import datetime as _dt
import errno
import fnmatch
import json
import os
import re
import shutil
import signal
import socket
import sys
import tempfile
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType

from sentencing_cli.errors import OutputExistsError, OutputLockedError

try:  # POSIX; elsewhere the lock falls back to the pid check alone
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "StagedDir",
    "check_absent",
    "check_outputs",
    "notify",
    "output_lock",
    "staged_file",
    "with_filename",
    "write_bytes",
    "write_text",
]

#: What :func:`tempfile.mkstemp` / :func:`tempfile.mkdtemp` put between prefix and suffix.
_RANDOM = r"[a-z0-9_]{8}"


def notify(message: str) -> None:
    """Tell the user about something done on their behalf (one ``note:`` line on stderr)."""
    sys.stderr.write(f"note: {message}\n")
    sys.stderr.flush()


def _checkpoint(step: str) -> None:
    """Called at every step of a commit; tests replace it to inject a fault at that step."""


def check_absent(path: str | Path, force: bool = False) -> None:
    """Refuse an existing ``path`` unless ``force``.

    Raises:
        OutputExistsError: the file exists and ``force`` is false.
    """
    p = Path(path)
    if not force and (p.exists() or p.is_symlink()):
        raise OutputExistsError(f"{p} already exists (use --force to overwrite)")


def check_outputs(paths: Iterable[str | Path], force: bool) -> None:
    """Refuse the first existing path unless ``force`` (before any computation starts)."""
    for path in paths:
        check_absent(path, force)


def with_filename(exc: OSError, path: Path) -> OSError:
    """``exc`` naming ``path`` when it names no file (``No space left on device``, ...)."""
    if getattr(exc, "filename", None) or not exc.errno:
        return exc
    return OSError(exc.errno, os.strerror(exc.errno), str(path))


#: The staging folders of the :class:`StagedDir` blocks open in this process (real paths).
_STAGING: set[str] = set()


def _in_staging(folder: Path) -> bool:
    """Whether ``folder`` is, or is inside, the staging folder of an open :class:`StagedDir`."""
    if not _STAGING:
        return False
    real = os.path.realpath(folder)
    return any(real == s or real.startswith(s + os.sep) for s in _STAGING)


def _temp_beside(p: Path) -> tuple[int, str]:
    """A new temporary file beside ``p`` (``.<name>.XXXXXXXX.tmp``): its descriptor and path.
    A failure names ``p``, never the random temporary name (a folder that does not exist: so)."""
    try:
        return tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    except FileNotFoundError:
        raise FileNotFoundError(
            errno.ENOENT, f"the folder {p.parent} does not exist", str(p)
        ) from None
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(p)) from None


def _replace(tmp: str, p: Path) -> None:
    """:func:`os.replace` ``tmp`` onto ``p``; a failure (``p`` is a folder, say) names ``p``."""
    try:
        os.replace(tmp, p)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(p)) from None


def _make_parents(folder: Path) -> None:
    """Create ``folder`` and its missing parents; a file in the way is named, in one line."""
    ancestor = folder
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise NotADirectoryError(
            errno.ENOTDIR, "not a folder, cannot write under it", str(ancestor)
        )
    folder.mkdir(parents=True, exist_ok=True)


def write_bytes(path: str | Path, data: bytes, *, force: bool = False) -> None:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder + rename).

    The file is flushed to disk (``fsync``) before the rename, unless it is written into the
    staging folder of an open :class:`StagedDir`: its commit flushes every file of the folder
    before the folder is swapped in, so a file flushed here would be flushed twice (on ext4, each
    ``fsync`` of a small file waited 0.1-0.2 s for the journal while a 10 M-case replay's
    predictions were being written back). A write that fails (a full disk, a file-size limit)
    raises an :class:`OSError` naming ``path`` and leaves no temporary file behind.
    """
    p = Path(path)
    check_absent(p, force)
    fd, tmp = _temp_beside(p)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            if not _in_staging(p.parent):
                os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        _replace(tmp, p)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise with_filename(exc, p) from None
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


# ------------------------------------------------------------------------------ the lock
def _lock_path(target: Path) -> Path:
    return target.parent / f".{target.name}.lock"


def _lock_info() -> dict[str, object]:
    return {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "started_at": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
    }


def _read_lock(path: Path) -> dict[str, object]:
    try:
        data = json.loads(path.read_text(encoding="utf-8", errors="replace"))
    except (OSError, ValueError, RecursionError):
        return {}
    return data if isinstance(data, dict) else {}


def _pid_alive(pid: object) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, owned by someone else
        return True
    return True


def _describe_owner(info: dict[str, object]) -> str:
    pid, host = info.get("pid", "?"), info.get("host", "?")
    since = f" since {info['started_at']}" if info.get("started_at") else ""
    what = f" ({info['command']})" if info.get("command") else ""
    return f"pid {pid} on {host}{since}{what}"


def _try_remove_stale(lock: Path) -> bool:
    """Remove ``lock`` if its owner is gone; True when the caller may try again."""
    try:
        fd = os.open(lock, os.O_RDONLY)
    except FileNotFoundError:
        return True
    try:
        info = _read_lock(lock)
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return False  # held by a live process
            if info.get("host") not in (None, socket.gethostname()):
                # flock may not reach across hosts (network file systems): trust the owner
                return False
        elif _pid_alive(info.get("pid")) or info.get("host") != socket.gethostname():
            return False
        try:
            if os.stat(lock).st_ino != os.fstat(fd).st_ino:
                return True  # replaced meanwhile; look again
            os.unlink(lock)
        except FileNotFoundError:
            return True
        notify(f"removed a stale lock {lock} ({_describe_owner(info)}, no longer running)")
        return True
    finally:
        os.close(fd)


class _Lock:
    def __init__(self, target: Path) -> None:
        self.path = _lock_path(target)
        self.fd: int | None = None

    def acquire(self) -> None:
        payload = (json.dumps(_lock_info(), sort_keys=True) + "\n").encode("utf-8")
        for _ in range(5):
            try:
                fd, tmp = tempfile.mkstemp(prefix=f"{self.path.name}-", dir=self.path.parent)
            except OSError as exc:  # name the folder, not the random temporary name
                raise OSError(exc.errno, exc.strerror, str(self.path.parent)) from None
            try:
                if fcntl is not None:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                os.write(fd, payload)
                os.chmod(tmp, 0o666 & ~_umask())
                try:
                    os.link(tmp, self.path)  # atomic: fails if a lock exists
                except FileExistsError:
                    pass
                else:
                    self.fd = fd
                    return
                finally:
                    with contextlib.suppress(FileNotFoundError):
                        os.unlink(tmp)
            except BaseException:
                if self.fd is None:
                    os.close(fd)
                raise
            os.close(fd)
            if not _try_remove_stale(self.path):
                info = _read_lock(self.path)
                target = self.path.parent / self.path.name[1 : -len(".lock")]
                raise OutputLockedError(
                    f"{target} is being written by another command ({_describe_owner(info)});"
                    f" wait for it to finish (if it is no longer running, delete {self.path})"
                )
        raise OutputLockedError(f"{self.path}: could not take the lock")  # pragma: no cover

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            if os.stat(self.path).st_ino == os.fstat(self.fd).st_ino:
                os.unlink(self.path)
        except FileNotFoundError:
            pass
        finally:
            os.close(self.fd)
            self.fd = None


@contextlib.contextmanager
def output_lock(target: str | Path) -> Iterator[Path]:
    """Hold the lock of the output ``target`` (a file or a folder) for the ``with`` block.

    On entry, also removes what interrupted writers left beside ``target`` (see
    :func:`clean_leftovers`). Yields the lock file's path.

    >>> import tempfile
    >>> from pathlib import Path
    >>> root = Path(tempfile.mkdtemp())
    >>> with output_lock(root / "model.json") as lock:
    ...     held = lock.name, lock.exists()
    ...     with output_lock(root / "model.json"):  # a second writer
    ...         pass
    Traceback (most recent call last):
    ...
    sentencing_cli.errors.OutputLockedError: .../model.json is being written by another command ...
    >>> held, list(root.iterdir())  # released on the way out
    (('.model.json.lock', True), [])
    """
    target = Path(os.path.realpath(target))
    _make_parents(target.parent)
    lock = _Lock(target)
    lock.acquire()
    try:
        clean_leftovers(target)
        yield lock.path
    finally:
        lock.release()


def _tree_size(path: Path) -> int:
    if path.is_file() or path.is_symlink():
        return path.lstat().st_size
    total = 0
    for root, _, files in os.walk(path):
        for f in files:
            with contextlib.suppress(OSError):
                total += os.lstat(os.path.join(root, f)).st_size
    return total


def _human(n: int) -> str:
    size = float(n)
    for unit in ("bytes", "kB", "MB", "GB"):
        if size < 1000 or unit == "GB":
            return f"{n} bytes" if unit == "bytes" else f"{size:.1f} {unit}"
        size /= 1000
    raise AssertionError  # pragma: no cover


def clean_leftovers(target: str | Path) -> list[Path]:
    """Remove the staging folders and temporary files interrupted writers left beside ``target``.

    Call it only while holding :func:`output_lock` of ``target`` (no live writer uses them then).
    An old folder moved aside by a swap that was interrupted between its two renames is put back
    when ``target`` is missing. Each removal is reported with :func:`notify`. Returns the paths
    removed.
    """
    target = Path(target)
    parent, name = target.parent, re.escape(target.name)
    patterns = [
        re.compile(rf"^\.{name}\.staging-{_RANDOM}$"),
        re.compile(rf"^\.{name}\.old-{_RANDOM}$"),
        re.compile(rf"^\.{name}\.{_RANDOM}\.tmp$"),
        re.compile(rf"^\.{name}\.lock-{_RANDOM}$"),
    ]
    try:
        entries = sorted(p for p in parent.iterdir() if any(r.match(p.name) for r in patterns))
    except FileNotFoundError:
        return []
    olds = [p for p in entries if patterns[1].match(p.name)]
    if olds and not (target.exists() or target.is_symlink()):
        newest = max(olds, key=lambda p: p.stat().st_mtime)
        os.rename(newest, target)
        notify(f"restored {target} from {newest.name}, left by a commit that was interrupted")
        entries.remove(newest)
    removed = []
    for p in entries:
        if patterns[3].match(p.name) and _flocked(p):
            continue  # another command taking the lock right now
        size = _tree_size(p)
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
        if not p.exists():
            removed.append(p)
            notify(f"removed {p} ({_human(size)}), left by an interrupted run")
    return removed


def _flocked(path: Path) -> bool:
    if fcntl is None:  # pragma: no cover
        return False
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


# ------------------------------------------------------------------------------ the swap
def _load_renameat2() -> Callable[..., int] | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.renameat2  # type: ignore[no-any-return]
    except (OSError, AttributeError):  # pragma: no cover - old C library
        return None


_RENAMEAT2 = _load_renameat2()
_AT_FDCWD = -100
_RENAME_EXCHANGE = 2


def _exchange(a: Path, b: Path) -> bool:
    """Swap the paths ``a`` and ``b`` in one system call; False when the system cannot."""
    if _RENAMEAT2 is None:
        return False
    rc = _RENAMEAT2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold back SIGINT and SIGTERM (delivered at the end of the block)."""
    main = threading.current_thread() is threading.main_thread()
    if not main or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    held = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _swap_in(new: Path, final: Path) -> Path | None:
    """Put the folder ``new`` at ``final``; return where the old ``final`` went (or None).

    The old folder is kept until the new one is in place.
    """
    if not final.exists():
        _checkpoint("rename-new-in")
        os.rename(new, final)
        return None
    _checkpoint("exchange")
    if _exchange(new, final):
        return new  # ``new`` now names the old folder
    old = Path(tempfile.mkdtemp(prefix=f".{final.name}.old-", dir=final.parent))
    with _signals_held():
        _checkpoint("move-old-aside")
        os.replace(final, old)  # onto the empty placeholder
        try:
            _checkpoint("move-new-in")
            os.rename(new, final)
        except BaseException:
            os.rename(old, final)  # put the old folder back
            raise
    return old


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst, follow_symlinks=False)
    except OSError:
        shutil.copy2(src, dst, follow_symlinks=False)


def _carry(src: Path, dst: Path) -> None:
    """Put ``src`` (a file, link or folder of the old output) into the new folder at ``dst``."""
    if src.is_symlink():
        os.symlink(os.readlink(src), dst)
    elif src.is_dir():
        shutil.copytree(src, dst, symlinks=True, copy_function=_link_or_copy)
    else:
        _link_or_copy(str(src), str(dst))


def _fsync_tree(root: Path) -> None:
    """Flush every file under ``root`` to disk (a failure names the file)."""
    for dirpath, _, files in os.walk(root):
        for f in files:
            p = os.path.join(dirpath, f)
            if os.path.islink(p):
                continue
            try:
                fd = os.open(p, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
            except OSError as exc:  # (a full disk can show first here, for a delayed write)
                raise with_filename(exc, Path(p)) from None


class StagedDir:
    """A staging folder that replaces the output folder ``final`` whole when the block succeeds.

    Args:
        final: the output folder (created if missing; a symbolic link is followed).
        outputs: relative paths (files, or ``figures/`` style folders) this command will write;
            any that already exists in ``final`` is refused before work starts, unless ``force``.
        force: overwrite existing outputs, and drop owned outputs the command did not rewrite.
        volatile: outputs that differ on every run (timestamps); an existing one is refused at
            once. Any other existing output is compared when the command has finished: identical
            bytes are accepted, different ones refused (nothing is changed then), unless ``force``.
        owns: glob patterns of the top-level names of ``final`` that belong to this command
            (besides the top-level names of ``outputs``): the ones it does not rewrite are
            outputs of an earlier run, refused at once unless ``force``, and then dropped.
            Everything else in ``final`` is carried over into the new folder unchanged.

    On entry the output's lock is taken (:func:`output_lock`) and leftovers of interrupted runs
    are removed. The staging folder is created next to ``final`` (same file system, so the swap
    is a rename); an unwritable destination therefore fails at once, before any work is done.
    """

    def __init__(
        self,
        final: str | Path,
        outputs: Iterable[str],
        *,
        force: bool = False,
        volatile: Iterable[str] = ("manifest.json",),
        owns: Iterable[str] = (),
    ) -> None:
        self.final = Path(final)
        self.outputs = list(outputs)
        self.force = force
        self.volatile = set(volatile)
        self.owns = {rel.split("/")[0] for rel in self.outputs} | set(owns)
        self.path = Path()  # set by __enter__
        self._staging = ""  # its real path, registered in _STAGING while the block runs
        self._lock: contextlib.ExitStack | None = None

    # -- entry
    def __enter__(self) -> StagedDir:
        if self.final.exists() and not self.final.is_dir():
            raise OutputExistsError(f"{self.final} exists and is not a folder")
        real = Path(os.path.realpath(self.final))
        try:
            cwd = Path.cwd().resolve()
        except OSError:  # the current folder was deleted: it cannot be the output
            cwd = Path("/nonexistent-current-folder")
        if real == cwd or real in cwd.parents:
            raise OutputExistsError(
                f"{self.final} is the current folder (or holds it) and is replaced as a whole"
                " when the command finishes; write into another folder, or run from outside it"
            )
        ancestor = self.final.parent
        while not ancestor.exists() and ancestor != ancestor.parent:
            ancestor = ancestor.parent
        if not ancestor.is_dir():
            raise NotADirectoryError(
                errno.ENOTDIR, "not a folder, cannot write under it", str(ancestor)
            )
        stack = contextlib.ExitStack()
        stack.enter_context(output_lock(real))
        try:
            self._real = real
            self._check_before()
            self.path = Path(tempfile.mkdtemp(prefix=f".{real.name}.staging-", dir=real.parent))
        except BaseException:
            stack.close()
            raise
        self._lock = stack
        self._staging = os.path.realpath(self.path)
        _STAGING.add(self._staging)  # (its files are flushed by the commit: write_bytes)
        return self

    def _owned(self, name: str) -> bool:
        return any(fnmatch.fnmatchcase(name, pat) for pat in self.owns)

    def _check_before(self) -> None:
        for rel in self.outputs:
            if rel in self.volatile:
                check_absent(self.final / rel, self.force)
        if self.force or not self._real.is_dir():
            return
        written = {rel.split("/")[0] for rel in self.outputs}
        for entry in sorted(self._real.iterdir()):
            if self._owned(entry.name) and entry.name not in written:
                raise OutputExistsError(
                    f"{self.final / entry.name} is an output of an earlier run that this command"
                    " does not rewrite (it would describe other data); use --force to replace"
                    " the folder's outputs (the earlier ones are removed)"
                )

    # -- exit
    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            if exc_type is None:
                try:
                    self.commit()
                except OSError as failed:  # (named by its place in the final folder)
                    self._rename_filename(failed)
                    raise
            elif isinstance(exc, OSError):
                self._rename_filename(exc)
        finally:
            _STAGING.discard(self._staging)
            try:
                shutil.rmtree(self.path, ignore_errors=True)
            finally:
                if self._lock is not None:
                    self._lock.close()
                    self._lock = None

    def _rename_filename(self, exc: OSError) -> None:
        """Name the final path, not the staging one, in an error about a staged file."""
        name = getattr(exc, "filename", None)
        if isinstance(name, str) and name.startswith(str(self.path)):
            exc.filename = str(self.final / Path(name).relative_to(self.path))

    # -- commit
    def _plan(self) -> tuple[list[Path], list[str], list[str]]:
        """What the new folder takes from the old one; the existing outputs it changes; the
        outputs of an earlier run it does not rewrite."""
        old = self._real
        carried: list[Path] = []
        changed: list[str] = []
        lost: list[str] = []
        if not old.is_dir():
            return carried, changed, lost
        staged = {p.relative_to(self.path).as_posix() for p in self.path.rglob("*")}
        for entry in sorted(old.iterdir()):
            if not self._owned(entry.name):
                carried.append(entry)  # (outputs are owned: never staged too)
                continue
            items = [entry] if not entry.is_dir() else sorted(entry.rglob("*"))
            for item in items:
                rel = item.relative_to(old).as_posix()
                if item.is_dir() and not item.is_symlink():
                    continue
                new = self.path / rel
                if rel not in staged:
                    lost.append(rel)  # owned, not rewritten: an earlier run's output
                elif not (item.is_file() and new.is_file() and _same_bytes(new, item)):
                    changed.append(rel)
        return carried, changed, lost

    def commit(self) -> list[Path]:
        """Replace ``final`` by the staged folder (plus what it carries over); return the paths
        of the files written.

        Before anything is changed, every existing output is compared with the new one:
        identical bytes are accepted, anything else is refused unless ``force``. Then the carried
        files are linked into the staging folder, its files are flushed to disk, and the two
        folders are swapped. A failure before the swap leaves ``final`` exactly as it was; after
        the swap, ``final`` is the complete new folder and only the removal of the old one can
        fail (it is then reported, and removed by the next command writing here).
        """
        _checkpoint("plan")
        carried, changed, lost = self._plan()
        if changed and not self.force:
            check_absent(self.final / changed[0], self.force)  # raises OutputExistsError
        if lost and not self.force:
            raise OutputExistsError(
                f"{self.final / lost[0]} is an output of an earlier run that this command does"
                " not rewrite; use --force to replace the folder's outputs (the earlier ones are"
                " removed)"
            )
        written = sorted(p for p in self.path.rglob("*") if p.is_file())
        final_paths = [self.final / p.relative_to(self.path) for p in written]
        if (
            not changed
            and not lost
            and all((self._real / p.relative_to(self.path)).is_file() for p in written)
        ):
            return []  # regenerated identically: the folder stays as it is, untouched
        _checkpoint("carry")
        for entry in carried:
            _carry(entry, self.path / entry.name)
        _checkpoint("sync")
        _fsync_tree(self.path)
        mode = (self._real.stat().st_mode & 0o7777) if self._real.is_dir() else 0o777 & ~_umask()
        os.chmod(self.path, mode)
        old = _swap_in(self.path, self._real)
        # From here the command has done its work: ``final`` is the new folder. A failure or an
        # interrupt (Ctrl-C, SIGTERM) while the old copy is removed is reported, not raised, so
        # that the command ends as the success it is (a script's `replay ... || restore` must
        # not put an old folder back over the new one).
        try:
            _checkpoint("remove-old")
            if old is not None:
                shutil.rmtree(old)
        except OSError as exc:
            notify(
                f"{self.final} is complete; the previous version could not be removed"
                f" ({exc.strerror or exc}): it is removed by the next command writing here"
            )
        except KeyboardInterrupt:  # (SIGTERM too: the command line raises it as one)
            notify(
                f"{self.final} is complete; interrupted while the previous version was being"
                " removed: it is removed by the next command writing here"
            )
        return final_paths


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
    fd, tmp = _temp_beside(p)
    os.close(fd)
    try:
        yield Path(tmp)
        check_absent(p, force)  # created meanwhile by someone else: do not clobber it
        os.chmod(tmp, 0o666 & ~_umask())
        _replace(tmp, p)
    finally:
        Path(tmp).unlink(missing_ok=True)

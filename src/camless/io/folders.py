"""Result folders that nothing can subvert: refused targets, atomic replace, lock, recovery, umask.

A result folder is a folder holding :data:`MARKER` (``.camless-result.json``: tool, version,
problem, kind). Rules for a target ``DIR`` (:func:`check_target`, checked before any work and again
under the lock just before the swap):

* replaced: a missing path, an empty folder, or a camless result (its marker says so; a result
  written before the marker is known by its own JSON file, :data:`UNMARKED_RESULTS`);
* refused (InputError, exit 2): a file or any other non-folder, a non-empty folder without the
  marker (``force=True`` replaces it), the current folder or one that contains it, the home
  folder, a mount point or ``/`` (refused even with ``force``), an empty path, a symlink loop, a
  name too long for the file system, a place where nothing can be written;
* a symlink to a folder: what the link points to is replaced and the link itself is kept.

Atomic replace (:func:`write_result_dir`): every file goes into the sibling ``.DIR.tmp-H-PID-R``
(H: hash of the host name, PID: the writer's process id, R: random). Then, holding an advisory
lock (``fcntl.flock`` on the sibling ``.DIR.lock``, removed after use), the new folder is
exchanged with the old one in a single step by Linux ``renameat2(RENAME_EXCHANGE)``, and the old
one (now under the temporary name) is deleted. Where the exchange is not available (another OS,
a file system without it) the swap takes two renames: ``DIR`` -> ``.DIR.old-H-PID-R``, then the
new folder -> ``DIR``. A writer killed between them leaves ``DIR`` missing; the next writer of
the same target (under the lock) renames the ``.old-*`` of a dead process back, and deletes the
``.tmp-*`` / ``.old-*`` of dead processes (``os.kill(pid, 0)``) left by any other kill. Entries
of a live process, of this process or of another host are never touched.

A second writer of one target waits for the lock (it is held only for the swap itself, not while
files are written) up to :data:`LOCK_WAIT_S` and then exits with InputError (exit 2) naming the
holder. Files and folders are created with modes 0o666 / 0o777 reduced by the user's umask, so a
shared results folder is as readable as any other file of the user.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import hashlib
import json
import os
import re
import secrets
import shutil
import socket
import time
from collections.abc import Callable, Iterator, Mapping
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from camless.errors import InputError

FileContent = bytes | str | Callable[[Path], Any]

MARKER = ".camless-result.json"  # in every result folder: what made it
MARKER_MAX_BYTES = 65536  # a marker larger than this is not ours (and is not read whole)
TOOL = "camless"
LOCK_WAIT_S = 30.0  # a second writer of one target waits this long for the lock
LOCK_POLL_S = 0.05
NAME_MAX_DEFAULT = 255  # bytes per path component where pathconf cannot tell
PATH_MAX_DEFAULT = 4096  # bytes per path, likewise
_AFFIX_BYTES = 40  # ".", ".tmp-", host hash, pid, token and separators added to a target's name
_HOST = hashlib.sha256(socket.gethostname().encode()).hexdigest()[:8]
_SIDE = re.compile(r"\.(tmp|old)-([0-9a-f]{8})-(\d+)-[0-9a-f]{8}")

# the steps of a swap, in order; the fault hook is called after each (tests inject kills there)
FAULT_POINTS = (
    "tmp written",
    "locked",
    "renamed",
    "exchanged",
    "old moved aside",
    "new moved in",
    "old removed",
)
_FAULT: Callable[[str], None] | None = None


def _fault(point: str) -> None:
    if _FAULT is not None:
        _FAULT(point)


# ---------------------------------------------------------------------------------------------
# what may be replaced
def _read_json(path: Path, max_bytes: int) -> Any:
    """The JSON value of a regular file (not a link) of at most ``max_bytes``, else None."""
    try:
        if path.is_symlink() or not path.is_file() or path.stat().st_size > max_bytes:
            return None
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def read_marker(folder: str | Path) -> dict | None:
    """The marker of a camless result folder (a dict with ``tool`` = "camless"), or None."""
    data = _read_json(Path(folder) / MARKER, MARKER_MAX_BYTES)
    return data if isinstance(data, dict) and data.get("tool") == TOOL else None


# result folders written before the marker existed, known by a JSON file camless writes and keys
# of it: a run's summary, a sweep speed's record, a sweep's manifest, a pressure search's log
UNMARKED_RESULTS = {
    "summary.json": ("camless_version", "parameters", "parameter_units"),
    "record.json": ("fingerprint", "run_id", "status"),
    "manifest.json": ("fingerprint", "speeds", "options"),
    "min_pressure.json": ("target_ratio", "searches", "rows"),
}
UNMARKED_MAX_BYTES = 16 * 2**20


def is_result_dir(folder: str | Path) -> bool:
    """Whether ``folder`` is a camless result: it has the marker, or (written before the marker)
    one of :data:`UNMARKED_RESULTS` with all its keys."""
    if read_marker(folder) is not None:
        return True
    for name, keys in UNMARKED_RESULTS.items():
        data = _read_json(Path(folder) / name, UNMARKED_MAX_BYTES)
        if isinstance(data, dict) and all(k in data for k in keys):
            return True
    return False


def marker_json(problem: str | None, kind: str) -> str:
    """The marker's text: tool, version, problem name and kind of result."""
    data = {"tool": TOOL, "version": camless_version(), "problem": problem, "kind": kind}
    return json.dumps(data, indent=2) + "\n"


def camless_version() -> str | None:
    """The installed camless version (None when run from a source tree without metadata)."""
    try:
        return version("camless")
    except PackageNotFoundError:
        return None


def check_target(path: str | Path, *, force: bool = False) -> Path:
    """Refuse (InputError, exit 2) a result folder target that must not be replaced or cannot be
    written; return the real path that will be written (a symlink resolved).

    Call it before any work; :func:`write_result_dir` calls it again. ``force`` allows replacing
    a non-empty folder that is not a camless result (never a file, the current or home folder).
    """
    where = str(path)
    if isinstance(path, str) and not path.strip():
        raise InputError("an empty path is not a result folder", "--out", "give a folder name")
    real = _resolve(Path(path), where)
    _check_name(real, where)
    if os.path.exists(real):
        _check_existing(real, where, force)
        _check_writable(real.parent, where)
    else:
        _check_writable(_nearest_existing(real, where), where)
    return real


def _resolve(p: Path, where: str) -> Path:
    try:
        real = Path(os.path.realpath(p, strict=True))
    except OSError as exc:
        if exc.errno not in (errno.ENOENT, errno.ENOTDIR, errno.ENAMETOOLONG):
            raise InputError(
                f"cannot be resolved ({exc.strerror or exc}; a symlink loop?)",
                where,
                "choose another --out",
            ) from None
        real = Path(os.path.realpath(p))  # missing, or a link to a missing place: written there
    cwd = Path(os.getcwd())
    if real == cwd or real in cwd.parents:
        raise InputError(
            "is the current folder or contains it; replacing it would delete what is in it",
            where,
            "give a new folder, e.g. --out results/run1",
        )
    return real


def _check_name(real: Path, where: str) -> None:
    """Every component within the file system's name limit (the last one with the affix of its
    temporary siblings), the whole path within its path limit."""
    base = _nearest_existing(real, where)
    try:
        name_max = os.pathconf(base, "PC_NAME_MAX")
        path_max = os.pathconf(base, "PC_PATH_MAX")
    except (OSError, ValueError):
        name_max, path_max = NAME_MAX_DEFAULT, PATH_MAX_DEFAULT
    hint = "choose a shorter --out (or a shorter problem 'name')"
    parts = real.parts[1:]
    for k, part in enumerate(parts):
        size = len(os.fsencode(part))
        room = name_max - (_AFFIX_BYTES if k == len(parts) - 1 else 0)
        if size > room:
            raise InputError(
                f"the folder name {part[:40]!r}... has {size} bytes; at most {room} fit",
                where,
                hint,
            )
    if len(os.fsencode(str(real))) + _AFFIX_BYTES > path_max:
        raise InputError(
            f"the path has {len(os.fsencode(str(real)))} bytes; at most "
            f"{path_max - _AFFIX_BYTES} fit",
            where,
            hint,
        )


def _check_existing(real: Path, where: str, force: bool) -> None:
    if not real.is_dir():
        raise InputError("exists and is not a folder", where, "choose another --out")
    if real == Path(os.path.expanduser("~")) or os.path.ismount(real):
        raise InputError(
            "is the home folder or a mount point: never replaced by a result",
            where,
            "give a new folder inside it, e.g. --out results/run1",
        )
    if force or is_result_dir(real):
        return
    try:
        with os.scandir(real) as entries:
            empty = next(entries, None) is None
    except OSError as exc:
        raise InputError(f"cannot read the folder ({exc.strerror or exc})", where) from None
    if not empty:
        raise InputError(
            f"is a folder that is not a camless result (no {MARKER}); replacing it "
            "would delete its files",
            where,
            "choose a new or empty folder, or move this one away (--force replaces it)",
        )


def _nearest_existing(real: Path, where: str) -> Path:
    for p in (real, *real.parents):
        if os.path.exists(p):  # False, not an error, for a name too long
            if not p.is_dir():
                raise InputError(f"{p} is a file, not a folder", where, "choose another --out")
            return p
    return Path("/")


def _check_writable(folder: Path, where: str) -> None:
    """Create and remove a probe file in ``folder`` (permission bits alone do not tell: a
    read-only mount, or root)."""
    probe = folder / f".camless-probe-{_HOST}-{os.getpid()}-{secrets.token_hex(4)}"
    try:
        os.close(os.open(probe, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
        os.unlink(probe)
    except OSError as exc:
        raise InputError(
            f"nothing can be written in {folder} ({exc.strerror or exc})",
            where,
            "choose a writable --out",
        ) from None


# ---------------------------------------------------------------------------------------------
# names, lock, recovery
def _side(target: Path, kind: str) -> Path:
    return target.with_name(f".{target.name}.{kind}-{_HOST}-{os.getpid()}-{secrets.token_hex(4)}")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process
    return True


def _stale(target: Path) -> list[tuple[str, Path]]:
    """(kind, path) of the target's .tmp-* / .old-* siblings left by dead processes of this host."""
    prefix = f".{target.name}"
    out = []
    try:
        entries = list(os.scandir(target.parent))
    except OSError:
        return out
    for e in entries:
        m = _SIDE.fullmatch(e.name[len(prefix) :]) if e.name.startswith(prefix) else None
        if m is None or m.group(2) != _HOST:
            continue
        pid = int(m.group(3))
        if pid != os.getpid() and not _alive(pid):
            out.append((m.group(1), Path(e.path)))
    return out


def recover(target: Path) -> None:
    """Undo what a killed writer left (call under the lock): the newest ``.old-*`` of a dead
    process goes back to a missing target; every other ``.tmp-*`` / ``.old-*`` of a dead
    process is deleted. Symlinks are never followed."""
    stale = _stale(target)
    olds = sorted((p for k, p in stale if k == "old"), key=_mtime, reverse=True)
    for p in olds:
        if not os.path.lexists(target) and p.is_dir() and not p.is_symlink():
            os.rename(p, target)
        else:
            _remove(p)
    for k, p in stale:
        if k == "tmp":
            _remove(p)


def _mtime(p: Path) -> float:
    try:
        return p.lstat().st_mtime
    except OSError:
        return 0.0


def _remove(p: Path) -> None:
    if p.is_symlink() or p.is_file():
        p.unlink(missing_ok=True)
    else:
        shutil.rmtree(p, ignore_errors=True)


@contextlib.contextmanager
def locked(target: Path, wait_s: float | None = None) -> Iterator[None]:
    """Hold the advisory lock of ``target`` (flock on the sibling ``.NAME.lock``); wait up to
    ``wait_s`` (default :data:`LOCK_WAIT_S`), then raise InputError naming the holder."""
    lock = target.with_name(f".{target.name}.lock")
    deadline = time.monotonic() + (LOCK_WAIT_S if wait_s is None else wait_s)
    while True:
        # O_NOFOLLOW: a planted link must not make the lock truncate some other file
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o666)
        try:
            _flock(fd, lock, deadline, target)
            if _same_file(fd, lock):
                break
        except BaseException:
            os.close(fd)
            raise
        os.close(fd)  # the holder removed that lock file: lock the new one
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock)
        os.close(fd)


def _flock(fd: int, lock: Path, deadline: float, target: Path) -> None:
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            if time.monotonic() >= deadline:
                holder = _holder(fd)
                raise InputError(
                    f"another camless process (pid {holder}) is writing this result folder",
                    str(target),
                    "wait for it to finish, or choose another --out",
                ) from None
            time.sleep(LOCK_POLL_S)


def _holder(fd: int) -> str:
    """The pid the lock's holder wrote into the lock file ('?' if none yet)."""
    try:
        text = os.pread(fd, 32, 0).decode(errors="replace").strip()
    except OSError:
        text = ""
    return text if text.isdigit() else "?"


def _same_file(fd: int, path: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(path)
    except FileNotFoundError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


# ---------------------------------------------------------------------------------------------
# the swap
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100
_SYS_RENAMEAT2 = {"x86_64": 316, "aarch64": 276}


def _load_renameat2() -> Callable[..., int] | None:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None
    if hasattr(libc, "renameat2"):
        return libc.renameat2
    nr = _SYS_RENAMEAT2.get(os.uname().machine)
    if nr is None or not hasattr(libc, "syscall"):
        return None
    return lambda *a: libc.syscall(nr, *a)


_RENAMEAT2 = _load_renameat2() if os.uname().sysname == "Linux" else None


def exchange(a: Path, b: Path) -> bool:
    """Swap the two paths in one atomic step; False where the system cannot (nothing changed)."""
    if _RENAMEAT2 is None:
        return False
    rc = _RENAMEAT2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _swap_in(tmp: Path, target: Path) -> None:
    """Put the complete folder ``tmp`` at ``target`` (under the lock); the old one is deleted.
    At every instant ``target`` is the old or the new folder, except in the two-rename fallback,
    where a kill between the renames leaves it to :func:`recover`."""
    if not os.path.lexists(target):
        os.rename(tmp, target)
        _fault("renamed")
    elif exchange(tmp, target):
        _fault("exchanged")  # tmp now holds the old folder
        shutil.rmtree(tmp, ignore_errors=True)
    else:
        old = _side(target, "old")
        os.rename(target, old)
        try:
            _fault("old moved aside")
            os.rename(tmp, target)
        except BaseException:
            os.rename(old, target)  # put the earlier result back
            raise
        try:
            _fault("new moved in")
        finally:
            shutil.rmtree(old, ignore_errors=True)
    _fault("old removed")
    _fsync_dir(target.parent)


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _write_file(path: Path, data: bytes) -> None:
    """Create ``path`` (mode 0o666 less the umask) with ``data``, flushed to disk."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def _fill(tmp: Path, files: Mapping[str, FileContent]) -> None:
    for name, content in files.items():
        target = tmp / name
        if callable(content):
            content(target)
            if not target.is_file():
                raise RuntimeError(f"writer for {name!r} wrote no file")
            with target.open("rb") as fh:
                os.fsync(fh.fileno())
        else:
            _write_file(target, content if isinstance(content, bytes) else content.encode("utf-8"))
    _fsync_dir(tmp)


def _check_names(files: Mapping[str, FileContent]) -> None:
    for name in files:
        if not name or Path(name).name != name or name in (".", "..") or name == MARKER:
            raise ValueError(f"result file name {name!r} must be a plain file name, not {MARKER}")


def _cannot(exc: OSError, where: str) -> InputError:
    return InputError(
        f"cannot write the results ({exc.strerror or exc})",
        where,
        "check free space and permissions, or choose another --out",
    )


def write_result_dir(
    out_dir: str | Path,
    files: Mapping[str, FileContent],
    *,
    problem: str | None = None,
    kind: str = "result",
    force: bool = False,
) -> Path:
    """Write ``files`` (name -> bytes, str, or a callable that writes the given path) and the
    marker as the folder ``out_dir``, atomically; return ``out_dir``.

    The target is checked (:func:`check_target`) before and again under the lock. Any error
    removes the temporary folder, keeps the earlier result and raises InputError (refused target,
    cannot write) or the writer's own exception.
    """
    _check_names(files)
    where = str(out_dir)
    target = check_target(out_dir, force=force)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = _side(target, "tmp")
        os.mkdir(tmp, 0o777)
    except OSError as exc:
        raise _cannot(exc, where) from None
    try:
        _fill(tmp, {**files, MARKER: marker_json(problem, kind)})
        _fault("tmp written")
        with locked(target):
            _fault("locked")
            recover(target)
            if check_target(out_dir, force=force) != target:
                raise InputError(
                    "the target changed while the results were written", where, "run again"
                )
            _swap_in(tmp, target)
    except OSError as exc:
        _remove(tmp)
        raise _cannot(exc, where) from None
    except BaseException:
        _remove(tmp)
        raise
    return Path(out_dir)


def make_result_dir(
    out_dir: str | Path, *, problem: str | None, kind: str, force: bool = False
) -> Path:
    """Claim ``out_dir`` for a result written file by file (a sweep, a pressure search): check
    it, create it if missing and write its marker; return ``out_dir``. Files in it are then
    written with :func:`write_file_atomic` and sub-results with :func:`write_result_dir`."""
    target = check_target(out_dir, force=force)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        with locked(target):
            recover(target)
            check_target(out_dir, force=force)
            target.mkdir(exist_ok=True)
            if read_marker(target) is None:
                write_file_atomic(target / MARKER, marker_json(problem, kind))
    except OSError as exc:
        raise _cannot(exc, str(out_dir)) from None
    return Path(out_dir)


def write_file_atomic(path: str | Path, content: bytes | str) -> Path:
    """Write one file atomically (temporary sibling, then rename; mode 0o666 less the umask).
    A temporary sibling of the same name left by a dead process is deleted first."""
    p = Path(path)
    data = content.encode("utf-8") if isinstance(content, str) else content
    tmp = _side(p, "tmp")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        for _, stale in _stale(p):
            _remove(stale)
        _write_file(tmp, data)
        os.replace(tmp, p)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise InputError(
            f"cannot write ({exc.strerror or exc})",
            str(p),
            "check free space and permissions, or choose another --out",
        ) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return p

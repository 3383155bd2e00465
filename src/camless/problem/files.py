"""Input files (problem files, current tables): read as bytes only if they are regular files of a
bounded size, so that a FIFO, a device (a symlink to /dev/zero) or a huge file is refused at once
instead of blocking or filling the memory.
"""

from __future__ import annotations

import stat
from pathlib import Path

from camless.errors import InputError

MAX_PROBLEM_BYTES = 1 << 20  # 1 MiB: the shipped problem file is 7 kB
# a current table at the finest sample time (1 us) over one engine cycle at the lowest speed
# (100 rpm: 1.2 s) has 1.2 million rows of ~40 bytes
MAX_TABLE_BYTES = 256 << 20


def read_input_file(path: str | Path, what: str, max_bytes: int, hint: str) -> bytes:
    """The bytes of the regular file ``path`` (symlinks followed); InputError if it is missing, a
    folder, not a regular file, larger than ``max_bytes`` or unreadable. ``what`` names the file
    in messages ("problem file", "current table")."""
    p = Path(path)
    where = str(p)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise InputError(f"{what} not found", where, hint) from None
    except OSError as exc:
        raise InputError(f"cannot read the {what} ({exc.strerror or exc})", where, hint) from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"is a folder, not a {what}", where, hint)
    if not stat.S_ISREG(st.st_mode):
        kind = (
            "a FIFO (named pipe)"
            if stat.S_ISFIFO(st.st_mode)
            else "a device"
            if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
            else "a socket"
            if stat.S_ISSOCK(st.st_mode)
            else "not a file"
        )
        raise InputError(
            f"is {kind}, not a regular file: a {what} is read from a file", where, hint
        )
    if st.st_size > max_bytes:
        raise InputError(
            f"the {what} is {_size(st.st_size)}, more than the {_size(max_bytes)} "
            f"a {what} may have",
            where,
            hint,
        )
    try:
        with open(p, "rb", buffering=0) as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise InputError(f"cannot read the {what} ({exc.strerror or exc})", where) from None
    if len(data) > max_bytes:  # grew after the check
        raise InputError(
            f"the {what} is larger than the {_size(max_bytes)} a {what} may have", where, hint
        )
    return data


def _size(n: int) -> str:
    for unit, scale in (("MiB", 1 << 20), ("kiB", 1 << 10)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n} bytes"

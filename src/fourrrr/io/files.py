"""Files in and out, safely.

Writing is atomic: a temp file in the target's folder, fsync, then ``os.replace``, so a reader
sees the old file or the new one, never half of one, and a failure loses nothing. An output
only ever replaces a regular file (never a symlink, FIFO, device or folder) and never one of the
command's own inputs. Reading refuses what is not a regular file (a FIFO would block, a device
never end) and what is larger than the caller's limit. Every refusal and every OS failure is a
:class:`PathError`: one line naming the path.
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import stat
import tempfile
from collections.abc import Iterable
from pathlib import Path

from fourrrr.errors import PathError


def _describe(exc: OSError) -> str:
    return {
        errno.ENOSPC: "no space left on the device",
        errno.EACCES: "permission denied",
        errno.EPERM: "operation not permitted",
        errno.EROFS: "read-only file system",
        errno.EDQUOT: "disk quota exceeded",
        errno.ENAMETOOLONG: "file name too long",
        errno.ENOTDIR: "a part of the path is not a folder",
        errno.EISDIR: "is a folder",
        errno.ENOENT: "no such file or folder",
    }.get(exc.errno or -1, exc.strerror or str(exc))


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISREG, "a file"),
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISLNK, "a symbolic link"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def read_input_bytes(path: str | os.PathLike, what: str, max_bytes: int, error: type[ValueError] = PathError) -> bytes:
    """The bytes of the regular file ``path`` (``what`` names it in errors); ``error`` (a ValueError
    subclass taking one message) for a missing, unreadable, non-regular or oversized file."""
    path = Path(path)
    if not os.fspath(path):
        raise error(f"empty path given for the {what}")
    try:
        st = os.stat(path)
    except OSError as exc:
        if exc.errno == errno.ENOENT:
            raise error(f"{path}: no such {what}") from None
        raise error(f"{path}: cannot read the {what}: {_describe(exc)}") from None
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{path}: cannot read the {what}: it is {_kind(st.st_mode)}, not a regular file")
    if st.st_size > max_bytes:
        raise error(f"{path}: the {what} is {st.st_size} bytes, more than the {max_bytes} this reads")
    try:
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"{path}: cannot read the {what}: {_describe(exc)}") from None
    if len(data) > max_bytes:
        raise error(f"{path}: the {what} grew past {max_bytes} bytes while being read")
    return data


def _same_file(a: Path, b: Path) -> bool:
    with contextlib.suppress(OSError):
        return os.path.samefile(a, b)
    return os.path.abspath(a) == os.path.abspath(b)


def package_roots() -> tuple[Path, ...]:
    """The installed packages of this distribution, which no command writes into (found without
    importing them: the env package is a layer above this one)."""
    import importlib.util

    from fourrrr.io.distribution import own_packages

    roots = [Path(__file__).resolve().parents[1]]
    for name in sorted(own_packages() - {"fourrrr"}):
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.submodule_search_locations:
            roots += [Path(p).resolve() for p in spec.submodule_search_locations]
    return tuple(roots)


def inside_package(path: str | os.PathLike) -> Path | None:
    """The installed package folder that ``path`` (resolved, links followed) lies in, else None."""
    target = Path(os.path.realpath(path))
    for root in package_roots():
        if target == root or root in target.parents:
            return root
    return None


def check_output(path: str | os.PathLike, what: str, inputs: Iterable[str | os.PathLike | None] = ()) -> Path:
    """Refuse, before any work is done, an output path that is empty, an existing folder, symlink,
    FIFO or device, inside the installed package (whose shipped files every command reads and a
    wheel carries), or the same file as one of ``inputs`` (``None`` entries are skipped). Returns it."""
    if not os.fspath(path):
        raise PathError(f"empty path given for the {what}")
    path = Path(path)
    root = inside_package(path)
    if root is not None:
        raise PathError(
            f"{path}: cannot write the {what} inside the installed package ({root}); the package is read-only "
            f"to its commands (its shipped models are read by name): write it elsewhere, e.g. runs/{path.name}"
        )
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise PathError(f"{path}: cannot write the {what}: {_describe(exc)}") from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise PathError(
            f"{path}: cannot write the {what}: it is {_kind(st.st_mode)}; an output replaces only a regular file"
        )
    for source in inputs:
        if source is not None and os.fspath(source) and _same_file(path, Path(source)):
            raise PathError(f"{path}: the {what} would overwrite the input {source}; choose another output path")
    return path


def check_output_folder(path: str | os.PathLike, what: str) -> Path:
    """Refuse an output folder path that is empty or exists as anything but a folder. Returns it."""
    if not os.fspath(path):
        raise PathError(f"empty path given for the {what}")
    path = Path(path)
    if os.path.lexists(path) and not path.is_dir():
        raise PathError(f"{path}: cannot write the {what} there: it is {_kind(os.lstat(path).st_mode)}, not a folder")
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes, what: str = "output file") -> Path:
    """Write ``data`` to ``path`` atomically; the folder is created if needed. Refuses (and an OS
    failure, e.g. a full disk, is) a :class:`PathError` naming the path; nothing is left behind."""
    path = check_output(path, what)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise PathError(f"{path}: cannot write the {what}: {_describe(exc)}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; a written file is an ordinary file
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise PathError(f"{path}: cannot write the {what}: {_describe(exc)}; nothing written") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str, what: str = "output file") -> Path:
    """Write UTF-8 ``text`` atomically (newlines as given)."""
    return atomic_write_bytes(path, text.encode("utf-8"), what)


def save_figure(fig, path: str | os.PathLike, **savefig_kwargs) -> Path:
    """Render a matplotlib figure to PNG in memory, then write it atomically."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", **savefig_kwargs)
    return atomic_write_bytes(path, buf.getvalue(), "figure")


_PATH_NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-")
MAX_PATH_NAME_CHARS = 64  # a name from a file, as one path component [characters]


def name_for_path(text: str) -> str:
    """Free text from a file (a robot's or an instrument's ``name``) as one safe path component: ASCII
    letters, digits, ``.``, ``_`` and ``-`` kept, every other character ``-``, no leading dot (no ``..``,
    no hidden file), at most :data:`MAX_PATH_NAME_CHARS`; never empty. A folder named after it stays
    under its parent."""
    safe = "".join(c if c in _PATH_NAME_CHARS else "-" for c in str(text)).lstrip(".")[:MAX_PATH_NAME_CHARS]
    return safe or "unnamed"


MAX_STUDY_FILE_BYTES = 512 * 2**20  # a study's JSON (study.json, an accuracy study's result) [bytes]


def read_json_file(path: str | os.PathLike, what: str, max_bytes: int = MAX_STUDY_FILE_BYTES) -> object:
    """The JSON document in the regular file ``path`` (``what`` names it), read by :func:`read_input_bytes`
    (a FIFO, a device or an oversized file is refused, not read without end); not JSON: one line."""
    data = read_input_bytes(path, what, max_bytes)
    try:
        return json.loads(data)
    except (ValueError, RecursionError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise PathError(f"{path}: the {what} is not JSON ({str(exc).splitlines()[0][:120]})") from None

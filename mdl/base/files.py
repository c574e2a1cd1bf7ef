"""Writing a result file so that no failure leaves half of it behind.

Every file mdl writes (a learned program, a formatted source, a picture, a graph) goes
through :func:`write_atomic`: the whole content is made first, in memory, then written to a
temporary file beside the target and renamed over it, so a reader sees the old file or
the new one, never a mixture, and a full disk or a Ctrl-C leaves the old file as it was.

What the target already is decides the rest, as a user of ``sed -i`` or an editor expects:

- a symbolic link is followed: the link stays, the file it points to gets the content;
- an existing file keeps its permission bits; a new one gets ``0666`` less the umask (a
  temporary file alone would be ``0600``);
- a file with other hard links is rewritten in place (a rename would split the names);
- anything else (a device, a pipe, a socket: ``/dev/full``, ``/dev/stdout``) is refused,
  never replaced: mdl writes regular files only, and program text goes to stdout anyway.
"""

from __future__ import annotations

import errno
import io
import os
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, Union

Content = Union[str, bytes, Callable[[io.BytesIO], object]]


class NotRegular(OSError):
    """The target exists and is not a regular file (a device, a pipe, a socket)."""

    def __init__(self, path: str | os.PathLike):
        super().__init__(errno.EINVAL, "not a regular file (mdl writes regular files only)", str(path))


def is_regular_or_new(path: str | os.PathLike) -> bool:
    """True when ``path`` (a link followed) is a regular file or does not exist yet."""
    try:
        return stat.S_ISREG(os.stat(path).st_mode)
    except (FileNotFoundError, NotADirectoryError):
        return True


def why_unwritable(path: str | os.PathLike) -> str | None:
    """Why mdl could not write ``path``, or None when it can be tried.

    mdl writes a temporary file in the folder of the target (a link followed) and renames
    it, so the target must be a regular file or new, and its folder must be a folder that
    exists and takes new files; asked before any work, so that a long run does not end in
    a file it cannot write.  A path whose "folder" is a file or a pipe, a loop of links or
    a name too long is said as such, not found out at the end."""
    try:
        st = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        st = None  # new, or a "folder" on its way that is not one: said below
    except OSError as err:  # a loop of links, a name too long, no permission to look
        return err.strerror or str(err)
    if st is not None and stat.S_ISDIR(st.st_mode):
        return "it is a folder"
    if st is not None and not stat.S_ISREG(st.st_mode):
        return "it is not a regular file (a device or a pipe); mdl writes regular files only"
    folder = Path(os.path.realpath(path)).parent
    try:
        if not stat.S_ISDIR(os.stat(folder).st_mode):
            return f"{folder} is not a folder"
    except (FileNotFoundError, NotADirectoryError):
        return f"the folder {folder} does not exist"
    except OSError as err:
        return f"the folder {folder}: {err.strerror or err}"
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"the folder {folder} is not writable"
    return None


PICTURES = (".png", ".svg")  # what a picture of mdl is written as


def why_no_picture(path: str | os.PathLike) -> str | None:
    """Why a picture could not be drawn to ``path`` (its suffix, ``why_unwritable``), or None."""
    why = why_unwritable(path)
    if why is None and Path(path).suffix.lower() not in PICTURES:
        return "the picture is a .png or .svg file"
    return why


def render(content: Content) -> bytes:
    """The bytes of ``content``: UTF-8 text as it is (no newline translation), bytes, or
    what a function writes into a binary buffer (``lambda fh: fig.savefig(fh, ...)``)."""
    if isinstance(content, str):
        return content.encode("utf-8")
    if isinstance(content, bytes):
        return content
    buf = io.BytesIO()
    content(buf)
    return buf.getvalue()


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def replacing(path: str | os.PathLike, suffix: str = ".tmp") -> Iterator[str]:
    """A path to write the new content of ``path`` to (by us or by another program, such
    as Graphviz's ``dot``), put in place when the block ends without error.

    It is a temporary file beside the target, with the target's permission bits (or those
    a plain open gives a new file), renamed over it at the end and removed on failure; for
    a file with other hard links it is the file itself (see above).
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise IsADirectoryError(21, "is a folder", str(path))
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise NotRegular(path)
    target = Path(os.path.realpath(path))
    if st is not None and st.st_nlink > 1:
        yield str(target)
        return
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix, dir=target.parent)
    os.close(fd)
    try:
        os.chmod(tmp, stat.S_IMODE(st.st_mode) if st is not None else 0o666 & ~_umask())
        yield tmp
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


@contextmanager
def atomic_open(path: str | os.PathLike) -> Iterator[io.TextIOBase]:
    """A UTF-8 text stream (no newline translation) to ``path``, for content too large to
    make in memory first (a graph of millions of nodes); the rules of :func:`replacing`."""
    with replacing(path) as where, open(where, "w", encoding="utf-8", newline="\n") as fh:
        yield fh


def write_atomic(path: str | os.PathLike, content: Content) -> None:
    """Write ``content`` (see :func:`render`) to ``path``; on failure nothing has changed.

    Raises
    ------
    OSError
        The folder is missing or not writable, the disk is full, the target is a folder.
    """
    data = render(content)  # before anything is opened: a failure here touches no file
    with replacing(path) as where, open(where, "wb") as fh:
        fh.write(data)


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """True when ``a`` and ``b`` name one file: the same path once links are followed, or
    one file under two names (a hard link)."""
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def stream_file(stream) -> str | None:
    """The path of the regular file that ``stream`` writes to (a shell's ``> file``), or
    None for a terminal, a pipe, or a stream without a descriptor (a string buffer).

    The kernel knows the name behind a descriptor (``/proc/self/fd`` on Linux,
    ``F_GETPATH`` on macOS); it is trusted only if that name is still the same file.
    """
    try:
        fd = stream.fileno()
        here = os.fstat(fd)
    except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is both
        return None
    if not stat.S_ISREG(here.st_mode):
        return None
    names = []
    for link in (f"/proc/self/fd/{fd}", f"/dev/fd/{fd}"):
        try:
            names.append(os.readlink(link))
        except OSError:
            pass
    try:
        import fcntl

        names.append(os.fsdecode(fcntl.fcntl(fd, fcntl.F_GETPATH, bytes(1024)).rstrip(b"\0")))
    except (ImportError, AttributeError, OSError, ValueError):
        pass
    for name in names:
        try:
            if os.path.isabs(name) and os.path.samestat(os.stat(name), here):
                return name
        except OSError:
            continue
    return None


__all__ = ["NotRegular", "atomic_open", "is_regular_or_new", "render", "replacing", "same_file", "stream_file",
           "why_no_picture", "why_unwritable", "write_atomic"]

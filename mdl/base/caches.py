"""mdl's caches on disk, trusted as ssh trusts its files: the rule, and reads and writes.

mdl's object files are machine code it runs, and lark's parse tables are pickles: loading
one runs whatever code it names.  So a cache is used only where no one but the user running mdl
(or root, for an installation's own folders) can have written it:

* a cache folder is used only if it is owned by the user or root and is not writable by
  group or others (a group that is the user's own private group, named as the user and
  with no other member, may write, as Debian's ssh allows for umask 002); nor is it used
  when a file in it breaks the same rule, or is not a regular file (a link, a FIFO, a
  device), or is larger than ``MAX_FILE``;
* a cache file mdl reads itself (an object file, the kept exponentials) is opened as a regular file
  of the cache: no link is followed, a FIFO or a device is refused, at most ``cap`` bytes
  are read; and it is written atomically, by a new private file renamed over it, so a link
  there is replaced, never written through.

What is not used is said once (``untrusted``, ``no_cache``): mdl then runs without that cache.
"""

from __future__ import annotations

import importlib.util
import logging
import os
import stat
import tempfile
from pathlib import Path

log = logging.getLogger("mdl")
_said: set[str] = set()
_UNTRUSTED: dict[str, str | None] = {}  # cache folder -> why it is not used (None: it is)

MAX_FILE = 1 << 28  # 256 MiB: the largest object file of mdl's core is about 150 KiB


def _group_is_private(gid: int, uid: int) -> bool:
    """Whether group ``gid`` is user ``uid``'s own private group (its name, no other member)."""
    try:
        import grp
        import pwd

        user, group = pwd.getpwuid(uid).pw_name, grp.getgrgid(gid)
    except (ImportError, KeyError):
        return False
    return group.gr_name == user and set(group.gr_mem) <= {user}


def problem_of(st: os.stat_result) -> str | None:
    """Why a folder or file with this status may not be trusted, or None."""
    if hasattr(os, "getuid") and st.st_uid not in (os.getuid(), 0):
        return f"is owned by another user (uid {st.st_uid})"
    if st.st_mode & stat.S_IWOTH or (st.st_mode & stat.S_IWGRP and not _group_is_private(st.st_gid, st.st_uid)):
        return "is writable by group or others"
    return None


def folder_problem(folder: str | os.PathLike) -> str | None:
    """Why the cache folder may not be used (see the module's rule), or None; a folder
    that does not exist yet has none (its creator makes it)."""
    try:
        st = os.stat(folder)
    except FileNotFoundError:
        return None
    except OSError as err:
        return f"cannot be read ({err.strerror})"
    if not stat.S_ISDIR(st.st_mode):
        return "is not a folder"
    problem = problem_of(st)
    if problem:
        return problem
    try:
        entries = list(os.scandir(folder))
    except OSError as err:
        return f"cannot be listed ({err.strerror})"
    for entry in entries:
        try:
            est = entry.stat(follow_symlinks=False)
        except OSError:
            continue  # gone since it was listed
        if stat.S_ISDIR(est.st_mode):
            continue  # not read as a cache file
        if not stat.S_ISREG(est.st_mode):
            return f"holds {entry.name}, which is not a regular file"
        problem = problem_of(est) or (f"is larger than {MAX_FILE} bytes" if est.st_size > MAX_FILE else None)
        if problem:
            return f"holds {entry.name}, which {problem}"
    return None


def read_file(path: str | os.PathLike, cap: int) -> bytes | None:
    """The content of cache file ``path``, or None when there is none or it may not be
    read: not a regular file (a link is not followed), not trusted, or over ``cap`` bytes."""
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)  # a FIFO opens at once with O_NONBLOCK, and is refused below
    except OSError:
        return None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or problem_of(st) or st.st_size > cap:
            return None
        chunks, size = [], 0
        while size <= cap:
            chunk = os.read(fd, cap + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        return None if size > cap else b"".join(chunks)
    except OSError:
        return None
    finally:
        os.close(fd)


def write_file(path: str | os.PathLike, data: bytes) -> None:
    """``data`` into cache file ``path`` atomically: a new file only the user can write,
    renamed over ``path`` (a link there is replaced, not followed).  Raises OSError."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def package_folder(name: str) -> Path | None:
    """The folder of the installed package ``name``, found without importing it (the
    versions that key a cache: numba's for object files, scipy's for exponentials)."""
    spec = importlib.util.find_spec(name)
    locations = getattr(spec, "submodule_search_locations", None) if spec else None
    return Path(list(locations)[0]) if locations else None


def folders(name: str, beside: str | os.PathLike) -> list[Path]:
    """Where mdl's own cache ``name`` (numba's is numba's) may be, in the order it is looked
    for: ``$NUMBA_CACHE_DIR/name`` when that is set (mdl sets it from MDL_CACHE_DIR), else
    the ``__pycache__`` folder beside the module ``beside``, then ``mdl/name`` in the user's
    cache (``$XDG_CACHE_HOME``, else ``~/.cache``)."""
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        return [Path(env) / name]
    user = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return [Path(beside).parent / "__pycache__", Path(user) / "mdl" / name]


def writable(candidates: list[Path]) -> Path | None:
    """The first of ``candidates`` that may be trusted and written (made if need be), else None."""
    for folder in candidates:
        if untrusted(folder):
            continue
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(folder, os.W_OK):
            return folder
    return None


def say_once(key: str, message: str, *args) -> None:
    """``message`` on the ``mdl`` logger, the first time ``key`` is said in this process."""
    if key not in _said:
        _said.add(key)
        log.warning(message, *args)


def no_cache(err: Exception) -> None:
    """Say, once, that compiled code cannot be kept (``err``: why)."""
    say_once("no-cache", "no folder for compiled code can be written (%s); mdl's compiled code is not kept, so "
                         "every run compiles it again (set MDL_CACHE_DIR to a writable folder)", err)


def untrusted(folder: str | os.PathLike | None) -> bool:
    """Whether the cache ``folder`` of compiled code may not be used (the rule above), said
    once per folder."""
    if folder is None:
        return False
    folder = str(folder)
    if folder not in _UNTRUSTED:
        _UNTRUSTED[folder] = folder_problem(folder)
    why = _UNTRUSTED[folder]
    if why:
        say_once(f"untrusted:{folder}", "the cache folder %s %s, so mdl's compiled code is neither read from it nor "
                                        "kept there: every run compiles it again (set MDL_CACHE_DIR to a folder only "
                                        "you can write)", folder, why)
    return bool(why)


__all__ = ["MAX_FILE", "folder_problem", "folders", "no_cache", "package_folder", "problem_of", "read_file",
           "say_once", "untrusted", "writable", "write_file"]

"""The command line's standard streams: names that are not UTF-8, a reader of stdout that
goes away (``| head``), a stdout that cannot be written."""

from __future__ import annotations

import io
import os
import sys

import click


class ReaderGone(Exception):
    """stdout's reader closed the pipe (``| head``); click would make it exit 1, bad input."""


class Stdout:
    """sys.stdout, but a reader that goes away (``mdl check *.mdl | head -1``) ends the
    output, not the work: the rest goes to the null device and the command exits with the
    code of what it did (1 if a file was bad), as if every line had been read."""

    def __init__(self, stream):
        self._stream = stream
        self.gone = False

    def _guard(self, call, *args):
        if self.gone:
            return None
        try:
            return call(*args)
        except BrokenPipeError:
            self.gone = True
            drop_stdout()
            return None

    def write(self, text: str) -> int:
        self._guard(self._stream.write, text)
        return len(text)

    def flush(self) -> None:
        self._guard(self._stream.flush)

    def __getattr__(self, name):
        return getattr(self._stream, name)


class Group(click.Group):
    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except BrokenPipeError as err:
            raise ReaderGone() from err


def name_safe_streams() -> None:
    """A file name that is not UTF-8 reaches Python as surrogates; printed, it must not
    raise. stdout gives its bytes back as they were (as ls does), stderr escapes them."""
    for stream, errors in ((sys.stdout, "surrogateescape"), (sys.stderr, "backslashreplace")):
        try:
            stream.reconfigure(errors=errors)
        except (AttributeError, ValueError, io.UnsupportedOperation):  # not a text file (captured, replaced)
            pass


def has_descriptor(stream) -> bool:
    try:
        stream.fileno()
        return True
    except (AttributeError, OSError, ValueError):  # captured (tests), replaced
        return False


def drop_stdout() -> None:
    """Point stdout at the null device, so that the flush at exit fails no more."""
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError):  # no file descriptor (captured in tests)
        pass


def install() -> None:
    """Make the process's streams safe for the command line (once per process)."""
    name_safe_streams()
    if not isinstance(sys.stdout, Stdout) and has_descriptor(sys.stdout):
        sys.stdout = Stdout(sys.stdout)


__all__ = ["Group", "ReaderGone", "Stdout", "drop_stdout", "install"]

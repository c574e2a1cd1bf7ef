"""The server's state: the analyses, the lenses' results and work, and how it reports.

``server`` is the one ``MdlServer`` of the process; server.py and commands.py register
its features.  Its protocol (transport.py's, with the protocol's shutdown and exit) stops
the lenses' work at shutdown and ends the process at exit, a run going on or not.
"""

from __future__ import annotations

import asyncio
import itertools
import os
import threading
from urllib.parse import unquote

from lsprotocol import types
from pygls.lsp.server import LanguageServer
from pygls.protocol import lsp_method

from .. import __version__
from ..base.stopping import Budget
from . import lenses
from .analysis import diagnostics, read_unopened
from .convert import UTF16, file_of
from .transport import Protocol
from .worker import Analyser


class _Protocol(Protocol):
    @lsp_method(types.SHUTDOWN)
    def lsp_shutdown(self, *args):
        """The protocol's shutdown: the lenses' work is stopped, the other requests cancelled
        (pygls's own iterates the requests while the threads finishing them remove theirs)."""
        self._server.stop_work()
        for msg_id, future in list(self._request_futures.items()):
            if msg_id != self.msg_id and not future.done():
                future.cancel()
        self._shutdown = True
        yield from ()

    @lsp_method(types.EXIT)
    def lsp_exit(self, *args):
        """End the process now: a run in a worker thread does not hold it (0 after shutdown)."""
        os._exit(0 if self._shutdown else 1)
        yield from ()


class MdlServer(LanguageServer):
    """The server and what it remembers: the analyses (worker.py), the lenses' results."""

    def __init__(self):
        super().__init__("mdl", __version__, protocol_cls=_Protocol)
        self.results: dict[tuple[str, str, str], dict] = {}
        self.busy: dict[tuple[str, str, str], str] = {}
        self.budgets: set[Budget] = set()
        self.semantic: dict[str, tuple[str, list[int]]] = {}
        self.lock = threading.Lock()
        self.loop: asyncio.AbstractEventLoop | None = None
        self.analyser = Analyser(self.published)
        self.ids = itertools.count(1)

    @property
    def encoding(self) -> str:
        enc = self.workspace.position_encoding if self.protocol.initialized else None
        return getattr(enc, "value", enc) or UTF16

    def on_loop(self, func, *args) -> None:
        """Call ``func`` on the server's event loop (from any thread)."""
        if self.loop is not None:
            self.loop.call_soon_threadsafe(func, *args)

    def text_of(self, uri: str) -> tuple[str, int | None]:
        doc = self.workspace.text_documents.get(unquote(uri))  # pygls keys them unquoted
        return (doc.source, doc.version) if doc is not None else (read_unopened(uri), None)

    def submit(self, uri: str):
        text, version = self.text_of(uri)
        return self.analyser.submit(uri, file_of(uri), text, version, self.encoding)

    async def analysis(self, uri: str, fresh: bool = False):
        """The document's last analysis (``fresh``: of its current text), made if need be."""
        text, version = self.text_of(uri)
        a = self.analyser.good.get(uri) if not fresh else self.analyser.latest.get(uri)
        if a is not None and (a.text == text.replace("\r\n", "\n") or not fresh and version is not None):
            return a
        made = self.analyser.making(uri, version) if version is not None else None
        return await asyncio.wrap_future(made or self.submit(uri))

    def published(self, a) -> None:
        """The analysis thread finished the newest version of a document: its diagnostics."""
        if a.version is not None:
            self.on_loop(self.text_document_publish_diagnostics, types.PublishDiagnosticsParams(
                uri=a.uri, version=a.version, diagnostics=diagnostics(a)))

    def stop_work(self) -> None:
        with self.lock:
            for budget in self.budgets:
                budget.interrupted = True

    def tell(self, key: tuple, result: dict, message: str) -> None:
        """Keep a command's result for the lenses, say it, and ask the client to redraw them."""
        with self.lock:
            self.results[key] = result
            self.busy.pop(key, None)
        self.on_loop(self.window_show_message, types.ShowMessageParams(type=types.MessageType.Info, message=message))
        self.refresh_lenses()

    def refresh_lenses(self) -> None:
        caps = self.client_capabilities.workspace
        if caps is not None and caps.code_lens is not None and caps.code_lens.refresh_support:
            # The answer is nothing to wait for (and a client may refuse the request).
            self.on_loop(lambda: self.workspace_code_lens_refresh(None).add_done_callback(_ignore))

    def progress(self, title: str):
        """Report work as ``$/progress`` (when the client shows it): (report, end) functions."""
        window = self.client_capabilities.window
        if window is None or not window.work_done_progress:
            return (lambda *a: None), (lambda *a: None)
        token = f"mdl-{next(self.ids)}"
        begin = types.WorkDoneProgressBegin(title=title, cancellable=False)
        self.on_loop(lambda: self.work_done_progress.create(token, lambda *a: self.work_done_progress.begin(
            token, begin)).add_done_callback(_ignore))
        return (lambda message, pct=None: self.on_loop(self.work_done_progress.report, token,
                                                       types.WorkDoneProgressReport(message=message, percentage=pct)),
                lambda message: self.on_loop(self.work_done_progress.end, token,
                                             types.WorkDoneProgressEnd(message=message)))

    def warm_up(self, key: tuple, text: str, file: str) -> None:
        """The core compiled before a lens's budget starts, the compile shown as it happens."""
        shown = {}

        def begin():
            with self.lock:
                self.busy[key] = "⏳ compiling mdl's simulation core (once per installation, 5-20 s)"
            self.refresh_lenses()
            shown["end"] = self.progress("mdl: compiling the simulation core (once per installation)")[1]

        lenses.warm_up(text, file, begin, lambda: shown["end"]("compiled"))


server = MdlServer()


def _ignore(future) -> None:
    if not future.cancelled():
        future.exception()  # retrieved: a refusal is not an error of the server


__all__ = ["MdlServer", "server"]

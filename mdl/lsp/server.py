"""mdl lsp: the language server, over stdin and stdout (pygls 2, the lsp extra).

Every request is answered from one analysis of the document's current text (features.py),
made again when the text changes; diagnostics are published on open, change and save.
A program's run (the "run" lens, command ``mdl.run``) and learning (the "learn" lens,
``mdl.learn``) happen in a worker thread with a wall-clock cap, so the server keeps
answering meanwhile.
"""

from __future__ import annotations

import os
import sys
import threading
from pathlib import Path
from urllib.parse import unquote

from lsprotocol import types
from pygls.lsp.server import LanguageServer

from .. import __version__
from ..base.limits import limit
from . import features
from .convert import file_of

TRIGGERS = ["(", ",", "{", " ", "[", "\n"]


class MdlServer(LanguageServer):
    """The server and what it remembers: one analysis per open document, run results."""

    def __init__(self):
        super().__init__("mdl", __version__)
        self.analyses: dict[str, features.Analysis] = {}
        self.results: dict[tuple[str, str, str], dict] = {}
        self.lock = threading.Lock()

    def analysis(self, uri: str) -> features.Analysis:
        doc = self.workspace.text_documents.get(unquote(uri))  # pygls keys them unquoted
        text = doc.source if doc is not None else _read(uri)
        with self.lock:
            cached = self.analyses.get(uri)
        if cached is None or cached.text != text.replace("\r\n", "\n"):
            cached = features.analyse(text, file_of(uri))
            with self.lock:
                self.analyses[uri] = cached
        return cached

    def tell(self, key: tuple, result: dict, message: str) -> None:
        """Keep a command's result for the lenses, say it, and ask the client to redraw them."""
        with self.lock:
            self.results[key] = result
        self.window_show_message(types.ShowMessageParams(type=types.MessageType.Info, message=message))
        caps = self.client_capabilities.workspace
        if caps is not None and caps.code_lens is not None and caps.code_lens.refresh_support:
            # The answer is nothing to wait for (and a client may refuse the request).
            self.workspace_code_lens_refresh(None).add_done_callback(_ignore)

    def publish(self, uri: str) -> None:
        a = self.analysis(uri)
        doc = self.workspace.get_text_document(uri)
        self.text_document_publish_diagnostics(types.PublishDiagnosticsParams(
            uri=uri, version=doc.version, diagnostics=features.diagnostics(a)))


def _read(uri: str) -> str:
    """A document the client asks about without having opened it: as it is on disk, if it
    is a readable ``.mdl`` file (the server reads no other kind); else nothing."""
    path = Path(file_of(uri))
    try:
        if path.suffix != ".mdl" or not path.is_file():  # a FIFO would block the server
            return ""
        with path.open("rb") as fh:  # no more than the parser takes (it refuses the rest)
            return fh.read(limit("source_bytes") + 1).decode("utf-8", "replace")
    except (OSError, ValueError):
        return ""


server = MdlServer()


@server.feature(types.TEXT_DOCUMENT_DID_OPEN)
def did_open(ls: MdlServer, params: types.DidOpenTextDocumentParams) -> None:
    ls.publish(params.text_document.uri)


@server.feature(types.TEXT_DOCUMENT_DID_CHANGE)
def did_change(ls: MdlServer, params: types.DidChangeTextDocumentParams) -> None:
    ls.publish(params.text_document.uri)


@server.feature(types.TEXT_DOCUMENT_DID_SAVE)
def did_save(ls: MdlServer, params: types.DidSaveTextDocumentParams) -> None:
    with ls.lock:  # the saved file may be included by the others: analyse every one again
        ls.analyses.clear()
    for uri in list(ls.workspace.text_documents):
        ls.publish(uri)


@server.feature(types.TEXT_DOCUMENT_DID_CLOSE)
def did_close(ls: MdlServer, params: types.DidCloseTextDocumentParams) -> None:
    with ls.lock:
        ls.analyses.pop(params.text_document.uri, None)
    ls.text_document_publish_diagnostics(types.PublishDiagnosticsParams(uri=params.text_document.uri, diagnostics=[]))


@server.feature(types.TEXT_DOCUMENT_FORMATTING)
def formatting(ls: MdlServer, params: types.DocumentFormattingParams) -> list[types.TextEdit]:
    a = ls.analysis(params.text_document.uri)
    return features.formatting(a.text, a.file)


@server.feature(types.TEXT_DOCUMENT_HOVER)
def hover(ls: MdlServer, params: types.HoverParams) -> types.Hover | None:
    return features.hover(ls.analysis(params.text_document.uri), params.position)


@server.feature(types.TEXT_DOCUMENT_DEFINITION)
def definition(ls: MdlServer, params: types.DefinitionParams) -> list[types.Location]:
    return features.definition(ls.analysis(params.text_document.uri), params.position)


@server.feature(types.TEXT_DOCUMENT_REFERENCES)
def references(ls: MdlServer, params: types.ReferenceParams) -> list[types.Location]:
    uri = params.text_document.uri
    with ls.lock:  # the other open files, which may include this one
        others = [a for u, a in ls.analyses.items() if u != uri]
    return features.references(ls.analysis(uri), params.position, params.context.include_declaration, others)


@server.feature(types.TEXT_DOCUMENT_CODE_ACTION,
                types.CodeActionOptions(code_action_kinds=[types.CodeActionKind.QuickFix]))
def code_actions(ls: MdlServer, params: types.CodeActionParams) -> list[types.CodeAction]:
    uri = params.text_document.uri
    return features.code_actions(ls.analysis(uri), uri, list(params.context.diagnostics))


@server.feature(types.TEXT_DOCUMENT_DOCUMENT_LINK)
def document_links(ls: MdlServer, params: types.DocumentLinkParams) -> list[types.DocumentLink]:
    return features.document_links(ls.analysis(params.text_document.uri))


@server.feature(types.TEXT_DOCUMENT_COMPLETION, types.CompletionOptions(trigger_characters=TRIGGERS))
def completion(ls: MdlServer, params: types.CompletionParams) -> types.CompletionList:
    return features.completion(ls.analysis(params.text_document.uri), params.position)


@server.feature(types.TEXT_DOCUMENT_DOCUMENT_SYMBOL)
def document_symbols(ls: MdlServer, params: types.DocumentSymbolParams) -> list[types.DocumentSymbol]:
    return features.document_symbols(ls.analysis(params.text_document.uri))


@server.feature(types.TEXT_DOCUMENT_CODE_LENS)
def code_lens(ls: MdlServer, params: types.CodeLensParams) -> list[types.CodeLens]:
    uri = params.text_document.uri
    with ls.lock:
        results = dict(ls.results)
    return features.lenses(ls.analysis(uri), uri, results)


@server.command(features.RUN_COMMAND)
@server.thread()
def run(ls: MdlServer, *args) -> dict:
    """``mdl.run [uri, program]``: run it, remember the result for the lens, say it."""
    if len(args) != 2 or not all(isinstance(a, str) for a in args):
        return {"status": "error", "message": "mdl.run takes a document URI and a program name"}
    uri, name = args
    a = ls.analysis(uri)
    result = features.run_program(a.text, a.file, name)
    ls.tell((uri, name, a.text), result, f"{name}: {features.lens_title(result)}")
    return result


@server.command(features.LEARN_COMMAND)
@server.thread()
def learn(ls: MdlServer, *args) -> dict:
    """``mdl.learn [uri]``: learn the document's optimal program, show it on the lens."""
    if len(args) != 1 or not isinstance(args[0], str):
        return {"status": "error", "message": "mdl.learn takes a document URI"}
    (uri,) = args
    a = ls.analysis(uri)
    result = features.learn_problem(a.text, a.file)
    ls.tell((uri, features.LEARN_COMMAND, a.text), result, features.learn_title(result))
    return result


def _ignore(future) -> None:
    if not future.cancelled():
        future.exception()  # retrieved: a refusal is not an error of the server


def serve() -> None:
    """Answer an editor on stdin and stdout until it says exit.

    The protocol gets copies of the two descriptors, and Python's stdout becomes stderr:
    a stray print cannot corrupt the stream, and the command line's own flush at exit
    finds its stdout open after the server closed its copy.
    """
    stdin = os.fdopen(os.dup(sys.stdin.fileno()), "rb")
    stdout = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    sys.stdout = sys.stderr
    server.start_io(stdin, stdout)


__all__ = ["MdlServer", "serve", "server"]

"""mdl lsp: the language server, over stdin and stdout (pygls 2, the lsp extra).

A change of a document is analysed in the analysis thread (worker.py), the newest version
cancelling an older one; its diagnostics are published when it is done.  Requests on
names (hover, definition, references, completion, ...) answer at once from the last
analysis; formatting and rename, which must see the current text, wait for it.  A
program's run (the "run" lens, command ``mdl.run``) and learning (the "learn" lens,
``mdl.learn``) happen in a worker thread with a wall-clock cap, reported as ``$/progress``.
The wire and the lifecycle are checked in transport.py.
"""

from __future__ import annotations

import asyncio
import os
import sys
import threading

from lsprotocol import types
from pygls.exceptions import JsonRpcException

from .. import UsageError
from ..base.limits import limit
from . import commands, complete, edits, lenses, navigate, tokens  # noqa: F401 - commands: mdl.run, mdl.learn
from .convert import file_of
from .session import MdlServer, server
from .transport import Writer, read_messages

TRIGGERS = ["(", ",", "{", " ", "[", "\n", '"', "/"]
REQUEST_FAILED = -32803


@server.feature(types.INITIALIZED)
def initialized(ls: MdlServer, params) -> None:
    ls.loop = asyncio.get_running_loop()


@server.feature(types.TEXT_DOCUMENT_DID_OPEN)
def did_open(ls: MdlServer, params: types.DidOpenTextDocumentParams) -> None:
    ls.loop = ls.loop or asyncio.get_running_loop()
    ls.submit(params.text_document.uri)


@server.feature(types.TEXT_DOCUMENT_DID_CHANGE)
def did_change(ls: MdlServer, params: types.DidChangeTextDocumentParams) -> None:
    ls.submit(params.text_document.uri)


@server.feature(types.TEXT_DOCUMENT_DID_SAVE)
def did_save(ls: MdlServer, params: types.DidSaveTextDocumentParams) -> None:
    for doc in list(ls.workspace.text_documents.values()):  # the saved file may be included by the others
        ls.submit(doc.uri)


@server.feature(types.TEXT_DOCUMENT_DID_CLOSE)
def did_close(ls: MdlServer, params: types.DidCloseTextDocumentParams) -> None:
    ls.analyser.forget(params.text_document.uri)
    ls.semantic.pop(params.text_document.uri, None)
    ls.text_document_publish_diagnostics(types.PublishDiagnosticsParams(uri=params.text_document.uri, diagnostics=[]))


@server.feature(types.TEXT_DOCUMENT_FORMATTING)
async def formatting(ls: MdlServer, params: types.DocumentFormattingParams) -> list[types.TextEdit]:
    text, _ = ls.text_of(params.text_document.uri)
    return await asyncio.get_running_loop().run_in_executor(None, edits.formatting, text,
                                                            file_of(params.text_document.uri))


@server.feature(types.TEXT_DOCUMENT_HOVER)
async def hover(ls: MdlServer, params: types.HoverParams) -> types.Hover | None:
    return navigate.hover(await ls.analysis(params.text_document.uri), params.position)


@server.feature(types.TEXT_DOCUMENT_DEFINITION)
async def definition(ls: MdlServer, params: types.DefinitionParams) -> list[types.Location]:
    return navigate.definition(await ls.analysis(params.text_document.uri), params.position)


@server.feature(types.TEXT_DOCUMENT_REFERENCES)
async def references(ls: MdlServer, params: types.ReferenceParams) -> list[types.Location]:
    uri = params.text_document.uri
    return navigate.references(await ls.analysis(uri), params.position, params.context.include_declaration,
                               ls.analyser.others(uri))


@server.feature(types.TEXT_DOCUMENT_DOCUMENT_HIGHLIGHT)
async def document_highlight(ls: MdlServer, params: types.DocumentHighlightParams) -> list[types.DocumentHighlight]:
    return navigate.highlights(await ls.analysis(params.text_document.uri), params.position)


def _refused(err: UsageError) -> JsonRpcException:
    """A request the server declines (a rename of a keyword), as the protocol's error."""
    return JsonRpcException(message=err.message, code=REQUEST_FAILED)


@server.feature(types.TEXT_DOCUMENT_PREPARE_RENAME)
async def prepare_rename(ls: MdlServer, params: types.PrepareRenameParams):
    try:
        return navigate.prepare_rename(await ls.analysis(params.text_document.uri, fresh=True), params.position)
    except UsageError as err:
        raise _refused(err) from None


@server.feature(types.TEXT_DOCUMENT_RENAME)
async def rename(ls: MdlServer, params: types.RenameParams) -> types.WorkspaceEdit:
    uri = params.text_document.uri
    try:
        a = await ls.analysis(uri, fresh=True)
        return navigate.rename(a, params.position, params.new_name, ls.analyser.others(uri))
    except UsageError as err:
        raise _refused(err) from None


@server.feature(types.TEXT_DOCUMENT_CODE_ACTION,
                types.CodeActionOptions(code_action_kinds=[types.CodeActionKind.QuickFix]))
async def code_actions(ls: MdlServer, params: types.CodeActionParams) -> list[types.CodeAction]:
    return edits.code_actions(await ls.analysis(params.text_document.uri), list(params.context.diagnostics))


@server.feature(types.TEXT_DOCUMENT_DOCUMENT_LINK)
async def document_links(ls: MdlServer, params: types.DocumentLinkParams) -> list[types.DocumentLink]:
    return navigate.document_links(await ls.analysis(params.text_document.uri))


@server.feature(types.TEXT_DOCUMENT_COMPLETION, types.CompletionOptions(trigger_characters=TRIGGERS))
async def completion(ls: MdlServer, params: types.CompletionParams) -> types.CompletionList:
    uri = params.text_document.uri
    return complete.completion(await ls.analysis(uri), params.position, ls.text_of(uri)[0])


@server.feature(types.TEXT_DOCUMENT_SIGNATURE_HELP, types.SignatureHelpOptions(trigger_characters=["(", ","]))
async def signature_help(ls: MdlServer, params: types.SignatureHelpParams) -> types.SignatureHelp | None:
    uri = params.text_document.uri
    return complete.signature_help(await ls.analysis(uri), params.position, ls.text_of(uri)[0])


@server.feature(types.TEXT_DOCUMENT_DOCUMENT_SYMBOL)
async def document_symbols(ls: MdlServer, params: types.DocumentSymbolParams) -> list[types.DocumentSymbol]:
    return edits.document_symbols(await ls.analysis(params.text_document.uri))


@server.feature(types.TEXT_DOCUMENT_FOLDING_RANGE)
async def folding_ranges(ls: MdlServer, params: types.FoldingRangeParams) -> list[types.FoldingRange]:
    return edits.folding_ranges(await ls.analysis(params.text_document.uri))


SEMANTIC = types.SemanticTokensRegistrationOptions(legend=tokens.LEGEND, full=types.SemanticTokensFullDelta(delta=True),
                                                   document_selector=[types.TextDocumentFilterLanguage(language="mdl")])


async def _semantic(ls: MdlServer, uri: str) -> tuple[str, list[int], list[int] | None, str | None]:
    """(result id, data) of the document now, and the previous (data, id) sent."""
    a = await ls.analysis(uri)
    data = tokens.tokens(a, ls.text_of(uri)[0])
    result_id = str(next(ls.ids))
    old = ls.semantic.get(uri)
    ls.semantic[uri] = (result_id, data)
    return result_id, data, *(old[::-1] if old else (None, None))


@server.feature(types.TEXT_DOCUMENT_SEMANTIC_TOKENS_FULL, SEMANTIC)
async def semantic_tokens(ls: MdlServer, params: types.SemanticTokensParams) -> types.SemanticTokens:
    result_id, data, _, _ = await _semantic(ls, params.text_document.uri)
    return types.SemanticTokens(data=data, result_id=result_id)


@server.feature(types.TEXT_DOCUMENT_SEMANTIC_TOKENS_FULL_DELTA)
async def semantic_tokens_delta(ls: MdlServer, params: types.SemanticTokensDeltaParams):
    result_id, data, old, old_id = await _semantic(ls, params.text_document.uri)
    if old is None or old_id != params.previous_result_id:
        return types.SemanticTokens(data=data, result_id=result_id)
    return types.SemanticTokensDelta(edits=tokens.delta(old, data), result_id=result_id)


@server.feature(types.TEXT_DOCUMENT_CODE_LENS)
async def code_lens(ls: MdlServer, params: types.CodeLensParams) -> list[types.CodeLens]:
    a = await ls.analysis(params.text_document.uri)
    with ls.lock:
        results, busy = dict(ls.results), dict(ls.busy)
    return lenses.lenses(a, results, busy)


def serve() -> None:
    """Answer an editor on stdin and stdout until it says exit.

    The protocol gets copies of the two descriptors, and Python's stdout becomes stderr:
    a stray print cannot corrupt the stream, and the command line's own flush at exit
    finds its stdout open after the server closed its copy.  Messages are read in a
    thread of their own (transport.py) and handled on the event loop.
    """
    stdin = os.fdopen(os.dup(sys.stdin.fileno()), "rb")
    stdout = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    sys.stdout = sys.stderr
    protocol = server.protocol
    protocol.set_writer(Writer(stdout))
    max_body = 6 * limit("source_bytes") + (1 << 20)  # a whole file, every character escaped

    async def main():
        loop = server.loop = asyncio.get_running_loop()
        ended = loop.create_future()

        def refuse(why: str) -> None:
            loop.call_soon_threadsafe(protocol.error, None, -32600, why)

        def read() -> None:
            read_messages(stdin, lambda body: loop.call_soon_threadsafe(protocol.receive, body), refuse, max_body)
            loop.call_soon_threadsafe(ended.set_result, None)

        threading.Thread(target=read, name="mdl-stdin", daemon=True).start()
        await ended

    asyncio.run(main())
    os._exit(0 if protocol._shutdown else 1)  # stdin closed: the client is gone


__all__ = ["MdlServer", "serve", "server"]

"""The language server through three real clients' capability sets (pytest-lsp's Neovim 0.11,
Emacs 29 with eglot, VS Code): each offers its own position encoding (UTF-8, UTF-32,
UTF-16) and the server must count columns in it; semantic tokens, rename, navigation in
a file with errors, completion, signature help, folds and highlights.
"""

from __future__ import annotations

import asyncio
import os
import sys
from pathlib import Path

import pytest

pytest.importorskip("pygls")
pytest_lsp = pytest.importorskip("pytest_lsp")

from lsprotocol import types  # noqa: E402
from pytest_lsp import ClientServerConfig, LanguageClient, client_capabilities  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PLANAR = ROOT / "programs" / "planar.mdl"
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
SERVER = ClientServerConfig(server_command=[sys.executable, "-m", "mdl", "lsp"], server_env=ENV)
CLIENTS = {"neovim@v0.11.0": "utf-8", "emacs": "utf-32", "visual-studio-code": "utf-16"}
pytestmark = [pytest.mark.asyncio(loop_scope="module"), pytest.mark.slow]


@pytest_lsp.fixture(scope="module", config=SERVER, params=list(CLIENTS))
async def client(lsp_client: LanguageClient, request):
    lsp_client.encoding = CLIENTS[request.param]
    params = types.InitializeParams(capabilities=client_capabilities(request.param), root_uri=ROOT.as_uri())
    lsp_client.init_result = await lsp_client.initialize_session(params)
    yield
    await lsp_client.shutdown_session()


def units(text: str, encoding: str) -> int:
    """Code units of ``text``, counted here without the server's code."""
    if encoding == "utf-8":
        return len(text.encode("utf-8"))
    if encoding == "utf-16":
        return len(text.encode("utf-16-le")) // 2
    return len(text)


def where(client, text: str, needle: str, nth: int = 0) -> types.Position:
    """The protocol position of the ``nth`` ``needle`` in ``text``, in the client's encoding."""
    k = -1
    for _ in range(nth + 1):
        k = text.index(needle, k + 1)
    line = text.count("\n", 0, k)
    head = text[text.rfind("\n", 0, k) + 1:k]
    return types.Position(line=line, character=units(head, client.encoding))


_versions: dict[str, int] = {}


async def open_doc(client, path: Path, text: str) -> str:
    uri = path.resolve().as_uri()
    _versions[uri] = _versions.get(uri, 0) + 1
    client.diagnostics.pop(uri, None)
    client.text_document_did_open(types.DidOpenTextDocumentParams(text_document=types.TextDocumentItem(
        uri=uri, language_id="mdl", version=_versions[uri], text=text)))
    while uri not in client.diagnostics:
        await asyncio.wait_for(client.wait_for_notification(types.TEXT_DOCUMENT_PUBLISH_DIAGNOSTICS), 60)
    return uri


async def hover_text(client, uri: str, pos: types.Position) -> str | None:
    h = await client.text_document_hover_async(types.HoverParams(types.TextDocumentIdentifier(uri), pos))
    return None if h is None else h.contents.value


WIDE = ('grid k = ["🙂αβ", "η🙂.."] grid m = [zz]\n'
        'grid g = ["🙂🙂"] const B = 2 const C = B + 1 // 🙂 B\n')


async def test_the_encoding_the_client_offers_first_is_the_one_counted(client, tmp_path):
    assert client.init_result.capabilities.position_encoding == client.encoding
    uri = await open_doc(client, tmp_path / "wide.mdl", WIDE)
    (d,) = [d for d in client.diagnostics[uri] if d.code == "syntax"]  # the grids' cells are wrong too
    assert (d.range.start, d.range.end) == (where(client, WIDE, "zz"), where(client, WIDE, "]\ngrid g"))
    b = where(client, WIDE, "B", 1)  # B in C's value, after two emoji
    assert "const B = 2" in await hover_text(client, uri, b)
    found = await client.text_document_definition_async(types.DefinitionParams(types.TextDocumentIdentifier(uri), b))
    assert [f.range.start for f in found] == [where(client, WIDE, "B")]


async def test_rename_counts_in_the_clients_encoding(client, tmp_path):
    text = WIDE.replace("grid m = [zz]", "")
    uri = await open_doc(client, tmp_path / "wide2.mdl", text)
    edit = await client.text_document_rename_async(types.RenameParams(
        types.TextDocumentIdentifier(uri), where(client, text, "B", 1), "Bee"))
    starts = sorted((e.range.start.line, e.range.start.character) for e in edit.changes[uri])
    assert starts == sorted((p.line, p.character) for p in (where(client, text, "B"), where(client, text, "B", 1)))
    tokens = await client.text_document_semantic_tokens_full_async(types.SemanticTokensParams(
        types.TextDocumentIdentifier(uri)))
    if tokens is not None:  # Emacs 29 does not ask for semantic tokens; the server answers all alike
        line = col = 0
        found = set()
        data = tokens.data
        for k in range(0, len(data), 5):
            line += data[k]
            col = data[k + 1] + (col if data[k] == 0 else 0)
            found.add((line, col, data[k + 2]))
        b = where(client, text, "B", 1)
        assert (b.line, b.character, 1) in found


PLANAR_TEXT = PLANAR.read_text()


def decode(data: list[int], legend: types.SemanticTokensLegend) -> list[tuple]:
    out, line, col = [], 0, 0
    for k in range(0, len(data), 5):
        dl, dc, length, kind, mods = data[k:k + 5]
        line += dl
        col = dc + (col if dl == 0 else 0)
        names = {m for i, m in enumerate(legend.token_modifiers) if mods >> i & 1}
        out.append((line, col, length, legend.token_types[kind], names))
    return out


async def test_semantic_tokens_full_and_delta(client, tmp_path):
    caps = client.init_result.capabilities.semantic_tokens_provider
    legend = caps.legend
    uri = await open_doc(client, tmp_path / "planar.mdl", PLANAR_TEXT)
    full = await client.text_document_semantic_tokens_full_async(types.SemanticTokensParams(
        types.TextDocumentIdentifier(uri)))
    got = {}
    for line, col, length, kind, mods in decode(full.data, legend):
        word = PLANAR_TEXT.split("\n")[line][col:col + length]
        got.setdefault(word, (kind, mods))
    assert got["law"] == ("keyword", set()) and got["modes"] == ("keyword", set())
    assert got["k1"] == ("function", {"declaration"}) and got["xi1"] == ("event", {"declaration"})
    assert got["M"] == ("variable", {"declaration", "readonly"}) and got["x"] == ("variable", {"declaration"})
    assert got["u"] == ("parameter", {"declaration"}) and got["j"] == ("parameter", {"declaration"})
    assert got["norm"] == ("function", {"defaultLibrary"}) and got["horizon"] == ("property", set())
    assert got["0.75"][0] == "number" and got["^"][0] == "operator"
    assert any(k == "comment" for k, _ in got.values())
    changed = PLANAR_TEXT.replace("horizon: 5", "horizon: 4")
    _versions[uri] += 1
    client.text_document_did_change(types.DidChangeTextDocumentParams(
        types.VersionedTextDocumentIdentifier(uri=uri, version=_versions[uri]),
        [types.TextDocumentContentChangeWholeDocument(text=changed)]))
    client.diagnostics.pop(uri, None)
    while uri not in client.diagnostics:  # analysed: the tokens of this version are exact
        await asyncio.wait_for(client.wait_for_notification(types.TEXT_DOCUMENT_PUBLISH_DIAGNOSTICS), 60)
    delta = await client.text_document_semantic_tokens_full_delta_async(types.SemanticTokensDeltaParams(
        types.TextDocumentIdentifier(uri), previous_result_id=full.result_id))
    data = list(full.data)
    for e in getattr(delta, "edits", None) or []:
        data[e.start:e.start + e.delete_count] = e.data or []
    assert data == (delta.data if isinstance(delta, types.SemanticTokens) else data) and len(data) == len(full.data)


def include_pair(tmp_path) -> tuple[Path, str]:
    base = tmp_path / "laws.mdl"
    base.write_text(PLANAR_TEXT.split("// The paper's")[0])
    return base, 'include "laws.mdl"\nmodes (k1, xi1[1..5]), (k2, xi2[1..5])\ncost { terminal: norm(x) }\n'


async def test_rename_across_an_include_and_its_refusals(client, tmp_path):
    base, text = include_pair(tmp_path)
    uri = await open_doc(client, tmp_path / "main.mdl", text)
    k1 = where(client, text, "k1")
    ident = types.TextDocumentIdentifier(uri)
    prepared = await client.text_document_prepare_rename_async(types.PrepareRenameParams(ident, k1))
    assert prepared.placeholder == "k1" and prepared.range.start == k1
    edit = await client.text_document_rename_async(types.RenameParams(ident, k1, "push"))
    places = {(Path(u).name, e.range.start.line) for u, es in edit.changes.items() for e in es}
    assert places == {("main.mdl", 1), ("laws.mdl", PLANAR_TEXT.split("\n").index(
        "law k1: u = [[1, 0.1], [0, -1]] * x"))}
    for bad, why in (("law", "keyword"), ("k2", "taken"), ("norm", "built-in"), ("1x", "not a name")):
        with pytest.raises(Exception, match=why):
            await client.text_document_rename_async(types.RenameParams(ident, k1, bad))
    with pytest.raises(Exception, match="no name"):
        await client.text_document_prepare_rename_async(types.PrepareRenameParams(ident, where(client, text, "modes")))


async def test_names_in_a_statement_with_an_error_still_hover_and_jump(client, tmp_path):
    text = PLANAR_TEXT.replace("(k2, xi2[1..5])", "(kk2, xi2[1..5])").replace(
        "law k2: u = [[-1, 0], [-0.2, 2]] * x", "law k2: u = [[-1, 0], [-0.2, 2]] ** x")
    uri = await open_doc(client, tmp_path / "errors.mdl", text)
    codes = sorted(d.code for d in client.diagnostics[uri])
    assert codes == ["syntax", "undefined"], codes
    assert "law k1: u = [[1, 0.1], [0, -1]] * x" in await hover_text(client, uri, where(client, text, "k1", 1))
    assert "interrupt xi2[j in 1..5]: x[1]^2 < M * delta^j" in await hover_text(
        client, uri, where(client, text, "xi2", 2))  # in the modes (xi2's first: a comment)
    found = await client.text_document_definition_async(types.DefinitionParams(
        types.TextDocumentIdentifier(uri), where(client, text, "xi2", 2)))
    assert [f.range.start for f in found] == [where(client, text, "xi2", 1)]
    # the law with a syntax error: its text as written, never the stand-in (u = 0)
    k2 = await hover_text(client, uri, where(client, text, "k2"))
    assert "law k2: u = [[-1, 0], [-0.2, 2]] ** x" in k2 and "u = 0" not in k2
    assert "declared at line" in k2 and str(tmp_path) not in k2


async def test_hover_says_where_relative_to_the_document(client, tmp_path):
    base, text = include_pair(tmp_path)
    uri = await open_doc(client, tmp_path / "rel.mdl", text)
    shown = await hover_text(client, uri, where(client, text, "k1"))
    assert "declared at laws.mdl:" in shown and str(tmp_path) not in shown


async def labels(client, uri, pos) -> set[str]:
    result = await client.text_document_completion_async(types.CompletionParams(types.TextDocumentIdentifier(uri), pos))
    items = result.items if isinstance(result, types.CompletionList) else result or []
    return {i.label for i in items}


async def test_completion_where_it_belongs(client, tmp_path):
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "a.mdl").write_text("const A = 1\n")
    (tmp_path / "notes.txt").write_text("")
    text = (PLANAR_TEXT + '// a comment (k1, \ninclude "\ninclude "lib/\nmodes (k1, xi1[\n'
            "interrupt q: clamp(x[1], \n")
    uri = await open_doc(client, tmp_path / "complete.mdl", text)
    comment = where(client, text, "// a comment (k1, ")
    assert await labels(client, uri, types.Position(comment.line, comment.character + 18)) == set()
    first = where(client, text, 'include "\n')
    assert await labels(client, uri, types.Position(first.line, first.character + 9)) == {"lib/"}
    nested = where(client, text, 'include "lib/')
    assert await labels(client, uri, types.Position(nested.line, nested.character + 13)) == {"a.mdl"}
    index = where(client, text, "xi1[\n")
    inside = await labels(client, uri, types.Position(index.line, index.character + 4))
    assert "M" in inside and not {"xi1", "xi2", "k1"} & inside
    clamp = where(client, text, "clamp(x[1], ")
    sig = await client.text_document_signature_help_async(types.SignatureHelpParams(
        types.TextDocumentIdentifier(uri), types.Position(clamp.line, clamp.character + 12)))
    assert sig.signatures[0].label == "clamp(x, lo, hi)" and sig.active_parameter == 1


async def test_outline_folds_and_highlights(client, tmp_path):
    uri = await open_doc(client, tmp_path / "outline.mdl", PLANAR_TEXT)
    ident = types.TextDocumentIdentifier(uri)
    symbols = await client.text_document_document_symbol_async(types.DocumentSymbolParams(ident))
    if symbols and isinstance(symbols[0], types.DocumentSymbol):
        k1 = next(s for s in symbols if s.name == "k1")
        assert k1.detail == "law" and k1.selection_range.start == where(client, PLANAR_TEXT, "k1")
        assert {s.detail for s in symbols} <= {"problem", "const", "system", "law", "interrupt", "modes", "cost",
                                               "settings"}
    folds = await client.text_document_folding_range_async(types.FoldingRangeParams(ident))
    system = where(client, PLANAR_TEXT, "system continuous")
    assert any(f.start_line == system.line and f.end_line == system.line + 4 for f in folds)
    marks = await client.text_document_document_highlight_async(types.DocumentHighlightParams(
        ident, where(client, PLANAR_TEXT, "k1", 1)))
    assert sorted((m.range.start.line, m.kind) for m in marks) == sorted(
        [(where(client, PLANAR_TEXT, "k1").line, types.DocumentHighlightKind.Write),
         (where(client, PLANAR_TEXT, "k1", 1).line, types.DocumentHighlightKind.Read)])

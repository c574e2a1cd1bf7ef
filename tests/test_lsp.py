"""The language server end to end: ``mdl lsp`` as a subprocess over stdio, driven by
pytest-lsp's client with Visual Studio Code's client capabilities.

One server for the module (starting one costs a second); every test opens its own
document, so none depends on another's.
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
PROGRAMS = ROOT / "programs"
FUZZ = ROOT / "tests" / "cases" / "fuzz"
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
pytestmark = pytest.mark.asyncio(loop_scope="module")

BROKEN = """system continuous {
  state x = [1, 1]
  input u[2]
  flow x' = u
}
law k1: u = x ** 2
law k2: u = -x
interrupt xi: x[1] = 0
interrupt near: norm(x) < 0.1
modes (k2, near), (k2, far)
cost { terminal: norm(x) }
"""
FIXED = BROKEN.replace("x ** 2", "x^2").replace("x[1] = 0", "x[1] == 0").replace("far", "xi")


SERVER = ClientServerConfig(server_command=[sys.executable, "-m", "mdl", "lsp", "--stdio"], server_env=ENV)


@pytest_lsp.fixture(scope="module", config=SERVER)
async def client(lsp_client: LanguageClient):
    lsp_client.refreshes = []

    @lsp_client.feature(types.WORKSPACE_CODE_LENS_REFRESH)
    def refresh(*params):  # VS Code asks for the lenses again
        lsp_client.refreshes.append(params)

    params = types.InitializeParams(capabilities=client_capabilities("visual-studio-code"), root_uri=ROOT.as_uri())
    lsp_client.init_result = await lsp_client.initialize_session(params)
    yield
    await lsp_client.shutdown_session()


_versions: dict[str, int] = {}


async def open_doc(client: LanguageClient, path: Path, text: str | None = None) -> str:
    """Open ``path`` (with ``text``, or its contents) and wait for its diagnostics."""
    uri = path.resolve().as_uri()
    _versions[uri] = _versions.get(uri, 0) + 1
    client.diagnostics.pop(uri, None)
    client.text_document_did_open(types.DidOpenTextDocumentParams(text_document=types.TextDocumentItem(
        uri=uri, language_id="mdl", version=_versions[uri], text=path.read_text() if text is None else text)))
    await diagnostics_of(client, uri)
    return uri


async def diagnostics_of(client: LanguageClient, uri: str) -> None:
    """Wait for this document's diagnostics (others' may come first: a save republishes all)."""
    while uri not in client.diagnostics:
        await asyncio.wait_for(client.wait_for_notification(types.TEXT_DOCUMENT_PUBLISH_DIAGNOSTICS), 30)


def pos(line: int, col: int) -> types.Position:
    """1-based line and column, as the diagnostics say them."""
    return types.Position(line=line - 1, character=col - 1)


def at(text: str, needle: str, nth: int = 0, offset: int = 0) -> tuple[int, int]:
    """The 1-based (line, column) of the ``nth`` ``needle`` in ``text``, ``offset``
    characters in: the tests name places by what is written there."""
    k = -1
    for _ in range(nth + 1):
        k = text.index(needle, k + 1)
    k += offset
    return text.count("\n", 0, k) + 1, k - (text.rfind("\n", 0, k) + 1) + 1


def start(r: types.Range) -> tuple[int, int]:
    return r.start.line + 1, r.start.character + 1


async def test_server_says_what_it_can(client: LanguageClient):
    caps = client.init_result.capabilities
    assert client.init_result.server_info.name == "mdl"
    assert caps.hover_provider and caps.definition_provider and caps.references_provider
    assert caps.document_formatting_provider and caps.document_symbol_provider
    assert caps.code_lens_provider is not None and caps.document_link_provider is not None
    assert "(" in caps.completion_provider.trigger_characters
    assert sorted(caps.execute_command_provider.commands) == ["mdl.learn", "mdl.run"]  # what the lenses call
    for uri in ((PROGRAMS / "planar.mdl").as_uri(), "untitled:Untitled-1", "file:///nonexistent/x.mdl"):
        result = await client.text_document_hover_async(types.HoverParams(  # never opened: no error
            text_document=types.TextDocumentIdentifier(uri=uri), position=pos(1, 1)))
        assert result is None
        ident = types.TextDocumentIdentifier(uri)
        await client.text_document_code_lens_async(types.CodeLensParams(text_document=ident))


async def test_errors_at_their_ranges_then_cleared(client: LanguageClient, tmp_path):
    uri = await open_doc(client, tmp_path / "broken.mdl", BROKEN)
    found = client.diagnostics[uri]
    got = sorted((start(d.range), d.message) for d in found)
    assert [where for where, _ in got] == [at(BROKEN, "**"), at(BROKEN, "= 0"), at(BROKEN, "far")], got
    assert "power is written `^`" in got[0][1]
    assert "use `==`" in got[1][1]
    assert "undefined interrupt 'far'" in got[2][1]
    far = next(d for d in found if "far" in d.message)
    assert (far.range.end.line + 1, far.range.end.character + 1) == at(BROKEN, "far", offset=3)
    assert all(d.severity == types.DiagnosticSeverity.Error and d.source == "mdl" for d in found)

    actions = await client.text_document_code_action_async(types.CodeActionParams(
        text_document=types.TextDocumentIdentifier(uri=uri), range=found[0].range,
        context=types.CodeActionContext(diagnostics=list(found))))
    fixes = {a.title: a.edit.changes[uri][0] for a in actions}
    assert fixes["Write the power as ^"].new_text == "^" and fixes["Compare with =="].new_text == "=="
    assert (start(fixes["Write the power as ^"].range), len(fixes)) == (at(BROKEN, "**"), 2)

    _versions[uri] += 1
    client.diagnostics.pop(uri, None)
    client.text_document_did_change(types.DidChangeTextDocumentParams(
        text_document=types.VersionedTextDocumentIdentifier(uri=uri, version=_versions[uri]),
        content_changes=[types.TextDocumentContentChangeWholeDocument(text=FIXED)]))
    await diagnostics_of(client, uri)
    assert [d for d in client.diagnostics[uri] if d.severity == types.DiagnosticSeverity.Error] == []


async def test_an_included_files_error_is_at_the_include_line(client: LanguageClient, tmp_path):
    (tmp_path / "base.mdl").write_text("const A = 1 +\n")
    main = tmp_path / "main.mdl"
    uri = await open_doc(client, main, 'problem p\ninclude "base.mdl"\n' + FIXED)
    errors = [d for d in client.diagnostics[uri] if d.severity == types.DiagnosticSeverity.Error]
    assert [start(d.range) for d in errors] == [(2, 1)]
    assert errors[0].message.startswith("in base.mdl:1:")
    info = errors[0].related_information
    assert info and info[0].location.uri == (tmp_path / "base.mdl").as_uri()


async def test_a_scalar_state_indexed_points_at_its_declaration(client: LanguageClient, tmp_path):
    text = FIXED.replace("state x = [1, 1]", "state x = [1, 1]\n  state th = 0").replace(
        "flow x' = u", "flow x' = u\n  flow th' = 1").replace("x[1] == 0", "th[1] == 0")
    uri = await open_doc(client, tmp_path / "scalar.mdl", text)
    (d,) = [d for d in client.diagnostics[uri] if d.severity == types.DiagnosticSeverity.Error]
    assert start(d.range) == at(text, "th[1]") and "it is a scalar state" in d.message
    (info,) = d.related_information
    assert info.location.uri == uri and start(info.location.range) == at(text, "state th")


async def test_saving_an_included_file_refreshes_the_files_that_include_it(client: LanguageClient, tmp_path):
    base = tmp_path / "base.mdl"
    base.write_text("const A = 1 +\n")
    main = tmp_path / "main.mdl"
    main_uri = await open_doc(client, main, 'include "base.mdl"\n' + FIXED)
    assert any(d.severity == types.DiagnosticSeverity.Error for d in client.diagnostics[main_uri])
    base.write_text("const A = 1\n")
    base_uri = await open_doc(client, base)
    client.text_document_did_save(types.DidSaveTextDocumentParams(text_document=types.TextDocumentIdentifier(base_uri)))
    for _ in range(200):
        if not any(d.severity == types.DiagnosticSeverity.Error for d in client.diagnostics[main_uri]):
            break
        await asyncio.sleep(0.02)
    assert not any(d.severity == types.DiagnosticSeverity.Error for d in client.diagnostics[main_uri])


async def test_warnings_have_exact_ranges(client: LanguageClient, tmp_path):
    text = FIXED.replace("cost { terminal: norm(x) }\n", "")
    uri = await open_doc(client, tmp_path / "nocost.mdl", text)
    warnings = {d.message.split(":")[0]: d for d in client.diagnostics[uri]
                if d.severity == types.DiagnosticSeverity.Warning}
    assert start(warnings["no 'cost' block"].range) == at(text, "modes")
    law = warnings["law 'k1' is in no mode and no program"]
    assert (start(law.range), law.range.end.character + 1) == (at(text, "k1"), at(text, "k1", offset=2)[1])


async def test_formatting_is_mdl_fmt(client: LanguageClient, tmp_path):
    text = "const  A=1 // kept\nconst B = [1,2]\n"
    uri = await open_doc(client, tmp_path / "fmt.mdl", text)
    edits = await client.text_document_formatting_async(types.DocumentFormattingParams(
        text_document=types.TextDocumentIdentifier(uri=uri), options=types.FormattingOptions(2, True)))
    assert len(edits) == 1
    assert edits[0].new_text == "const A = 1  // kept\nconst B = [1, 2]\n"
    canonical = await open_doc(client, tmp_path / "canonical.mdl", edits[0].new_text)
    assert not await client.text_document_formatting_async(types.DocumentFormattingParams(
        text_document=types.TextDocumentIdentifier(uri=canonical), options=types.FormattingOptions(2, True)))


async def hover_text(client, uri, line, col) -> str | None:
    h = await client.text_document_hover_async(types.HoverParams(
        text_document=types.TextDocumentIdentifier(uri=uri), position=pos(line, col)))
    return None if h is None else h.contents.value


async def test_hover(client: LanguageClient):
    uri = await open_doc(client, PROGRAMS / "planar.mdl")
    text = (PROGRAMS / "planar.mdl").read_text()
    assert "constant = 0.75" in await hover_text(client, uri, *at(text, "* delta^j", offset=2))
    state = await hover_text(client, uri, *at(text, "* x", offset=2))  # x in k1
    assert "state x = [1, 1]" in state and "shape (2,), x0 = [1, 1]" in state
    family = await hover_text(client, uri, *at(text, "xi1[1..5]"))
    assert "interrupt xi1[j in 1..5]" in family and "a family: j in 1..5" in family
    horizon = await hover_text(client, uri, *at(text, "horizon"))
    assert "at most N modes" in horizon and "default `5`" in horizon
    assert "norm(v)" in await hover_text(client, uri, *at(text, "norm"))
    assert "family index `j` in 1..5" in await hover_text(client, uri, *at(text, "* delta^j", offset=8))
    assert "paid where the program stops" in await hover_text(client, uri, *at(text, "terminal"))


async def test_definition_and_references_across_includes(client: LanguageClient, tmp_path):
    best = tmp_path / "best.mdl"
    text = f'include "{PROGRAMS / "planar.mdl"}"\n\nprogram best = (k2, xi2[3]) (k1, xi1[3])\n'
    uri = await open_doc(client, best, text)
    found = await client.text_document_definition_async(types.DefinitionParams(
        text_document=types.TextDocumentIdentifier(uri=uri), position=pos(3, 18)))  # k2
    planar = (PROGRAMS / "planar.mdl").read_text()
    assert [(f.uri, start(f.range)) for f in found] == [((PROGRAMS / "planar.mdl").as_uri(), at(planar, "k2"))]
    refs = await client.text_document_references_async(types.ReferenceParams(
        text_document=types.TextDocumentIdentifier(uri=uri), position=pos(3, 18),
        context=types.ReferenceContext(include_declaration=True)))
    places = sorted((Path(r.uri).name, start(r.range)) for r in refs)
    assert places == [("best.mdl", (3, 17)), ("planar.mdl", at(planar, "k2")), ("planar.mdl", at(planar, "k2", 1))]


async def test_references_from_an_included_file_reach_the_open_files_that_include_it(client, tmp_path):
    planar_text = (PROGRAMS / "planar.mdl").read_text()
    best = await open_doc(client, tmp_path / "best2.mdl",
                          f'include "{PROGRAMS / "planar.mdl"}"\n\nprogram best = (k2, xi2[3])\n')
    planar = await open_doc(client, PROGRAMS / "planar.mdl")
    refs = await client.text_document_references_async(types.ReferenceParams(
        text_document=types.TextDocumentIdentifier(uri=planar), position=pos(*at(planar_text, "k2")),
        context=types.ReferenceContext(include_declaration=False)))
    places = {(r.uri, start(r.range)) for r in refs}
    assert {(planar, at(planar_text, "k2", 1)), (best, (3, 17))} <= places
    # the others are in the files other tests opened that include planar.mdl too
    assert all(u == planar or u.endswith(("/best.mdl", "/best2.mdl")) for u, _ in places), places


async def test_an_include_links_to_its_file(client: LanguageClient, tmp_path):
    (tmp_path / "base.mdl").write_text("const A = 1\n")
    text = 'include "base.mdl"\n' + FIXED
    uri = await open_doc(client, tmp_path / "linking.mdl", text)
    links = await client.text_document_document_link_async(types.DocumentLinkParams(
        text_document=types.TextDocumentIdentifier(uri=uri)))
    assert [(start(k.range), k.target) for k in links] == [((1, 9), (tmp_path / "base.mdl").resolve().as_uri())]
    found = await client.text_document_definition_async(types.DefinitionParams(
        text_document=types.TextDocumentIdentifier(uri=uri), position=pos(1, 12)))
    assert [f.uri for f in found] == [(tmp_path / "base.mdl").resolve().as_uri()]


async def labels(client, uri, line, col) -> set[str]:
    result = await client.text_document_completion_async(types.CompletionParams(
        text_document=types.TextDocumentIdentifier(uri=uri), position=pos(line, col)))
    items = result.items if isinstance(result, types.CompletionList) else result
    return {i.label for i in items}


async def test_completion_by_kind(client: LanguageClient, tmp_path):
    text = FIXED + "modes (k1, \nlearn {\n  hor\n}\nmodes (\nsimulate { rtol: 1e-9 \n"
    uri = await open_doc(client, tmp_path / "complete.mdl", text)
    assert await labels(client, uri, *at(text, "(k1, ", offset=5)) == {"xi", "near"}  # after the comma
    assert await labels(client, uri, *at(text, "modes (\n", offset=7)) == {"k1", "k2"}  # after "("
    assert "horizon" in await labels(client, uri, *at(text, "hor", offset=3))
    assert "atol" in await labels(client, uri, *at(text, "1e-9 ", offset=5))
    assert {"norm", "x", "t"} <= await labels(client, uri, *at(text, "< 0.1", offset=2))  # in a condition
    in_law = await labels(client, uri, *at(text, "= -x", offset=3))  # a law: the state, no clock, no input
    assert {"x", "sin"} <= in_law and not {"t", "u"} & in_law


async def test_document_symbols(client: LanguageClient):
    uri = await open_doc(client, PROGRAMS / "planar.mdl")
    symbols = await client.text_document_document_symbol_async(types.DocumentSymbolParams(
        text_document=types.TextDocumentIdentifier(uri=uri)))
    names = [s.name for s in symbols]
    assert names == ["planar", "M", "delta", "system continuous", "k1", "k2", "xi1", "xi2", "modes", "cost", "learn"]
    system = symbols[3]
    assert [c.name for c in system.children] == ["x", "u", "flow x"]


@pytest.mark.slow
async def test_run_lens_on_the_planar_program(client: LanguageClient, tmp_path):
    text = (f'include "{PROGRAMS / "planar.mdl"}"\n\n'
            "program best = (k2, xi2[3]) (k1, xi1[3]) (k2, xi2[1]) (k1, xi1[4]) (k2, xi2[5])\n")
    uri = await open_doc(client, tmp_path / "best.mdl", text)
    lenses = await client.text_document_code_lens_async(types.CodeLensParams(
        text_document=types.TextDocumentIdentifier(uri=uri)))
    assert [(start(x.range), x.command.title) for x in lenses] == [((3, 1), "▶ run best")]
    command = lenses[0].command
    result = await client.workspace_execute_command_async(types.ExecuteCommandParams(
        command=command.command, arguments=command.arguments))
    assert result["status"] == "ok" and abs(result["cost"] - 0.494989596366) < 1e-9
    assert result["final_state"] == pytest.approx([0.487139, -0.0878067], abs=1e-6)
    again = await client.text_document_code_lens_async(types.CodeLensParams(
        text_document=types.TextDocumentIdentifier(uri=uri)))
    assert again[0].command.title.startswith("ok: cost 0.4949896, final state [0.487139, -0.0878067]")
    for _ in range(100):  # the client was asked to show the new title (a request of its own)
        if client.refreshes:
            break
        await asyncio.sleep(0.02)
    assert client.refreshes


async def test_learn_lens_on_planar(client: LanguageClient):
    planar = await open_doc(client, PROGRAMS / "planar.mdl")  # no program: a learn lens on `modes`
    text = (PROGRAMS / "planar.mdl").read_text()
    ident = types.TextDocumentIdentifier(uri=planar)
    (lens,) = await client.text_document_code_lens_async(types.CodeLensParams(text_document=ident))
    assert (start(lens.range), lens.command.title) == (at(text, "modes (k1"), "▶ learn")
    result = await client.workspace_execute_command_async(types.ExecuteCommandParams(
        command=lens.command.command, arguments=lens.command.arguments))
    assert result["status"] == "ok" and result["optimal"] and abs(result["cost"] - 0.494989596366) < 1e-9
    assert result["program"] == "(k2, xi2[3]) (k1, xi1[3]) (k2, xi2[1]) (k1, xi1[4]) (k2, xi2[5])"
    (again,) = await client.text_document_code_lens_async(types.CodeLensParams(text_document=ident))
    assert again.command.title.startswith("learned (ok, optimal): cost 0.4949896, (k2, xi2[3]) (k1, xi1[3])")


HOSTILE = [
    "", "\x00\x01", "system {", "(((((((((((" * 50, "law" * 1000, "modes (", "program p = repeat 3 {",
    "const A = " + "[" * 300 + "1" + "]" * 300, '"unterminated', "\ufeffconst A = 1", "const é = 1",
    "system continuous { state x = [1, 1] input u[2] flow x' = u } law k: u = x interrupt i: x[1] < 🙂",
    "learn { horizon: 3 } learn { horizon: 4 }", "include \"/etc/passwd\"", "include \"missing.mdl\"",
]


async def test_never_crashes_on_hostile_text_and_the_fuzz_corpus(client: LanguageClient, tmp_path):
    texts = HOSTILE + [p.read_bytes().decode("utf-8", "replace") for p in sorted(FUZZ.glob("*.mdl"))]
    for k, text in enumerate(texts):
        uri = await open_doc(client, tmp_path / f"hostile{k}.mdl", text)
        ident = types.TextDocumentIdentifier(uri=uri)
        lines = text.split("\n")
        last = types.Position(line=len(lines) - 1, character=len(lines[-1]))
        for p in (types.Position(line=0, character=0), last):
            await client.text_document_hover_async(types.HoverParams(text_document=ident, position=p))
            await client.text_document_completion_async(types.CompletionParams(text_document=ident, position=p))
            await client.text_document_definition_async(types.DefinitionParams(text_document=ident, position=p))
        await client.text_document_document_symbol_async(types.DocumentSymbolParams(text_document=ident))
        await client.text_document_code_action_async(types.CodeActionParams(
            text_document=ident, range=types.Range(types.Position(0, 0), last),
            context=types.CodeActionContext(diagnostics=list(client.diagnostics.get(uri, ())))))
        await client.text_document_document_link_async(types.DocumentLinkParams(text_document=ident))
        await client.text_document_code_lens_async(types.CodeLensParams(text_document=ident))
        await client.text_document_formatting_async(types.DocumentFormattingParams(
            text_document=ident, options=types.FormattingOptions(2, True)))
    assert client.error is None
    assert not [m for m in client.messages if m.type == types.MessageType.Error]

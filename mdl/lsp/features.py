"""What the server answers, as the protocol's types, from one analysis of a document.

Nothing here imports pygls: the server (server.py) only routes requests to these
functions, and they can be tested on text alone.  An analysis is ``mdl.diagnose`` (the
errors and warnings ``mdl check`` prints) and the index of names of what parsed.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

from lsprotocol import types

from .. import MdlError, Problem, check, diagnose, format as format_module, parse
from ..base.errors import Span
from ..base.stopping import Budget
from ..base.numbers import plain, short, vec
from ..lang import ast
from ..lang.recover import STATEMENT_KEYWORDS, statement_starts
from ..model.checker import COST_KEYS
from ..model.diagnose import Diagnosis
from .convert import diagnostic, to_column, to_range, uri_of
from .hover import CLOCK_DOCS, FUNCTION_DOCS, builtin_doc, describe, schema_keys, setting_doc
from .symbols import DECLARATIONS, Index, build

RUN_COMMAND = "mdl.run"
LEARN_COMMAND = "mdl.learn"
RUN_SECONDS = 10.0  # wall-clock cap of a run started from the editor
LEARN_SECONDS = 30.0  # of learning (the best program so far is kept)
# The checker's rounds at each change: the editor waits for the answer (a 66 kB file of a
# hundred errors took 11 s); past this, the errors found so far (mdl check finds them all).
DIAGNOSE_SECONDS = 1.5


@dataclass(frozen=True)
class Analysis:
    """One version of a document: what ``mdl check`` says of it and its names."""

    file: str
    text: str
    diagnosis: Diagnosis
    index: Index
    sources: dict[str, str]

    @property
    def lines(self) -> list[str]:
        return self.text.split("\n")

    def occurrence(self, pos: types.Position):
        line, col = to_column(self.lines, pos)
        return self.index.at(self.file, line, col)


def analyse(text: str, file: str) -> Analysis:
    """Diagnose ``text`` (the document ``file``) and index its names and its includes'."""
    text = text.replace("\r\n", "\n")
    found = diagnose(text, file=file, seconds=DIAGNOSE_SECONDS)
    loaded = found.loaded
    sources = dict(loaded.sources) if loaded is not None else {}
    sources[file] = text
    index = build(loaded.items if loaded is not None else (), sources)
    return Analysis(file, text, found, index, sources)


def diagnostics(a: Analysis) -> list[types.Diagnostic]:
    return [diagnostic(d, a.sources) for d in a.diagnosis.diagnostics]


def hover(a: Analysis, pos: types.Position) -> types.Hover | None:
    occ = a.occurrence(pos)
    if occ is None:
        return None
    text = describe(occ, a.index, a.diagnosis.model)
    if text is None:
        return None
    return types.Hover(contents=types.MarkupContent(kind=types.MarkupKind.Markdown, value=text),
                       range=to_range(occ.span, a.text))


def _location(a: Analysis, span) -> types.Location:
    return types.Location(uri=uri_of(span.file), range=to_range(span, a.sources.get(span.file)))


def definition(a: Analysis, pos: types.Position) -> list[types.Location]:
    """Where the name under the cursor is declared; on an include, the included file."""
    occ = a.occurrence(pos)
    decl = a.index.declarations.get(occ.key) if occ is not None else None
    if decl is not None:
        return [_location(a, decl.span)]
    line, col = to_column(a.lines, pos)
    for link in _includes(a):
        if link[0].line == line and link[0].column <= col <= link[0].end_column:
            return [types.Location(uri=uri_of(str(link[1])), range=types.Range(types.Position(0, 0),
                                                                                types.Position(0, 0)))]
    return []


def references(a: Analysis, pos: types.Position, with_declaration: bool, others=()) -> list[types.Location]:
    """Every place the name under the cursor is written: in this file and its includes, and
    in the other open files that include this one (``others``: their analyses)."""
    occ = a.occurrence(pos)
    if occ is None or occ.role in ("setting", "cost"):
        return []
    found = {}
    for b in (a, *[o for o in others if a.file in o.sources]):
        for o in b.index.uses(occ.key):
            if with_declaration or o.role != "declaration":
                found.setdefault((o.span.file, o.span.line, o.span.column), _location(b, o.span))
    return list(found.values())


def _includes(a: Analysis) -> list[tuple]:
    """(span of the quoted path, the file) of each include of the document that exists."""
    loaded = a.diagnosis.loaded
    if loaded is None:
        return []
    out = []
    base = Path(a.file).parent
    for item in loaded.module.items:
        if isinstance(item, ast.Include) and item.span.line > 0:
            target = base / item.path
            text = a.lines[item.span.line - 1] if item.span.line <= len(a.lines) else ""
            start = text.find('"', item.span.column - 1)
            if start >= 0 and target.is_file():
                span = Span(a.file, item.span.line, start + 1, item.span.line, start + len(item.path) + 3)
                out.append((span, target.resolve()))
    return out


def document_links(a: Analysis) -> list[types.DocumentLink]:
    """Each include's path, a link to the file it names."""
    return [types.DocumentLink(range=to_range(span, a.text), target=uri_of(str(target)))
            for span, target in _includes(a)]


# ---- quick fixes -----------------------------------------------------------------------------
_SUGGESTION = re.compile(r"^undefined [a-z]+ '(\w+)'; did you mean (?:the clock )?'(\w+)'")


def _fix(d: types.Diagnostic) -> tuple[str, types.Range, str] | None:
    """(title, range, new text) of the one edit a diagnostic suggests, if it says one."""
    r = d.range
    m = _SUGGESTION.match(d.message)
    if m:
        old, new = m.groups()
        end = types.Position(line=r.start.line, character=r.start.character + len(old))
        return f"Change '{old}' to '{new}'", types.Range(r.start, end), new
    if d.message.startswith("'**' is not an operator"):
        return "Write the power as ^", r, "^"
    if d.message.startswith("unexpected '=': to compare, use `==`"):
        return "Compare with ==", r, "=="
    return None


def code_actions(a: Analysis, uri: str, wanted: list[types.Diagnostic]) -> list[types.CodeAction]:
    """Quick fixes for the diagnostics the client names that suggest their own fix."""
    out = []
    for d in wanted:
        fix = _fix(d) if d.source == "mdl" else None
        if fix is not None:
            title, r, text = fix
            edit = types.WorkspaceEdit(changes={uri: [types.TextEdit(range=r, new_text=text)]})
            out.append(types.CodeAction(title=title, kind=types.CodeActionKind.QuickFix, diagnostics=[d],
                                        is_preferred=True, edit=edit))
    return out


# ---- completion ------------------------------------------------------------------------------
_KINDS = {
    "law": types.CompletionItemKind.Function, "interrupt": types.CompletionItemKind.Event,
    "mode": types.CompletionItemKind.EnumMember, "program": types.CompletionItemKind.Module,
    "const": types.CompletionItemKind.Constant, "state": types.CompletionItemKind.Variable,
    "input": types.CompletionItemKind.Variable, "clock": types.CompletionItemKind.Variable,
    "grid": types.CompletionItemKind.Struct, "obstacle": types.CompletionItemKind.Struct,
}
# What an expression may name, by the statement it is in (the checker's scopes).
_SCOPES = {
    "law": ("const", "state"), "interrupt": ("const", "state", "input", "clock"), "system": ("const", "state", "input"),
    "cost": ("const", "state", "input"),
}


def _declared(a: Analysis, *kinds: str) -> list[types.CompletionItem]:
    out = []
    for key, occ in a.index.declarations.items():
        kind = DECLARATIONS.get(type(occ.node))
        if isinstance(key, str) and kind in kinds:
            out.append(types.CompletionItem(label=key, kind=_KINDS[kind], detail=kind))
    return out


def _words(words, kind, detail=None) -> list[types.CompletionItem]:
    return [types.CompletionItem(label=w, kind=kind, detail=detail(w) if detail else None) for w in words]


def completion_context(text: str) -> str:
    """What the grammar expects at the end of ``text`` (the document up to the cursor):
    law, interrupt, mode, learn, simulate, cost, system, statement, or "expression" and the
    statement's keyword (which says what an expression there may use)."""
    starts = statement_starts(text)
    stmt = text[starts[-1]:] if starts else text
    word = re.match(r"[A-Za-z_]\w*", stmt)
    keyword = word.group() if word else ""
    open_block = stmt.count("{") > stmt.count("}")
    line = text.rsplit("\n", 1)[-1]
    if keyword in ("learn", "simulate", "cost") and open_block:
        last = re.split(r"[\n,{]", stmt[stmt.rfind("{") + 1:])[-1]
        # A key where an item starts: nothing typed but a word, or a word after a value.
        if ":" not in last or re.search(r":\s*[^\s:]+\s+[A-Za-z_]*$", last):
            return keyword
        return "expression" if keyword != "cost" else "expression cost"
    if keyword in ("modes", "mode", "program"):
        paren = stmt.rfind("(")
        if paren > stmt.rfind(")"):
            return "interrupt" if "," in stmt[paren:] else "law"
        brace = stmt.rfind("{")
        if keyword == "modes" and brace > stmt.rfind("}"):
            return "interrupt" if stmt[:brace].rstrip().endswith("*") else "law"
        if keyword == "program" and "=" in stmt:
            return "mode"
    if re.fullmatch(r"\s*[A-Za-z_]*", line):
        before = text[:len(text) - len(line)].rstrip()
        if keyword == "system" and open_block:
            return "system" if before.endswith(("{", "}")) or not before.endswith(_CONTINUES) else "expression system"
        if not before or not before.endswith(_CONTINUES):
            return "statement"
    return f"expression {keyword}".rstrip()


_CONTINUES = tuple("=,:(+-*/^<>[{") + ("and", "or", "not", "then", "else", "if")
_SYSTEM_WORDS = ("state", "input", "flow", "next", "clock")


def completion(a: Analysis, pos: types.Position) -> types.CompletionList:
    line, col = to_column(a.lines, pos)
    before = "\n".join(a.lines[:line - 1] + [a.lines[line - 1][:col - 1] if line <= len(a.lines) else ""])
    context = completion_context(before)
    if context in ("law", "interrupt"):
        items = _declared(a, context)
    elif context == "mode":
        items = _declared(a, "mode") + [types.CompletionItem(label="repeat", kind=types.CompletionItemKind.Keyword)]
    elif context in ("learn", "simulate"):
        items = _words(schema_keys(context), types.CompletionItemKind.Property, setting_doc)
    elif context == "cost":
        items = _words(COST_KEYS, types.CompletionItemKind.Property, lambda w: f"cost: {w}")
    elif context == "statement":
        items = _words(sorted(STATEMENT_KEYWORDS), types.CompletionItemKind.Keyword)
    elif context == "system":
        items = _words(_SYSTEM_WORDS, types.CompletionItemKind.Keyword)
    else:
        where = context.removeprefix("expression").strip()
        kinds = _SCOPES.get(where, ("const",))
        items = (_declared(a, *kinds, "grid", "obstacle")
                 + _words(sorted(FUNCTION_DOCS), types.CompletionItemKind.Function, lambda w: FUNCTION_DOCS[w][0])
                 + (_words(sorted(CLOCK_DOCS), types.CompletionItemKind.Variable, builtin_doc) if "clock" in kinds
                    else []))
    return types.CompletionList(is_incomplete=False, items=items)


# ---- outline, formatting, the run lens -------------------------------------------------------
_SYMBOL_KINDS = {
    ast.System: types.SymbolKind.Class, ast.Law: types.SymbolKind.Function, ast.Interrupt: types.SymbolKind.Event,
    ast.ModeDecl: types.SymbolKind.EnumMember, ast.ModesDecl: types.SymbolKind.Enum,
    ast.Program: types.SymbolKind.Module, ast.Cost: types.SymbolKind.Object, ast.Settings: types.SymbolKind.Namespace,
    ast.Const: types.SymbolKind.Constant, ast.Grid: types.SymbolKind.Struct, ast.Obstacle: types.SymbolKind.Struct,
    ast.StateDecl: types.SymbolKind.Variable, ast.InputDecl: types.SymbolKind.Variable,
    ast.ClockDecl: types.SymbolKind.Variable, ast.Flow: types.SymbolKind.Property,
    ast.Problem: types.SymbolKind.File, ast.Include: types.SymbolKind.File,
}


# How the outline names a statement that has no name of its own (others: their name).
_UNNAMED = {
    ast.System: lambda n: f"system {n.kind}", ast.ModesDecl: lambda n: "modes", ast.Cost: lambda n: "cost",
    ast.Settings: lambda n: n.kind, ast.Include: lambda n: f'include "{n.path}"',
    ast.Flow: lambda n: f"{'next' if n.discrete else 'flow'} {n.name}",
}


def _symbol_name(node) -> str:
    name = _UNNAMED.get(type(node))
    return name(node) if name is not None else getattr(node, "name", type(node).__name__.lower())


def document_symbols(a: Analysis) -> list[types.DocumentSymbol]:
    loaded = a.diagnosis.loaded
    if loaded is None:
        return []
    out = []
    for item in loaded.module.items:
        kind = _SYMBOL_KINDS.get(type(item))
        if kind is None or item.span.line <= 0:
            continue
        children = [types.DocumentSymbol(name=_symbol_name(c), kind=_SYMBOL_KINDS[type(c)],
                                         range=to_range(c.span, a.text), selection_range=to_range(c.span, a.text))
                    for c in getattr(item, "items", ()) if type(c) in _SYMBOL_KINDS and isinstance(item, ast.System)]
        out.append(types.DocumentSymbol(
            name=_symbol_name(item), kind=kind, range=to_range(item.span, a.text),
            selection_range=to_range(item.span, a.text), detail=type(item).__name__.lower(),
            children=children or None))
    return out


def formatting(text: str, file: str) -> list[types.TextEdit]:
    """``mdl fmt``: one edit replacing the whole text, none when it is canonical or does
    not parse (an editor then keeps what the user typed)."""
    try:
        new = format_module(parse(text, file))
    except MdlError:
        return []
    if new == text:
        return []
    lines = text.split("\n")
    end = types.Position(line=len(lines), character=0)
    return [types.TextEdit(range=types.Range(types.Position(line=0, character=0), end), new_text=new)]


def lenses(a: Analysis, uri: str, results: dict) -> list[types.CodeLens]:
    """A "run" lens on each program of the file, after a run its status, cost and final
    state; a "learn" lens on the first ``modes`` (or ``mode``), after it the learned program."""
    loaded = a.diagnosis.loaded
    if loaded is None:
        return []
    out = []
    first_modes = next((i for i in loaded.module.items if isinstance(i, (ast.ModesDecl, ast.ModeDecl))), None)
    for item in loaded.module.items:
        if isinstance(item, ast.Program):
            done = results.get((uri, item.name, a.text))
            title = f"▶ run {item.name}" if done is None else f"{lens_title(done)}  (▶ run again)"
            command, arguments, word = RUN_COMMAND, [uri, item.name], "program"
        elif item is first_modes:
            done = results.get((uri, LEARN_COMMAND, a.text))
            title = "▶ learn" if done is None else f"{learn_title(done)}  (▶ learn again)"
            command, arguments, word = LEARN_COMMAND, [uri], "modes" if isinstance(item, ast.ModesDecl) else "mode"
        else:
            continue
        span = item.span
        r = to_range(Span(span.file, span.line, span.column, span.line, span.column + len(word)), a.text)
        out.append(types.CodeLens(range=r, command=types.Command(title=title, command=command, arguments=arguments)))
    return out


def _finite(v):
    """A record's number back for display: JSON has no infinity or NaN (None there)."""
    return math.nan if v is None else v


def lens_title(result: dict) -> str:
    if result["status"] == "error":
        return f"error: {result['message']}"
    state = vec([_finite(v) for v in result["final_state"]])
    return f"{result['status']}: cost {short(_finite(result['cost']), 8)}, final state {state}"


def learn_title(result: dict) -> str:
    if result["status"] == "error":
        return f"error: {result['message']}"
    program = result["program"] or "the empty program"
    if len(program) > 70:
        program = program[:67] + "..."
    exact = "optimal" if result["optimal"] else "not the exact optimum"
    return f"learned ({result['status']}, {exact}): cost {short(_finite(result['cost']), 8)}, {program}"


def learn_problem(text: str, file: str, seconds: float = LEARN_SECONDS) -> dict:
    """Learn a document's optimal program through the public API (``Problem.learn``, its
    settings the file's) within ``seconds``; the record the lens and the command show."""
    try:
        result = Problem(check(text, file=file)).learn(budget=Budget(seconds, label="the lens's limit"))
    except MdlError as err:
        return {"status": "error", "message": err.message}
    return plain({"status": result.status, "message": result.message, "cost": result.cost,  # JSON: no inf
                  "optimal": bool(result.optimal), "program": " ".join(m.name or m.key for m in result.program)})


def run_program(text: str, file: str, name: str, seconds: float = RUN_SECONDS) -> dict:
    """Run one program of a document through the public API (``mdl.load``, ``Problem.run``),
    within ``seconds`` of wall-clock time; the record the lens and the command show."""
    try:
        problem = Problem(check(text, file=file))  # text, never taken for a path
        trace = problem.run(name, budget=Budget(seconds, label="the lens's limit"))
    except MdlError as err:
        return {"program": name, "status": "error", "message": err.message}
    return plain({"program": name, "status": trace.status, "message": trace.message, "cost": trace.cost,
                  "final_state": trace.final_state})  # JSON: no inf or NaN (a run in chi-infinity)


__all__ = [
    "Analysis", "LEARN_COMMAND", "RUN_COMMAND", "analyse", "code_actions", "completion", "definition", "diagnostics",
    "document_links", "document_symbols", "formatting", "hover", "learn_problem", "learn_title", "lens_title", "lenses",
    "references", "run_program",
]

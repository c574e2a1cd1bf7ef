"""Files to one list of statements: ``include`` resolution with cycle and depth limits.

An MDL file can only name other MDL files through ``include``; they are resolved relative
to the including file and nothing else on disk is ever opened.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..base.errors import CheckError, MdlError
from ..base.limits import limit, limit_hint
from . import ast
from .parser import parse, parse_file


@dataclass(frozen=True)
class Loaded:
    module: ast.Module  # the main file
    items: tuple[ast.Item, ...]  # every statement, included files' in place of their include
    sources: dict[str, str]
    # Per item, the include statement of the main file it came through (None: the main file's
    # own); filled by load_each, where an editor shows an included file's errors.
    origins: tuple[ast.Include | None, ...] = ()


def load(
    text: str | bytes | None = None,
    file: str = "<string>",
    path: str | Path | None = None,
    extra: tuple[str, str] | None = None,
) -> Loaded:
    """Parse a file and everything it includes.

    Give either ``text`` (with ``file`` as its name; includes resolve against the current
    directory, or against ``file``'s directory when it is a real path) or ``path``.
    ``extra`` is (text, name) of statements appended after everything else.
    """
    sources: dict[str, str] = {}
    if path is not None:
        module = parse_file(path)
        file = str(path)
    else:
        module = parse(text if text is not None else "", file)
    sources[file] = module.source
    base = Path(file).resolve().parent if path is not None or Path(file).is_file() else Path.cwd()
    stack = [Path(file).resolve()] if path is not None or Path(file).is_file() else []
    items = _expand(module, base, stack, sources, {}, [0])
    if extra is not None:  # (text, name): more statements, e.g. a program given on the command line
        more = parse(extra[0], extra[1])
        sources[extra[1]] = more.source
        items.extend(more.items)
    return Loaded(module, tuple(items), sources)


def load_each(module: ast.Module, real_file: bool) -> tuple[Loaded, list[tuple[ast.Include, MdlError]]]:
    """The statements of a parsed main file with its includes expanded one by one: an
    include that fails (missing, a cycle, an error in the file) is left out and returned
    with its error, the others kept.  ``real_file``: ``module.file`` names a file on disk,
    whose folder the includes are relative to (else the current directory)."""
    file = module.file
    sources = {file: module.source}
    base = Path(file).resolve().parent if real_file else Path.cwd()
    stack = [Path(file).resolve()] if real_file else []
    parsed: dict = {}
    count = [0]
    items: list[ast.Item] = []
    origins: list[ast.Include | None] = []
    failed: list[tuple[ast.Include, MdlError]] = []
    for item in module.items:
        one = ast.Module((item,), (), module.source, span=module.span)
        try:
            got = _expand(one, base, stack, sources, parsed, count)
        except MdlError as err:
            if not isinstance(item, ast.Include):
                raise
            failed.append((item, err))
            continue
        items.extend(got)
        origins.extend([item if isinstance(item, ast.Include) else None] * len(got))
    return Loaded(module, tuple(items), sources, tuple(origins)), failed


def _expand(module: ast.Module, base: Path, stack: list[Path], sources: dict[str, str], parsed: dict,
            count: list[int]) -> list[ast.Item]:
    """The statements of ``module`` with each include replaced by the included file's.

    ``parsed`` holds the files read so far (each is read and parsed once however often it
    is included); ``count`` the statements produced so far, bounded by the
    ``statements`` limit: expansion can grow exponentially even without a cycle.
    """
    out: list[ast.Item] = []
    for item in module.items:
        count[0] += 1  # an include is work too: a file of includes only can grow without end
        if count[0] > limit("statements"):
            raise CheckError(f"more than {limit('statements')} statements once every include is expanded; "
                             f"{limit_hint('statements')}", item.span, module.source)
        if not isinstance(item, ast.Include):
            out.append(item)
            continue
        key = (base, item.path)
        target = parsed.get(key)
        if target is None:
            target = parsed[key] = _resolve(item, base, module)
        if target in stack:
            chain = " -> ".join(p.name for p in stack[stack.index(target):] + [target])
            raise CheckError(f"include cycle: {chain}", item.span, module.source)
        if len(stack) >= limit("include_depth"):
            raise CheckError(f"includes nested deeper than {limit('include_depth')} files; "
                             f"{limit_hint('include_depth')}", item.span, module.source)
        child = parsed.get(target)
        if child is None:
            try:
                child = parsed[target] = parse_file(target)
            except MdlError as err:
                if err.span is not None and err.span.line == 0:
                    raise CheckError(f"cannot include '{item.path}': {err.message}", item.span, module.source) from None
                raise
        sources[str(target)] = child.source
        out.extend(_expand(child, target.parent, stack + [target], sources, parsed, count))
    return out


def _resolve(item: ast.Include, base: Path, module: ast.Module) -> Path:
    return resolve_include(item.path, base, item.span, module.source)


def resolve_include(name: str, base: Path, span=None, source: str | None = None) -> Path:
    """The file an include of ``name`` in folder ``base`` reads, checked: an existing regular
    file whose real name (links followed) ends in .mdl, so that no file of another kind is
    ever read (the language server shows files by this rule too); else ``CheckError``."""
    if not name.endswith(".mdl"):
        raise CheckError(f"can only include .mdl files, not '{name}'", span, source)
    try:
        target = (base / name).resolve()
        exists = target.exists()
        regular = target.is_file()
    except (OSError, ValueError, RuntimeError) as err:  # RuntimeError: a symlink loop (Python < 3.13)
        raise CheckError(f"cannot include '{name[:80]}': {getattr(err, 'strerror', None) or err}",
                         span, source) from None
    if not exists:
        raise CheckError(f"included file '{name}' not found (looked for {target})", span, source)
    if not regular:
        raise CheckError(f"cannot include '{name}': not a regular file", span, source)
    if target.suffix != ".mdl":
        # A link named x.mdl to another kind of file: refused by what it is, not its name.
        raise CheckError(f"can only include .mdl files: '{name}' is a link to '{target.name}'", span, source)
    return target

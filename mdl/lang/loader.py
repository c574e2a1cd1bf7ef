"""Files to one list of statements: ``include`` resolution with cycle and depth limits.

An MDL file can only name other MDL files through ``include``; they are resolved relative
to the including file and nothing else on disk is ever opened.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from . import ast
from ..base.errors import CheckError, MdlError
from ..base.limits import limit, limit_hint
from .parser import parse, parse_file



@dataclass(frozen=True)
class Loaded:
    module: ast.Module  # the main file
    items: tuple[ast.Item, ...]  # every statement, included files' in place of their include
    sources: dict[str, str]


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
    items = _expand(module, base, stack, sources)
    if extra is not None:  # (text, name): more statements, e.g. a program given on the command line
        more = parse(extra[0], extra[1])
        sources[extra[1]] = more.source
        items.extend(more.items)
    return Loaded(module, tuple(items), sources)


def _expand(module: ast.Module, base: Path, stack: list[Path], sources: dict[str, str]) -> list[ast.Item]:
    out: list[ast.Item] = []
    for item in module.items:
        if not isinstance(item, ast.Include):
            out.append(item)
            continue
        if not item.path.endswith(".mdl"):
            # Only MDL files can be included, so no file of any other kind is ever read.
            raise CheckError(f"can only include .mdl files, not '{item.path}'", item.span, module.source)
        try:
            target = (base / item.path).resolve()
            exists = target.is_file()
        except (OSError, ValueError) as err:
            raise CheckError(f"cannot include '{item.path[:80]}': {getattr(err, 'strerror', None) or err}",
                             item.span, module.source) from None
        if target in stack:
            chain = " -> ".join(p.name for p in stack[stack.index(target):] + [target])
            raise CheckError(f"include cycle: {chain}", item.span, module.source)
        if len(stack) >= limit("include_depth"):
            raise CheckError(f"includes nested deeper than {limit('include_depth')} files; {limit_hint('include_depth')}",
                             item.span, module.source)
        if not exists:
            raise CheckError(f"included file '{item.path}' not found (looked for {target})", item.span, module.source)
        try:
            child = parse_file(target)
        except MdlError as err:
            if err.span is not None and err.span.line == 0:
                raise CheckError(f"cannot include '{item.path}': {err.message}", item.span, module.source) from None
            raise
        sources[str(target)] = child.source
        out.extend(_expand(child, target.parent, stack + [target], sources))
    return out

"""An MDL file can only describe a problem: it reads no file but its includes, writes none,
runs no code and reaches no network.

Shown with a Python audit hook (PEP 578), which sees every ``open``, socket, subprocess,
``exec``/``compile`` and file-system change the interpreter makes, whatever the module
doing it.  Every shipped program, every language case and a set of hostile files go
through checking, compiling (the numpy closures, and the tapes to machine code by LLVM)
and running on the compiled core while the hook records; the only files opened must be
the MDL file and its includes, and nothing else may happen at all.  LLVM is reached
through ctypes (llvmlite): those calls are allowed only inside the compilation of tapes,
which hold no text of the file, only numbers.  Lazy imports are done by a warm-up first,
and module files opened by an import are told apart by the import event.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

import mdl
import mdl.sim.run_mode
from mdl.base.errors import MdlError
from mdl.model.ir import SimSettings
from mdl.sim.compile import native
from mdl.sim.compile.compiled_system import CompiledSystem
from mdl.sim.run_program import simulate

REPO = Path(__file__).resolve().parents[1]
# mdl's own read-only resources: the grammar.
OWN = {(REPO / "grammars" / "mdl.lark").resolve()}
PROGRAMS = sorted((REPO / "programs").glob("*.mdl"))
CASES = sorted((REPO / "tests" / "cases").rglob("*.mdl"))

# Events that are never allowed while an MDL file is handled.
FORBIDDEN_PREFIXES = (
    "socket.", "subprocess.", "os.system", "os.exec", "os.spawn", "os.posix_spawn", "os.fork",
    "os.remove", "os.unlink", "os.rename", "os.rmdir", "os.mkdir", "os.chmod", "os.chown",
    "os.truncate", "os.symlink", "os.link", "shutil.", "urllib.", "http.", "ftplib.", "smtplib.",
    "ctypes.", "webbrowser.", "glob.", "os.listdir", "os.scandir", "os.walk", "pty.", "sqlite3.",
)


class Recorder:
    def __init__(self):
        self.active = False
        self.in_llvm = False  # inside native.compile_tapes: llvmlite's ctypes calls
        self.events: list[tuple[str, tuple]] = []

    def __call__(self, event: str, args: tuple) -> None:
        if self.active:
            if self.in_llvm and event.startswith("ctypes."):
                event = "llvm:" + event
            self.events.append((event, args))


RECORDER = Recorder()
sys.addaudithook(RECORDER)  # hooks cannot be removed; it records only while active
_compile_tapes = native.compile_tapes


def _marked_compile(*args, **kwargs):
    RECORDER.in_llvm = True
    try:
        return _compile_tapes(*args, **kwargs)
    finally:
        RECORDER.in_llvm = False


native.compile_tapes = _marked_compile  # for this process: these tests only observe it


def handle(path: Path | None, text: str | None = None) -> None:
    """Everything an MDL file can cause: check, compile (closures and machine code), run."""
    try:
        model = mdl.check(text, path=path) if path is not None else mdl.check(text, file="hostile.mdl")
    except MdlError:
        return
    system = CompiledSystem(model)
    system.compile_native()  # the tapes to machine code
    if not model.modes:
        return
    sim = SimSettings(**{**model.simulate.__dict__, "time_limit": 1.0})
    for program in list(model.programs.values())[:1] or [tuple(model.modes[:2])]:
        simulate(model, program, system=system, sim=sim)


def audited(fn, *args) -> list[tuple[str, tuple]]:
    RECORDER.events.clear()
    RECORDER.active = True
    try:
        fn(*args)
    finally:
        RECORDER.active = False
    return list(RECORDER.events)


def violations(events, allowed: set[Path]) -> list[str]:
    bad = []
    importing = False
    for event, args in events:
        if event == "import":
            importing = True  # the opens that follow load a module's code
            continue
        if event.startswith(FORBIDDEN_PREFIXES):
            bad.append(f"{event}{args!r}")
        elif event == "open":
            target, mode = args[0], args[1]
            if isinstance(target, int):
                continue  # an already-open descriptor (os.fdopen): nothing new is reached
            p = Path(target)
            if mode not in (None, "r", "rb") and not (isinstance(mode, str) and set(mode) <= set("rb")):
                bad.append(f"open({target!r}, {mode!r}) for writing")
            elif importing and p.suffix in (".py", ".pyc", ".so", ".pth"):
                continue
            elif p.resolve() not in allowed | OWN:
                bad.append(f"open({target!r})")
        elif event in ("exec", "compile"):
            code = args[0]
            name = getattr(code, "co_filename", "")
            if not (importing and name.endswith(".py")):
                bad.append(f"{event} of {name or type(code).__name__}")
    return bad


def includes_of(path: Path) -> set[Path]:
    """The file and every file it includes, by reading the include lines ourselves."""
    seen, todo = set(), [path.resolve()]
    while todo:
        p = todo.pop()
        try:
            if p in seen or not p.is_file():
                continue
        except OSError:  # a name too long to exist
            continue
        seen.add(p)
        for line in p.read_text(encoding="utf-8", errors="replace").splitlines():
            line = line.strip()
            if line.startswith("include ") and line.count('"') >= 2:
                try:
                    todo.append((p.parent / line.split('"')[1]).resolve())
                except (OSError, ValueError):
                    pass
    return seen


@pytest.fixture(scope="module", autouse=True)
def warm_up():
    # Lazy imports (scipy pieces, the core, ...) happen here, unaudited.
    for p in PROGRAMS:
        handle(p)
    yield


# The 10^4-mode case takes about 9 s here: in the full suite only.
FILES = [pytest.param(p, marks=pytest.mark.slow) if p.name == "ten_thousand_modes.mdl" else p for p in PROGRAMS + CASES]


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(REPO)))
def test_a_file_reads_only_itself_and_its_includes(path, monkeypatch):
    # Files are read before any step is taken; 5000 steps keep the stiff cases (200000
    # numpy steps: a minute) short.
    monkeypatch.setattr(mdl.sim.run_mode, "MAX_STEPS", 5000)
    events = audited(handle, path)
    assert violations(events, includes_of(path)) == []
    opened = {Path(a[0]).resolve() for e, a in events if e == "open" and not isinstance(a[0], int)}
    assert path.resolve() in opened  # the hook does see the reads


HOSTILE = [
    'include "/etc/passwd"\n',
    'include "/etc/hostname.mdl"\n',
    'include "../../../../../../etc/passwd"\n',
    'include "http://example.com/evil.mdl"\n',
    'include "//server/share/evil.mdl"\n',
    'include "~/.ssh/id_rsa"\n',
    'include "/dev/zero"\n',
    'include "/proc/self/environ"\n',
    'include "$HOME/x.mdl"\n',
    'include "`rm -rf ~`.mdl"\n',
    'problem p\nconst a = __import__("os")\n',
    "problem p\nconst a = open\n",
    'problem p\nconst a = exec("import os")\n',
    "problem p\nconst a = (lambda: 0)()\n",
    'problem p\nconst a = [1][0].__class__.__bases__\n',
    'problem p\nlaw k: u = __builtins__\n',
    'problem p\ngrid g = ["#.", "{{7*7}}"]\n',
    'problem p\nlearn { method: "os.system(\'id\')" }\n',
    'problem p\nsimulate { backend: "__import__(\'os\')" }\n',
]


@pytest.mark.parametrize("text", HOSTILE)
def test_hostile_text_reaches_nothing(text, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    events = audited(handle, None, text)
    assert violations(events, set()) == []


def test_a_hostile_include_is_refused_with_a_diagnostic(tmp_path):
    f = tmp_path / "main.mdl"
    for target, message in [
        ("/etc/passwd", "can only include .mdl files"),
        ("/dev/zero", "can only include .mdl files"),
        ("http://example.com/evil.mdl", "not found"),
    ]:
        f.write_text(f'include "{target}"\n')
        with pytest.raises(MdlError, match=message):
            mdl.check(path=f)


def test_includes_resolve_against_the_including_file_not_the_working_directory(tmp_path, monkeypatch):
    (tmp_path / "lib").mkdir()
    (tmp_path / "proj" / "sub").mkdir(parents=True)
    (tmp_path / "lib" / "base.mdl").write_text((REPO / "programs" / "planar.mdl").read_text())
    (tmp_path / "proj" / "sub" / "mid.mdl").write_text('include "../../lib/base.mdl"\n')
    top = tmp_path / "proj" / "top.mdl"
    top.write_text('include "sub/mid.mdl"\nprogram p = (k1, xi1[1])\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "sub").mkdir()
    (elsewhere / "sub" / "mid.mdl").write_text("this is not the file to read\n")
    monkeypatch.chdir(elsewhere)
    events = audited(handle, top)
    assert violations(events, includes_of(top)) == []
    assert includes_of(top) == {top.resolve(), (tmp_path / "proj" / "sub" / "mid.mdl").resolve(),
                                (tmp_path / "lib" / "base.mdl").resolve()}


def test_an_oversized_include_is_not_read_whole(tmp_path, monkeypatch):
    monkeypatch.setenv("MDL_MAX_SOURCE_BYTES", "1000")
    (tmp_path / "big.mdl").write_bytes(b"// " + b"x" * 100_000 + b"\n")
    (tmp_path / "main.mdl").write_text('include "big.mdl"\n')
    with pytest.raises(MdlError, match="larger than 1000 bytes"):
        mdl.check(path=tmp_path / "main.mdl")


def test_the_recorder_sees_what_it_must_refuse(tmp_path):
    """The hook is live: a write, a socket and an exec made on purpose are all caught."""
    import socket

    def misbehave():
        (tmp_path / "w.txt").write_text("x")
        socket.socket().close()
        exec("1")  # noqa: S102 - on purpose

    found = violations(audited(misbehave), set())
    assert any("for writing" in v for v in found)
    assert any(v.startswith("socket.") for v in found)
    assert any(v.startswith("exec") or v.startswith("compile") for v in found)

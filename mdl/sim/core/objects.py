"""The core's machine code as object files: compiled by numba once, loaded without it.

numba's own cache loads an entry point only through numba's compiler set up in full (its
typing and target registries, half a second of every command: docs/speed.md).  So the
core's entry points are C functions (entries.py), and so are learning's (learn/kernels.py),
and mdl keeps their object files itself, one per C function, in groups (``Group``: the
core's, ``batches.CORE``; learning's, ``learn/calls.LEARNING``).  Loading one is
llvmlite's JIT linking it into this process, with the two C libraries of numba's runtime
that the code calls (the NRT's allocator and numba's helpers) loaded as the extension
modules they are: a few milliseconds, and no ``import numba``.

An object file is used only if

* its folder may be trusted (base/caches.py: the rule every cache of mdl is held to);
* it is whole: its header names this format, and the digest of its code matches;
* it was compiled from these sources by these tools: the header holds the digest of every
  source file of its group (``Group.sources``: for the core, this folder and the modules of
  ``COMPILING``, which every entry point is compiled with), numba's and llvmlite's versions,
  Python's, and this CPU's name and features;
* every symbol it needs is found in this process.

Anything else is not an error: the entry point is compiled again (and the new file
replaces the old).  Where numba's internals or the object format are not what this is
written for (an object file that is not ELF), numba's machine code is used as it
compiled it, uncached.

The folder: ``$NUMBA_CACHE_DIR/mdl-core`` when that is set (mdl sets it from
MDL_CACHE_DIR), else this folder's ``__pycache__`` where it can be written, else
``mdl/mdl-core`` in the user's cache (base/caches.py, ``folders``).
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib
import importlib.machinery
import importlib.util
import logging
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import llvmlite
import llvmlite.binding as ll

from ...base import caches, numba_env

log = logging.getLogger("mdl")
MAGIC = b"mdl core object 1\n"
PACKAGE = Path(__file__).resolve().parent.parent.parent  # mdl/
# The modules every group's code is compiled with (in every group's sources).
COMPILING = ("base/compiled.py", "base/descriptors.py", "base/caches.py", "base/numba_env.py")
SUFFIX = ".mdlo"
_PROTOTYPE = ctypes.CFUNCTYPE(ctypes.c_int64, ctypes.c_void_p)  # int64 f(int64 *d); releases the GIL
_LOCK = threading.Lock()
_KEEP: list = []  # the engines (and numba's C functions) whose code is in use: never freed
_runtime_ready = False


class Entry:
    """A C function of the core (entries.C_FUNCTIONS).  For an entry point, ``entry(d)``
    calls it with the descriptor ``d``, a C-contiguous int64 array (arguments.pack), and
    returns its int64 result; a helper of the tapes is called by ``address``."""

    def __init__(self, name: str, address: int, source: str):
        self.name = name
        self.address = address  # (the helpers of geometry.py are called by address from tapes)
        self.source = source  # "cache", "compiled" or "numba" (numba's own copy, uncached)
        self._fn = _PROTOTYPE(address)

    def __call__(self, d) -> int:
        return self._fn(d.__array_interface__["data"][0])


def folders() -> list[Path]:
    """Where the object files may be, in the order they are looked for (see the module)."""
    return caches.folders("mdl-core", __file__)


def digest(group: Group) -> str:
    """What an object file of ``group`` must have been compiled from (the module's list)."""
    h = hashlib.sha256()
    for path in group.files():
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    numba_dir = caches.package_folder("numba")
    h.update((numba_dir / "_version.py").read_bytes() if numba_dir else b"no numba")
    h.update(llvmlite.__version__.encode() + b"\0" + sys.version.encode() + b"\0")
    h.update(ll.get_host_cpu_name().encode() + b"\0" + ll.get_host_cpu_features().flatten().encode())
    return h.hexdigest()


def _extension(package: Path, dotted: str):
    """numba's C extension module ``dotted`` (e.g. numba._helperlib), loaded from its file
    without importing numba (its initialisation imports numpy only)."""
    module = sys.modules.get(dotted)
    if module is not None:
        return module
    base = package.parent.joinpath(*dotted.split("."))
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = base.with_name(base.name + suffix)
        if path.is_file():
            loader = importlib.machinery.ExtensionFileLoader(dotted, str(path))
            spec = importlib.util.spec_from_file_location(dotted, str(path), loader=loader)
            module = importlib.util.module_from_spec(spec)
            loader.exec_module(module)
            return module
    raise ImportError(f"no {dotted} in {package}")


def _runtime() -> None:
    """The symbols numba's compiled code calls, as numba itself registers them with LLVM
    (numba.core.base._load_global_helpers, numba.core.runtime.nrt): numba's helpers as
    ``numba_*``, the NRT's functions as ``NRT_*``, with the NRT allocating through Python's."""
    global _runtime_ready
    if _runtime_ready:
        return
    numba_env.say_notices()
    numba_dir = caches.package_folder("numba")
    if numba_dir is None:
        raise ImportError("numba is not installed")
    nrt = _extension(numba_dir, "numba.core.runtime._nrt_python")
    for name in ("numba._helperlib", "numba._dynfunc"):
        for py_name, address in _extension(numba_dir, name).c_helpers.items():
            ll.add_symbol("numba_" + py_name, address)
    for py_name, address in nrt.c_helpers.items():
        ll.add_symbol(py_name if py_name.startswith("_") else "NRT_" + py_name, address)
    nrt.memsys_use_cpython_allocator()
    ll.initialize_native_target()
    ll.initialize_native_asmprinter()
    _runtime_ready = True


def undefined_symbols(obj: bytes) -> list[str] | None:
    """The names an ELF64 little-endian object file needs from elsewhere; None if it is
    not one (the only format this module loads)."""
    if obj[:4] != b"\x7fELF" or obj[4] != 2 or obj[5] != 1:
        return None
    shoff, = struct.unpack_from("<Q", obj, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", obj, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", obj, shoff + i * shentsize) for i in range(shnum)]
    names = []
    for _, kind, _, _, offset, size, link, _, _, entsize in sections:
        if kind != 2:  # SHT_SYMTAB
            continue
        strtab = sections[link]
        strings = obj[strtab[4]:strtab[4] + strtab[5]]
        for k in range(1, size // entsize):
            st_name, _, _, shndx = struct.unpack_from("<IBBH", obj, offset + k * entsize)
            if shndx == 0 and st_name:  # SHN_UNDEF
                names.append(strings[st_name:strings.index(b"\0", st_name)].decode())
    return names


def _link(obj: bytes, symbol: str, needs: list[str]) -> int | None:
    """Load the object file into a new JIT engine of this process: the address of
    ``symbol``, or None when a symbol it needs is not found here (LLVM would abort)."""
    _runtime()
    target = ll.Target.from_default_triple().create_target_machine()
    engine = ll.create_mcjit_compiler(ll.parse_assembly(""), target)  # also makes the process's symbols seen
    if any(not ll.address_of_symbol(name) for name in needs):
        return None
    engine.add_object_file(ll.ObjectFileRef.from_data(obj))
    engine.finalize_object()
    address = engine.get_function_address(symbol)
    if not address:
        return None
    _KEEP.append(engine)
    return address


def _encode(key: str, symbol: str, needs: list[str], obj: bytes) -> bytes:
    head = f"{key}\n{hashlib.sha256(obj).hexdigest()}\n{symbol}\n{' '.join(needs)}\n".encode()
    return MAGIC + head + obj


def _decode(data: bytes) -> tuple[str, str, list[str], bytes] | None:
    """(digest of the sources, symbol, needed symbols, object) of a whole file, else None."""
    if not data.startswith(MAGIC):
        return None
    parts = data[len(MAGIC):].split(b"\n", 4)
    if len(parts) != 5:
        return None
    key, check, symbol, needs, obj = parts
    if hashlib.sha256(obj).hexdigest().encode() != check:
        return None
    return key.decode(), symbol.decode(), needs.decode().split(), obj


def load(name: str, group: Group) -> Entry | None:
    """The C function ``name`` of ``group`` from its object file, or None when none may be
    used (see the module); a damaged file is said once."""
    with _LOCK:
        for folder in folders():
            path = folder / (name + SUFFIX)
            if not path.exists() or caches.untrusted(folder):
                continue
            data = caches.read_file(path, caches.MAX_FILE)
            parsed = _decode(data) if data is not None else None
            if parsed is None:
                caches.say_once(f"damaged-object:{path}", "the compiled code of %s in %s was damaged; compiling it "
                                "again", group.title, path)
                return None
            if parsed[0] != group.digest():
                return None  # compiled from other sources: compiled again
            address = _link(parsed[3], parsed[1], parsed[2])
            return None if address is None else Entry(name, address, "cache")
        return None


def where() -> Path | None:
    """The folder a compiled object file will be written to (None: none can be)."""
    return caches.writable(folders())


def compile_entry(name: str, group: Group) -> Entry:
    """Compile the C function ``name`` of ``group`` with numba (its builder's ``build``),
    keep its object file (where() allows) and load it; numba's own copy where the object
    cannot be loaded."""
    from ...base import compiled  # numba: only when compiling

    cfunc = importlib.import_module(group.builder).build(name)
    obj = compiled.object_code(cfunc)
    needs = undefined_symbols(obj) if obj is not None else None
    symbol = getattr(cfunc, "native_name", None)
    with _LOCK:
        if needs is not None and symbol:
            folder = where()
            if folder is None:
                if not any(caches.untrusted(f) for f in folders()):  # (an untrusted one was said)
                    caches.no_cache(OSError("no folder for compiled object files can be written"))
            else:
                try:
                    caches.write_file(folder / (name + SUFFIX), _encode(group.digest(), symbol, needs, obj))
                except OSError as err:
                    caches.no_cache(err)
            address = _link(obj, symbol, needs)
            if address is not None:
                _KEEP.append(cfunc)
                return Entry(name, address, "compiled")
        _KEEP.append(cfunc)
        return Entry(name, cfunc.address, "numba")


@dataclass(frozen=True, eq=False)
class Group:
    """C functions compiled from the same sources: ``sources`` (paths under mdl/, a folder
    standing for its .py files) are what their machine code is compiled from, ``builder``
    the module whose ``build(name)`` compiles one with numba.  ``kinds`` says what each
    serves, in the notice of its compile; ``together``: a compile of one compiles every
    function of the group not kept (one notice, and no compile later in the command)."""

    title: str  # "mdl's simulation core"
    sources: tuple[str, ...]
    builder: str
    kinds: dict[str, str]
    together: bool = False
    _loaded: dict[str, Entry] = field(default_factory=dict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    _digest: list[str] = field(default_factory=list, repr=False)

    def files(self) -> list[Path]:
        out = []
        for source in self.sources:
            path = PACKAGE / source
            out += sorted(path.glob("*.py")) if path.is_dir() else [path]
        return out

    def digest(self) -> str:
        if not self._digest:
            self._digest.append(digest(self))
        return self._digest[0]

    def entry(self, name: str) -> Entry:
        """The C function ``name``: loaded from its object file, else compiled now
        (announced before, and how long it took after)."""
        e = self._loaded.get(name)
        if e is not None:
            return e
        with self._lock:  # two threads of a process compile a function once
            if name not in self._loaded:
                names = self._missing([name])
                if names and self.together:
                    names += self._missing([n for n in self.kinds if n != name])
                if names:
                    self._compile(names, self.kinds[name])
            return self._loaded[name]

    def _missing(self, names: list[str]) -> list[str]:
        # Those of ``names`` with no object file that may be used; the others are loaded.
        out = []
        for n in names:
            if n not in self._loaded:
                e = load(n, self)
                if e is None:
                    out.append(n)
                else:
                    self._loaded[n] = e
        return out

    def _compile(self, names: list[str], what: str) -> None:
        folder = where()
        log.warning("compiling %s for %s (once per installation, 5-20 s%s)", self.title, what,
                    f"; cached in {folder}" if folder else "")
        t0 = time.perf_counter()
        for n in names:
            self._loaded[n] = compile_entry(n, self)
        log.warning("compiled %s for %s in %.0f s", self.title.replace("mdl's ", "the "), what,
                    time.perf_counter() - t0)

    def missing(self) -> list[str]:
        """The functions of the group with no object file that may be used (those that
        have one are loaded now)."""
        with self._lock:
            return self._missing(list(self.kinds))

    def compile_missing(self) -> list[str]:
        """Compile, announced, every function of the group with no object file: those."""
        with self._lock:
            names = self._missing(list(self.kinds))
            if names:
                self._compile(names, self.kinds[names[0]])
            return names

    def loaded(self) -> list[str]:
        """The functions this process has loaded or compiled, in that order."""
        return list(self._loaded)


__all__ = ["Entry", "Group", "compile_entry", "digest", "folders", "load", "undefined_symbols", "where"]

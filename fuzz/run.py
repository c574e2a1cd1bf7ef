"""The fuzz job: mutated MDL files through the parser, checker and compilers.

    python fuzz/run.py --inputs 10000            # the CI fuzz job (about four minutes)
    python fuzz/run.py --inputs 300 --seed 7     # a smoke run
    python fuzz/run.py --atheris -- -runs=100000 # coverage-guided, when atheris installs

The built-in driver mutates seed files (programs/*.mdl and the language cases under
tests/cases) with byte- and token-level edits, splices of two seeds and extreme numbers,
and one input in twenty is generated whole by ``fuzz/generate.py`` (include graphs, huge
shapes, fields over floating point's edge values, whose numpy and compiled forms must
agree), all from one seeded generator; each runs through ``fuzz/target.py`` with a time
limit.  A traceback or a hang is saved as a case file under tests/cases/fuzz/ (replayed
by tests/test_fuzz_cases.py) and makes the run fail.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import signal
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
from generate import GENERATORS  # noqa: E402
from target import one_input  # noqa: E402

CASES = REPO / "tests" / "cases" / "fuzz"
TOKENS = [
    b"problem", b"include", b"const", b"system", b"continuous", b"discrete", b"state", b"input",
    b"flow", b"next", b"clock", b"law", b"interrupt", b"edge", b"mode", b"modes", b"program",
    b"repeat", b"cost", b"learn", b"simulate", b"grid", b"obstacle", b"if", b"then", b"else",
    b"or", b"and", b"not", b"x", b"u", b"x'", b"x+", b"[", b"]", b"(", b")", b"{", b"}", b",",
    b":", b"=", b"==", b"<", b">", b"<=", b">=", b"+", b"-", b"*", b"/", b"^", b"..", b"in",
    b"norm", b"sqrt", b"log", b"exp", b"atan2", b"min", b"max", b"clamp", b"sum", b"dot",
    b"inside", b"clearance", b"distance", b"time", b"polygon", b"rect", b"circle", b"\"a.mdl\"",
    b"//", b"\n", b" ", b"x[1]", b"x[2]", b"u[1]", b"[1, 2]", b"[[1, 0], [0, 1]]",
]
NUMBERS = [b"0", b"1", b"-1", b"0.5", b"1e308", b"1e-308", b"1e999", b"2^1024", b"10^400",
           b"99999999999999999999", b"1..1000000000", b"0/0", b"1/0", b"-0"]


GENERATED = 0.05  # the share of inputs made by fuzz/generate.py


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang()


def seeds() -> tuple[list[bytes], list[bytes]]:
    """(valid files, files with an error): the shipped programs and format cases, then the rest."""
    valid = sorted((REPO / "programs").glob("*.mdl")) + sorted((REPO / "tests" / "cases" / "format").rglob("*.mdl"))
    rest = [f for f in sorted((REPO / "tests" / "cases").rglob("*.mdl")) if f not in valid]
    return tuple([f.read_bytes() for f in files if f.stat().st_size < 20_000] for files in (valid, rest))


def mutate(data: bytes, pool: list[bytes], rng: np.random.Generator) -> bytes:
    """A few random edits of ``data``: one most often, so that many inputs still check."""
    buf = bytearray(data)
    for _ in range(int(rng.geometric(0.6))):
        op = int(rng.integers(0, 9))
        at = int(rng.integers(0, len(buf) + 1))
        if op == 0 and buf:  # flip a byte
            buf[min(at, len(buf) - 1)] = int(rng.integers(0, 256))
        elif op == 1:  # insert a token
            buf[at:at] = TOKENS[int(rng.integers(0, len(TOKENS)))]
        elif op == 2 and buf:  # delete a span
            buf[at:at + int(rng.integers(1, 40))] = b""
        elif op == 3:  # an extreme number
            buf[at:at] = NUMBERS[int(rng.integers(0, len(NUMBERS)))]
        elif op == 4 and buf:  # duplicate a span
            end = min(len(buf), at + int(rng.integers(1, 200)))
            buf[end:end] = buf[at:end]
        elif op == 5:  # splice another seed in
            other = pool[int(rng.integers(0, len(pool)))]
            a = int(rng.integers(0, len(other) + 1))
            buf[at:at] = other[a:a + int(rng.integers(1, 400))]
        elif op == 6 and buf:  # swap two lines
            lines = bytes(buf).split(b"\n")
            i, j = rng.integers(0, len(lines), 2)
            lines[i], lines[j] = lines[j], lines[i]
            buf = bytearray(b"\n".join(lines))
        elif op == 7 and buf:  # replace a digit run with an extreme number
            digits = [i for i, c in enumerate(buf) if 48 <= c <= 57]
            if digits:
                i = digits[int(rng.integers(0, len(digits)))]
                buf[i:i + 1] = NUMBERS[int(rng.integers(0, len(NUMBERS)))]
        elif op == 8:  # nest: wrap a span in brackets or parentheses
            end = min(len(buf), at + int(rng.integers(1, 30)))
            o, c = (b"(", b")") if rng.random() < 0.5 else (b"[", b"]")
            buf[at:end] = o + buf[at:end] + c
    return bytes(buf[:200_000])


def save(data: bytes, kind: str, detail: str) -> Path:
    CASES.mkdir(parents=True, exist_ok=True)
    name = f"{kind}-{hashlib.sha1(data).hexdigest()[:12]}.mdl"
    path = CASES / name
    path.write_bytes(data)
    (CASES / (name + ".txt")).write_text(detail, encoding="utf-8")
    return path


def run_builtin(inputs: int, seed: int, timeout: float, quiet: bool) -> int:
    rng = np.random.default_rng(seed)
    valid, broken = seeds()
    pool = valid + broken
    failures = checked = 0
    made: dict[str, int] = {}
    t0 = time.perf_counter()
    signal.signal(signal.SIGALRM, _alarm)
    for i in range(inputs):
        # Mostly valid seeds: edits of a valid file reach the checker's and compilers' depths;
        # one input in twenty generated whole for a class of break that edits rarely make.
        generated = rng.random() < GENERATED
        if generated:
            name = list(GENERATORS)[int(rng.integers(0, len(GENERATORS)))]
            data = GENERATORS[name](rng)
            made[name] = made.get(name, 0) + 1
        else:
            side = valid if rng.random() < 0.8 else broken
            data = mutate(side[int(rng.integers(0, len(side)))], pool, rng)
        signal.setitimer(signal.ITIMER_REAL, timeout)
        try:
            checked += bool(one_input(data, compare=generated))
        except Hang:
            failures += 1
            print(f"HANG (> {timeout} s): saved {save(data, 'hang', f'no result within {timeout} s')}", flush=True)
        except Exception:  # noqa: BLE001 - a bug: the target lets MdlError only through, and the run goes on
            failures += 1
            tb = traceback.format_exc()
            print(f"CRASH: saved {save(data, 'crash', tb)}\n{tb}", flush=True)
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        if not quiet and (i + 1) % 1000 == 0:
            print(f"{i + 1} inputs, {failures} failures, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    dt = time.perf_counter() - t0
    print(f"fuzz: {inputs} inputs in {dt:.1f} s ({inputs / dt:.0f}/s), seed {seed}: {checked} passed the checker "
          f"and were compiled; {failures} failures (tracebacks, disagreements or hangs); generated: "
          + ", ".join(f"{k} {v}" for k, v in sorted(made.items())))
    return 1 if failures else 0


def run_atheris(args: list[str]) -> int:
    import atheris  # noqa: PLC0415 (optional)

    def test(data: bytes) -> None:
        one_input(data)

    corpus = tempfile.mkdtemp(prefix="mdl_corpus_")
    for i, s in enumerate(sum(seeds(), [])):
        Path(corpus, f"seed{i}.mdl").write_bytes(s)
    atheris.Setup([sys.argv[0], corpus, *args], test)
    atheris.Fuzz()
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    # 30 s: the largest legitimate seed (tests/cases/limits/ten_thousand_modes.mdl, 10^4 modes
    # checked and compiled) takes 7-10 s on the 2-core machine, and a loop that never ends is
    # caught as surely at 30 s as at 10.
    ap.add_argument("--timeout", type=float, default=30.0, help="Seconds per input before it counts as a hang.")
    ap.add_argument("--atheris", action="store_true", help="Coverage-guided with atheris; arguments after -- go to it.")
    ap.add_argument("-q", "--quiet", action="store_true")
    ap.add_argument("rest", nargs="*")
    a = ap.parse_args(argv)
    # Includes in mutated files resolve next to "fuzz.mdl": an empty folder of our own,
    # with copies of the shipped programs, so that nothing else on disk is reached.
    work = tempfile.mkdtemp(prefix="mdl_fuzz_")
    for p in (REPO / "programs").glob("*.mdl"):
        shutil.copy(p, work)
    cwd = os.getcwd()
    os.chdir(work)
    try:
        if a.atheris:
            return run_atheris(a.rest)
        return run_builtin(a.inputs, a.seed, a.timeout, a.quiet)
    finally:
        os.chdir(cwd)
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())

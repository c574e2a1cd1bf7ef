"""What a command costs before its work: whole ``mdl`` commands against bare Python imports.

    python bench/bench_startup.py                       # this checkout, 5 runs per figure
    python bench/bench_startup.py --against ../old      # and another checkout, in the same run
    python bench/bench_startup.py --only check,lsp      # some commands only

Times whole commands in fresh processes (imports, set-up, the work, printing, exit):
``mdl --help``, ``check``, ``fmt``, a one-mode ``run``, ``learn`` at N = 1 and N = 5, a
discrete ``learn`` (bench/inventory.mdl), and ``mdl lsp`` from its spawn to the answer of
``initialize`` (a minimal JSON-RPC client here, over stdio).  Beside them the two Python
baselines of issue 25, ``python -c "import numpy, numba"`` (the floor of a command that
simulates) and ``python -c "import lark, numpy"`` (the floor of one that only reads MDL),
and a third, bench/floor_numba_call.py: those imports and one call of a trivial function
numba compiled and cached before, what any command that runs numba code pays first (numba's
registries, set up at the first call, and a cached load); each command's ratio to all three.

The runs are interleaved (round after round of every command of every checkout, so that a
busy spell of the machine falls on all of them alike), after one warm-up round that is not
counted (it fills numba's and Python's caches); each figure is the median of ``--runs``, with
the spread (lowest to highest).  Another checkout is run with ``PYTHONPATH`` pointing at it,
from its own folder, by the same interpreter.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BASELINES = {
    "numpy+numba": 'python -c "import numpy, numba"',
    "lark+numpy": 'python -c "import lark, numpy"',
    "numba call": "python bench/floor_numba_call.py (one cached call)",
}
_BASELINE_CODE = {"numpy+numba": "import numpy, numba", "lark+numpy": "import lark, numpy"}
# name: (the command as a user types it, its arguments after ``mdl``); the floor of each
# (which baseline issue 25 holds it to) is FLOORS'.
COMMANDS = {
    "help": ("mdl --help", ["--help"]),
    "check": ("mdl check programs/planar.mdl", ["check", "programs/planar.mdl"]),
    "fmt": ("mdl fmt --check programs/planar.mdl", ["fmt", "--check", "programs/planar.mdl"]),
    "run": ('mdl run programs/planar.mdl --modes "(k2, xi2[3])" -q',
            ["run", "programs/planar.mdl", "--modes", "(k2, xi2[3])", "-q"]),
    "learn1": ("mdl learn programs/planar.mdl -N 1 --method dp -q",
               ["learn", "programs/planar.mdl", "-N", "1", "--method", "dp", "-q"]),
    "learn5": ("mdl learn programs/planar.mdl -q (N = 5)", ["learn", "programs/planar.mdl", "-q"]),
    "discrete": ("mdl learn bench/inventory.mdl -q", ["learn", "bench/inventory.mdl", "-q"]),
    "lsp": ("mdl lsp (spawn to initialize answer)", None),
}
FLOORS = {"help": "lark+numpy", "check": "lark+numpy", "fmt": "lark+numpy", "lsp": "lark+numpy"}  # else numpy+numba


def _env(checkout: Path | None) -> dict:
    # Python's bytecode is written and read, as in an installation (pip compiles it; an
    # editable one writes it at the first import): PYTHONDONTWRITEBYTECODE would make
    # every command compile mdl's modules from source, a cost no user pays.
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    if checkout is not None:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(checkout), os.environ.get("PYTHONPATH")]))
    return env


def _timed(argv: list[str], checkout: Path | None) -> float:
    t0 = time.perf_counter()
    p = subprocess.run(argv, env=_env(checkout), cwd=checkout or ROOT, capture_output=True, text=True)
    took = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    return took


def _message(stream) -> dict:
    """One JSON-RPC message from ``stream`` (a Content-Length header, a blank line, JSON)."""
    length = None
    while (line := stream.readline()).strip():
        if line.lower().startswith(b"content-length"):
            length = int(line.split(b":")[1])
    if length is None:
        raise SystemExit("mdl lsp closed its stdout before answering initialize")
    return json.loads(stream.read(length))


def _send(proc, message: dict) -> None:
    body = json.dumps({"jsonrpc": "2.0", **message}).encode()
    proc.stdin.write(b"Content-Length: %d\r\n\r\n" % len(body) + body)
    proc.stdin.flush()


def _lsp(checkout: Path) -> float:
    """Seconds from spawning ``mdl lsp`` to its answer to ``initialize``; then shut down."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "mdl", "lsp"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, env=_env(checkout), cwd=checkout)
    try:
        _send(proc, {"id": 1, "method": "initialize", "params": {"processId": None, "rootUri": None,
                                                                  "capabilities": {}}})
        while "result" not in (answer := _message(proc.stdout)) or answer.get("id") != 1:
            if answer.get("id") == 1:
                raise SystemExit(f"mdl lsp refused initialize: {answer}")
        took = time.perf_counter() - t0
        _send(proc, {"id": 2, "method": "shutdown"})
        _send(proc, {"method": "exit"})
        proc.stdin.close()
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return took


def _once(name: str, checkout: Path | None) -> float:
    if name == "numba call":
        return _timed([sys.executable, str(ROOT / "bench" / "floor_numba_call.py")], None)
    if name in _BASELINE_CODE:
        return _timed([sys.executable, "-c", _BASELINE_CODE[name]], None)
    if name == "lsp":
        return _lsp(checkout)
    return _timed([sys.executable, "-m", "mdl", *COMMANDS[name][1]], checkout)


def measure(checkouts: list[Path], names: list[str], runs: int, warm: bool = True) -> dict:
    """{(checkout or None for a baseline, name): [seconds, ...]}, interleaved rounds."""
    jobs = [(None, b) for b in BASELINES] + [(c, n) for c in checkouts for n in names]
    times: dict = {job: [] for job in jobs}
    for r in range(-1 if warm else 0, runs):
        for job in jobs:
            took = _once(job[1], job[0])
            if r >= 0:
                times[job].append(took)
        if r >= 0:
            print(f"  round {r + 1} of {runs} done", file=sys.stderr)
    return times


def _figure(values: list[float]) -> str:
    return f"{statistics.median(values):6.2f} s ({min(values):.2f}-{max(values):.2f})"


def table(times: dict, checkouts: list[Path], names: list[str]) -> str:
    """The figures as a table: each command per checkout, its median and spread, and its
    ratios to the two baselines (the one issue 25 holds it to marked with *)."""
    base = {b: statistics.median(times[(None, b)]) for b in BASELINES}
    lines = [f"{'command':55} {'checkout':12} {'median (spread)':>22} {'x numba':>8} {'x lark':>8} {'x call':>8}"]
    for b, text in BASELINES.items():
        lines.append(f"{text:55} {'':12} {_figure(times[(None, b)]):>22}")
    for n in names:
        for c in checkouts:
            values = times[(c, n)]
            floor = FLOORS.get(n, "numpy+numba")
            ratios = [f"{statistics.median(values) / base[b]:.2f}" + ("*" if b == floor else " ") for b in BASELINES]
            lines.append(f"{COMMANDS[n][0][:55]:55} {c.name[:12]:12} {_figure(values):>22} "
                         f"{ratios[0]:>8} {ratios[1]:>8} {ratios[2]:>8}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--against", type=Path, help="another mdl checkout, timed in the same run")
    ap.add_argument("--only", help=f"a comma-separated choice of {', '.join(COMMANDS)}")
    args = ap.parse_args()
    names = list(COMMANDS) if not args.only else args.only.split(",")
    unknown = [n for n in names if n not in COMMANDS]
    if unknown:
        ap.error(f"unknown commands {unknown}: choose from {', '.join(COMMANDS)}")
    checkouts = [ROOT] + ([args.against.resolve()] if args.against else [])
    times = measure(checkouts, names, args.runs)
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} cores, {args.runs} runs a figure "
          "(* the floor of issue 25)")
    print(table(times, checkouts, names))


if __name__ == "__main__":
    main()

"""Capture what mdl prints for every shipped problem, to compare two versions byte for byte.

    python bench/outputs.py OUT_DIR            # write the outputs of this checkout
    diff -r BEFORE_DIR AFTER_DIR               # nothing may differ but timings

For each program of programs/: ``mdl learn`` (text and ``--json``), ``mdl run`` of the
learned program (text, table and ``--json``), ``mdl robust --json`` of the learned planar
and unicycle programs, and ``mdl run --json`` of every numerical fault case in
tests/cases/faults/.  Lines that carry
a wall-clock time are removed; everything else must agree exactly.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MDL = [sys.executable, "-m", "mdl"]
TIMING = re.compile(r"(\d+(\.\d+)?\s*(s|ms)\b|seconds|per second|/s\b)")


def _run(args: list[str], cwd: Path) -> tuple[int, str, str]:
    p = subprocess.run(MDL + args, cwd=cwd, capture_output=True, text=True)
    return p.returncode, p.stdout, p.stderr


INCLUDE = re.compile(r'^include "(?:[^"]*/)?([^"/]+)"', re.M)


def _include(text: str) -> str:
    """An include line names the problem by its file name only: checkouts live apart."""
    return INCLUDE.sub(r'include "\1"', text)


def _clean(text: str) -> str:
    """Drop lines that carry timings (progress, 'in 1.2 s'), keep the rest."""
    return "\n".join(line for line in text.splitlines() if not TIMING.search(line)) + "\n"


def _clean_json(text: str) -> str:
    try:
        obj = json.loads(text)
    except json.JSONDecodeError:
        return _clean(text)
    if isinstance(obj, dict):
        for key in ("seconds", "time", "elapsed"):
            obj.pop(key, None)
    return json.dumps(obj, indent=1, sort_keys=True) + "\n"


def capture(out: Path, only: list[str]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    work = out / "work"
    work.mkdir(exist_ok=True)
    programs = sorted((ROOT / "programs").glob("*.mdl"))
    for path in programs:
        if only and path.stem not in only:
            continue
        t0 = time.perf_counter()
        name = path.stem
        best = work / f"{name}_best.mdl"
        code, stdout, stderr = _run(["learn", str(path), "-q", "-o", str(best)], ROOT)
        (out / f"{name}.learn.txt").write_text(f"exit {code}\n{_include(stdout)}\n--- -o file\n"
                                                 + _include(best.read_text() if best.exists() else "(none)\n"))
        code, stdout, _ = _run(["learn", str(path), "-q", "--json"], ROOT)
        (out / f"{name}.learn.json").write_text(f"exit {code}\n" + _clean_json(stdout))
        if best.exists():
            code, stdout, stderr = _run(["run", str(best)], ROOT)
            (out / f"{name}.run.txt").write_text(f"exit {code}\n{stdout}\n--- stderr\n{_clean(stderr)}")
            code, stdout, _ = _run(["run", str(best), "--json", "-q"], ROOT)
            (out / f"{name}.run.json").write_text(f"exit {code}\n" + _clean_json(stdout))
            if name in ("planar", "unicycle"):
                code, stdout, _ = _run(["robust", str(best), "--json", "--samples", "200"], ROOT)
                (out / f"{name}.robust.json").write_text(f"exit {code}\n" + _clean_json(stdout))
        print(f"{name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    for path in sorted((ROOT / "tests" / "cases" / "faults").glob("*.mdl")):
        if only and "faults" not in only:
            continue
        code, stdout, _ = _run(["run", str(path), "--json", "-q"], ROOT)
        (out / f"fault.{path.stem}.json").write_text(f"exit {code}\n" + _clean_json(stdout))
    print("faults done", file=sys.stderr)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path)
    ap.add_argument("--only", nargs="*", default=[], help="program stems (and/or 'faults') to capture")
    args = ap.parse_args()
    capture(args.out, args.only)


if __name__ == "__main__":
    main()

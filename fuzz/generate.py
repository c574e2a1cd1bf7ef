"""Generated inputs for the classes of break that byte mutations rarely reach.

Each generator returns the bytes of a main file (writing any files it includes into the
current folder, the fuzz job's own empty work folder) from the one seeded generator:

- ``include_graph``: files that include the next one several times (exponential expansion),
  cycles, self-includes, links to files that are not .mdl and link loops;
- ``huge_shapes``: states, matrix literals, families, mode lists and repeats of sizes past
  every limit, and just under them;
- ``edge_model``: a continuous model whose field is a random expression over the edge
  values of floating point (NaN, infinities, signed zeros, 2^63, 1e300, subnormals), for
  fuzz/target.py to compare the numpy closures with the compiled tapes on.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

EDGE_NUMBERS = ["0", "-0", "1", "-1", "0.5", "2^63", "-2^63", "1e300", "-1e300", "1e-310", "1e308", "3", "-2.5"]
UNARY = ["sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "abs", "sign", "floor", "ceil", "-"]
BINARY = ["+", "-", "*", "/", "^", "min", "max", "atan2"]
CORE = "system continuous {\n  state x = [0.5, -0.25]\n  input u[2]\n  flow x' = u\n}\n"


def include_graph(rng: np.random.Generator) -> bytes:
    files = int(rng.integers(2, 11))
    fan = int(rng.integers(1, 9))
    tag = f"g{int(rng.integers(0, 1 << 30))}"
    names = [f"{tag}_{i}.mdl" for i in range(files)]
    for i, name in enumerate(names):
        if i + 1 < files:
            body = "\n".join(f'include "{names[i + 1]}"' for _ in range(fan))
        else:
            body = f"const c{tag} = 1"
        twist = rng.random()
        if twist < 0.1:
            body += f'\ninclude "{names[0]}"'  # a cycle back to the start
        elif twist < 0.15:
            body += f'\ninclude "{name}"'  # itself
        Path(name).write_text(body + "\n")
    main = f'include "{names[0]}"\n'
    twist = rng.random()
    if twist < 0.15:
        link = f"{tag}_link.mdl"
        _symlink("/etc/hostname" if rng.random() < 0.5 else "../nowhere.txt", link)
        main += f'include "{link}"\n'
    elif twist < 0.3:
        a, b = f"{tag}_a.mdl", f"{tag}_b.mdl"
        _symlink(b, a)
        _symlink(a, b)
        main += f'include "{a}"\n'
    return (main + CORE + "law k: u = [1, 0]\ninterrupt i: x[1] > 1\nmodes (k, i)\n").encode()


def _symlink(target: str, name: str) -> None:
    try:
        os.symlink(target, name)
    except (OSError, NotImplementedError):
        pass  # exists already, or no links here: the include is then a missing file


# Per kind of shape: a size past its limit (refused, cheaply: before anything is built) and
# the largest size under it that is still cheap to check and compile (a family of modes
# under its limit is compiled mode by mode, a literal under the token limit parsed whole).
SHAPES = {"state": (2_001, 5_000, 300), "matrix": (100_001, 200_000, 5_000), "family": (10_001, 10**9, 300),
          "repeat": (1_000_001, 10**12, 10_000), "grid": (1_000_001, 4_000_000, 10_000)}


def huge_shapes(rng: np.random.Generator) -> bytes:
    kind = str(rng.choice(list(SHAPES)))
    low, high, cheap = SHAPES[kind]
    past = rng.random() < 0.5
    size = int(rng.integers(low, high + 1)) if past else int(10 ** rng.uniform(0, np.log10(cheap)))
    if kind == "state":
        zeros = "[" + ", ".join(["0"] * size) + "]"
        text = (f"system continuous {{\n  state x = {zeros}\n  input u\n  flow x' = -x\n}}\n"
                "law k: u = 0\ninterrupt i: x[1] > 1\nmodes (k, i)\n")
    elif kind == "matrix":
        cols = min(size, 2000)
        row = "[" + ", ".join(["1"] * cols) + "]"
        text = (CORE + f"const M = [{', '.join([row] * max(1, size // cols))}]\n"
                + "law k: u = [1, 0]\ninterrupt i: x[1] > 1\nmodes (k, i)\n")
    elif kind == "family":
        text = CORE + f"law k: u = [1, 0]\ninterrupt i[j in 1..{size}]: x[1] > j / {size}\nmodes (k, i[1..{size}])\n"
    elif kind == "repeat":
        text = (CORE + "law k: u = [1, 0]\ninterrupt i: x[1] > 1\nmodes (k, i)\n"
                f"program p = repeat {size} {{ (k, i) }}\n")
    else:
        side = int(np.sqrt(size)) + 1
        row = '"' + "." * side + '"'
        text = (f"grid g = [{', '.join([row] * side)}]\n"
                "system discrete {\n  state x = [1, 1]\n  input u[2]\n  next x = x + u\n}\n"
                "law k: u = [1, 0]\ninterrupt i: x[1] > 3\nmodes (k, i)\n")
    return text.encode()


def _expr(rng: np.random.Generator, depth: int) -> str:
    if depth == 0 or rng.random() < 0.25:
        return str(rng.choice(["x[1]", "x[2]", *EDGE_NUMBERS]))
    if rng.random() < 0.45:
        f = str(rng.choice(UNARY))
        inner = _expr(rng, depth - 1)
        return f"(-{inner})" if f == "-" else f"{f}({inner})"
    op = str(rng.choice(BINARY))
    a, b = _expr(rng, depth - 1), _expr(rng, depth - 1)
    return f"{op}({a}, {b})" if op in ("min", "max", "atan2") else f"({a} {op} {b})"


def edge_model(rng: np.random.Generator) -> bytes:
    law = f"law k: u = [{_expr(rng, 4)}, {_expr(rng, 3)}]\n"
    cond = f"interrupt i: {_expr(rng, 3)} > {rng.choice(EDGE_NUMBERS)}\n"
    return (CORE + law + cond + "modes (k, i)\n").encode()


GENERATORS = {"include_graph": include_graph, "huge_shapes": huge_shapes, "edge_model": edge_model}

__all__ = ["GENERATORS", "edge_model", "huge_shapes", "include_graph"]

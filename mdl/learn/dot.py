"""The learned machine as DOT for Graphviz: one column per depth, the learned program's
path in bold red, no-ops dashed, chi-infinity a red sink; modes between the same two nodes
share one label (``(k1, xi1[1..3])``)."""

from __future__ import annotations

import math
import re

from ..base.errors import MdlError
from ..base.numbers import short, vec
from ..base.shown import printable
from .graph import (
    CHI_NODE,
    DOT_MAX_NODES,
    PALETTE,
    Machine,
    _columns_to_records,
    _edge_blocks,
    _node_blocks,
    as_machine,
    counts,
    node_id,
)


def _dot_string(text: str) -> str:
    """A DOT string: quotes and backslashes escaped, line ends Graphviz's, the rest ``printable``."""
    lines = (printable(line, surrogates=False) for line in text.split("\n"))
    return '"' + "\\n".join(line.replace("\\", "\\\\").replace('"', '\\"') for line in lines) + '"'


def too_large(nodes: int, limit: int = DOT_MAX_NODES) -> MdlError:
    return MdlError(f"the machine has {nodes} nodes, more than DOT can draw readably ({limit}): lower the horizon "
                    "with -N, or write --format graphml or --format json, which stream any size")


def to_dot(source, max_nodes: int = DOT_MAX_NODES) -> str:
    """DOT text of a machine (or a learn result's) for Graphviz: one column per depth, the
    learned program's path in bold red, no-ops dashed, chi-infinity a red sink.

    Raises
    ------
    MdlError
        The machine has more than ``max_nodes`` nodes (say how many; suggest -N or GraphML).
    """
    m = as_machine(source)
    nodes, edges, chi = counts(m)
    if nodes > max_nodes:
        raise too_large(nodes, max_nodes)
    program = m.program_text or "the empty program (stop at x0)"
    legend = "V: optimal cost-to-go; edges coloured by law; dashed: no-op" + ("; dotted: to χ∞" if chi else "")
    if any(bool(m.ex.goal[d].any()) for d in m.depth[1:]):
        legend += "; green: goal"
    name = printable(m.name, surrogates=False)  # one line: a newline in it would start a second graph
    title = f"{name}, N = {m.horizon}: {nodes} nodes, {edges} edges\nred: the learned program, {program}\n{legend}"
    lines = [f"// mdl graph: {name}, N = {m.horizon}, {nodes} nodes, {edges} edges", "digraph machine {",
             ("  graph [rankdir=LR, ranksep=2.2, nodesep=0.06, forcelabels=true, fontname=Helvetica, fontsize=14, "
              f"labelloc=t, label={_dot_string(title)}];"),
             ('  node [shape=box, style="rounded,filled", fillcolor=white, fontname=Helvetica, fontsize=10, '
              'width=0, height=0, margin="0.04,0.02"];'),
             "  edge [fontname=Helvetica, fontsize=8, arrowsize=0.4];"]
    for k, b, cols in _node_blocks(m):
        lines.append(f"  subgraph depth{k} {{ rank=same;")
        for x, rec in zip(b.tolist(), _columns_to_records(cols)):
            lines.append(f"    {node_id(x, k)} [{_dot_node(m, rec)}];")
        lines.append("  }")
    if chi:
        lines.append(f'  {CHI_NODE} [label="χ∞", shape=octagon, color=red3, fontcolor=red3];')
    for k, src, dst, cols in _edge_blocks(m):
        records = list(zip(src.tolist(), dst.tolist(), _columns_to_records(cols)))
        bundles: dict = {}
        for s, d, rec in records:
            if not rec["program"]:
                bundles.setdefault((s, d), []).append(rec["mode"])
        labelled: set = set()
        for s, d, rec in records:
            # Modes from one node to one node (the no-ops of a law's passed levels): one
            # label for the bundle, on its first edge, where labels of each piled up; the
            # learned program's edge keeps its own.
            if rec["program"]:
                label = rec["mode"]
            elif (s, d) not in labelled:
                labelled.add((s, d))
                label = bundle_label(bundles[(s, d)])
            else:
                label = ""
            lines.append(f"  {node_id(s, k)} -> {node_id(d, k + 1)} [{_dot_edge(m, rec, label)}];")
    lines.append("}")
    return "\n".join(lines) + "\n"


def bundle_label(modes: list[str]) -> str:
    """One label for modes that share their ends: a law's consecutive members of one
    interrupt family as a range, ``(k1, xi1[1..3])``; "" for none."""
    out: list[str] = []
    runs: list[tuple[str, str, list[int]]] = []
    for mode in modes:
        m = _MEMBER.fullmatch(mode)
        if m and runs and runs[-1][:2] == (m[1], m[2]) and runs[-1][2][-1] + 1 == int(m[3]):
            runs[-1][2].append(int(m[3]))
        elif m:
            runs.append((m[1], m[2], [int(m[3])]))
        else:
            runs.append((mode, "", []))
    for law, family, members in runs:
        if not members:
            out.append(law)
        elif len(members) == 1:
            out.append(f"({law}, {family}[{members[0]}])")
        else:
            out.append(f"({law}, {family}[{members[0]}..{members[-1]}])")
    return ", ".join(out)


_MEMBER = re.compile(r"\((\w+), (\w+)\[(\d+)\]\)")  # (law, family[j]): a mode a range can hold


def _dot_edge(m: Machine, rec: dict, label: str = "") -> str:
    colour = f'"{PALETTE[m.laws[rec["action"]] % len(PALETTE)]}"'
    # xlabel: placed after the layout, so that 100 labels do not push the ranks apart.
    attrs = {"xlabel": _dot_string(label), "color": colour, "fontcolor": colour}
    if not label:
        del attrs["xlabel"]
    if rec["noop"]:
        attrs["style"] = "dashed"
    if rec["chi"]:
        attrs.update(color="red3", style="dotted")
    if rec["program"]:
        attrs.update(color="red3", fontcolor="red3", penwidth="2.4")
    return ", ".join(f"{k}={v}" for k, v in attrs.items())


def _dot_node(m: Machine, rec: dict) -> str:
    label = f"{vec([round_sig(rec[c]) for c in m.coords])}  V {short(rec['value'], 4)}"
    attrs = [f'label="{label}"']
    if rec["goal"]:
        attrs.append("peripheries=2, fillcolor=palegreen")
    elif rec["depth"] == m.horizon:
        attrs.append("fillcolor=gray93")
    if rec["program"]:
        attrs.append("color=red3, penwidth=2.4")
    return ", ".join(attrs)


def round_sig(v: float, digits: int = 4) -> float:
    """v to ``digits`` significant digits, for labels that stay short."""
    if not math.isfinite(v) or v == 0:
        return v
    return float(f"{v:.{digits - 1}e}")


__all__ = ["bundle_label", "round_sig", "to_dot", "too_large"]

"""The learned machine as a graph: (state, depth) nodes, one edge per (node, mode) pair.

Reads what a ``LearnResult`` keeps of its exploration (the explorer's states and
transition table, the layers, the DP values) and gives it as a networkx ``MultiDiGraph``
(``to_networkx``), as DOT text for Graphviz (``to_dot``, machines small enough to draw),
or as GraphML and node-link JSON written block by block (``write_graphml``,
``write_json``): those never build the whole graph in memory, so a machine of millions
of nodes is written within the memory its exploration already holds.

The graph: a node per (state id, depth k) of the layered graph, with its state, terminal
cost, goal flag and optimal cost-to-go V_k (the DP's); an edge per (node, mode) pair
that can be chosen (depth < N, not a goal node past the root) and was integrated, keyed
by the mode's index, with its duration, cost, cause, L_f g, and no-op and chi-infinity
flags.  Two modes from one node may end at the same node (a multigraph).  Every mode that
ends in chi-infinity ends at the one sink node ``"chi"``.  The learned program's path is
flagged (``program``) on its nodes and edges.  In files, node (x, k) is named
``n{x}_{k}``; numbers are plain Python numbers, as GraphML needs.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from ..base.errors import MdlError
from ..base.shown import xml
from ..sim.run_mode import CAUSES, NOOP
from .explorer import CHI
from .product import coordinate_names

CHI_NODE = "chi"
DOT_MAX_NODES = 2000  # past this Graphviz takes minutes and the picture is unreadable
# Edge colours in DOT, one per law (red is the learned program's).
PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#7f7f7f")
BLOCK = 1 << 14  # nodes, or node rows of edges, formatted at a time

NODE_KEYS = (("state_id", "long"), ("depth", "long"), ("terminal", "double"), ("goal", "boolean"),
             ("value", "double"), ("program", "boolean"), ("chi", "boolean"))
EDGE_KEYS = (("action", "long"), ("mode", "string"), ("duration", "double"), ("cost", "double"),
             ("cause", "string"), ("rate", "double"), ("noop", "boolean"), ("chi", "boolean"),
             ("program", "boolean"))


@dataclass(frozen=True)
class Machine:
    """A learn result's explored machine, with the names and marks its graph needs."""

    ex: object  # the Explorer
    depth: tuple[np.ndarray, ...]  # distinct-state ids at each depth (sorted)
    V: tuple[np.ndarray, ...] | None  # V[k][i], the DP's cost-to-go of (depth[k][i], k); None: no DP ran
    modes: tuple[str, ...]
    laws: tuple[int, ...]  # per mode, its law's rank among the laws the modes use (DOT colours)
    coords: tuple[str, ...]  # the state's components as MDL names them: x[1], x[2], th
    name: str
    horizon: int
    program_text: str
    exact_cost: float
    path_edges: frozenset[tuple[int, int, int]]  # (depth, state id, mode) of the program
    path_nodes: frozenset[tuple[int, int]]  # (depth, state id); (-1, -1) for chi-infinity


def machine(result, name: str | None = None) -> Machine:
    """The ``Machine`` of a ``LearnResult`` (which must keep its explorer and layers)."""
    ex, layers = result.explorer, result.layers
    if ex is None or layers is None:
        raise MdlError("this learn result keeps no explored machine to draw")
    model = ex.model
    coords = coordinate_names(model, ex.system)
    actions = [model.modes.index(m) for m in result.program]
    edges, nodes = set(), {(0, ex.root)}
    x = ex.root
    for k, a in enumerate(actions):
        edges.add((k, x, a))
        x = int(ex.table.next[x, a])
        if x < 0:
            if x == CHI:
                nodes.add((-1, -1))
            break
        nodes.add((k + 1, x))
    V = result.solution.V if result.solution is not None else None
    law_keys = list(dict.fromkeys(m.law.key for m in model.modes))
    return Machine(ex, tuple(layers.depth), V, tuple(model.mode_name(m) for m in model.modes),
                   tuple(law_keys.index(m.law.key) for m in model.modes), coords,
                   name or model.name or model.file, len(layers.depth) - 1,
                   " ".join(model.mode_name(m) for m in result.program), float(result.exact_cost),
                   frozenset(edges), frozenset(nodes))


def as_machine(source) -> Machine:
    """A ``Machine`` as it is, or the machine of a ``LearnResult``."""
    return source if isinstance(source, Machine) else machine(source)


def node_id(x: int, k: int) -> str:
    return CHI_NODE if x < 0 else f"n{x}_{k}"


# -- blocks of nodes and edges, straight from the explorer's arrays -----------------------


def _edge_rows(m: Machine) -> Iterator[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    """(depth, source ids (B,), successors (B, A), kept (B, A)) per block of source rows.

    An edge is kept where its transition was integrated and ends in chi-infinity or at a
    node of the next layer (with pruning, a pruned node's transitions may lead elsewhere).
    """
    ex = m.ex
    rows_per_block = max(1, BLOCK // ex.A)
    for k in range(m.horizon):
        src = m.depth[k]
        if k > 0:
            src = src[~ex.goal[src]]  # a goal node ends its program
        nxt_layer = m.depth[k + 1]
        for i in range(0, src.size, rows_per_block):
            rows = src[i:i + rows_per_block]
            nxt = ex.table.next[rows]
            if nxt_layer.size:
                pos = np.minimum(np.searchsorted(nxt_layer, nxt), nxt_layer.size - 1)
                present = nxt_layer[pos] == nxt
            else:
                present = np.zeros(nxt.shape, dtype=bool)
            yield k, rows, nxt, (nxt == CHI) | ((nxt >= 0) & present)


def counts(m: Machine) -> tuple[int, int, bool]:
    """(nodes, edges, whether the chi-infinity node is there): the sizes a writer will write."""
    edges, chi = 0, False
    for _k, _rows, nxt, keep in _edge_rows(m):
        edges += int(keep.sum())
        chi = chi or bool((keep & (nxt == CHI)).any())
    return sum(int(d.size) for d in m.depth) + chi, edges, chi


def _node_blocks(m: Machine) -> Iterator[tuple[int, np.ndarray, dict[str, list]]]:
    """(depth, state ids, columns of node attributes as Python values) per block."""
    ex = m.ex
    for k, ids in enumerate(m.depth):
        for i in range(0, ids.size, BLOCK):
            b = ids[i:i + BLOCK]
            X = ex.index.xs[b]
            cols = {"state_id": b.tolist(), "depth": [k] * b.size}
            cols.update({c: X[:, j].tolist() for j, c in enumerate(m.coords)})
            cols["terminal"] = ex.terminal[b].tolist()
            cols["goal"] = ex.goal[b].tolist()
            cols["value"] = m.V[k][i:i + BLOCK].tolist() if m.V is not None else [math.nan] * b.size
            cols["program"] = [(k, x) in m.path_nodes for x in b.tolist()]
            cols["chi"] = [False] * b.size
            yield k, b, cols


def _chi_node(m: Machine) -> dict:
    return {"state_id": -1, "depth": -1, **{c: math.nan for c in m.coords}, "terminal": math.inf, "goal": False,
            "value": math.inf, "program": (-1, -1) in m.path_nodes, "chi": True}


def _edge_blocks(m: Machine) -> Iterator[tuple[int, np.ndarray, np.ndarray, dict[str, list]]]:
    """(depth, source ids, target ids (-1: chi), columns of edge attributes) per block."""
    t = m.ex.table
    for k, rows, nxt, keep in _edge_rows(m):
        r, a = np.nonzero(keep)
        src, dst = rows[r], nxt[r, a]
        cause = t.at("cause", src, a)
        cols = {"action": a.tolist(), "mode": [m.modes[j] for j in a.tolist()],
                "duration": t.at("tau", src, a).tolist(), "cost": t.at("cost", src, a).tolist(),
                "cause": [CAUSES[c] for c in cause.tolist()], "rate": t.at("rate", src, a).tolist(),
                "noop": (cause == NOOP).tolist(), "chi": (dst == CHI).tolist(),
                "program": [(k, s, j) in m.path_edges for s, j in zip(src.tolist(), a.tolist())]}
        yield k, src, dst, cols


def _columns_to_records(cols: dict[str, list]) -> Iterator[dict]:
    names = list(cols)
    for values in zip(*(cols[c] for c in names)):
        yield dict(zip(names, values))


# -- networkx -----------------------------------------------------------------------------


def graph_attributes(m: Machine) -> dict:
    return {"problem": m.name, "horizon": m.horizon, "modes": len(m.modes), "program": m.program_text,
            "exact_cost": m.exact_cost}


def to_networkx(result, name: str | None = None):
    """The explored machine of a ``LearnResult`` as a networkx ``MultiDiGraph``.

    Nodes are ``(state id, depth)`` tuples (and ``"chi"``, the chi-infinity sink); edges
    are keyed by the mode's index.  Every attribute is a str, int, float or bool, so
    ``networkx.write_graphml`` takes the graph as it is.
    """
    import networkx as nx

    m = machine(result, name)
    G = nx.MultiDiGraph(**graph_attributes(m))
    for k, ids, cols in _node_blocks(m):
        G.add_nodes_from(zip([(x, k) for x in ids.tolist()], _columns_to_records(cols)))
    if counts(m)[2]:
        G.add_node(CHI_NODE, **_chi_node(m))
    for k, src, dst, cols in _edge_blocks(m):
        heads = [CHI_NODE if d < 0 else (d, k + 1) for d in dst.tolist()]
        G.add_edges_from(zip([(s, k) for s in src.tolist()], heads, cols["action"], _columns_to_records(cols)))
    return G


# -- GraphML and node-link JSON, streamed ------------------------------------------------


def _graphml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)  # inf, nan: GraphML readers take them
    return xml(str(v))


def write_graphml(source, out) -> tuple[int, int]:
    """Write a machine (or a learn result's) as GraphML to the text stream ``out``, block
    by block; returns (nodes, edges).  ``networkx.read_graphml`` reads it back as a
    MultiDiGraph (``edge_key_type=int`` for the mode indices as keys)."""
    m = as_machine(source)
    node_keys = NODE_KEYS[:2] + tuple((c, "double") for c in m.coords) + NODE_KEYS[2:]
    graph_keys = tuple((k, "string" if isinstance(v, str) else "long" if isinstance(v, int) else "double")
                       for k, v in graph_attributes(m).items())
    out.write('<?xml version="1.0" encoding="utf-8"?>\n<graphml xmlns="http://graphml.graphdrawing.org/xmlns" '
              'xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:schemaLocation='
              '"http://graphml.graphdrawing.org/xmlns http://graphml.graphdrawing.org/xmlns/1.0/graphml.xsd">\n')
    ids = {}
    for prefix, where, keys in (("g", "graph", graph_keys), ("d", "node", node_keys), ("e", "edge", EDGE_KEYS)):
        for i, (name, kind) in enumerate(keys):
            ids[where, name] = f"{prefix}{i}"
            out.write(f'  <key id="{prefix}{i}" for="{where}" attr.name={xml(name, attribute=True)} '
                      f'attr.type="{kind}" />\n')
    out.write('  <graph edgedefault="directed">\n')
    for name, v in graph_attributes(m).items():
        out.write(f'    <data key="{ids["graph", name]}">{_graphml_value(v)}</data>\n')
    nodes, edges, chi = counts(m)

    def node_xml(nid: str, attrs: dict) -> str:
        data = "".join(f'<data key="{ids["node", c]}">{_graphml_value(v)}</data>' for c, v in attrs.items())
        return f'    <node id="{nid}">{data}</node>\n'

    for k, b, cols in _node_blocks(m):
        out.write("".join(node_xml(node_id(x, k), rec) for x, rec in zip(b.tolist(), _columns_to_records(cols))))
    if chi:
        out.write(node_xml(CHI_NODE, _chi_node(m)))
    for k, src, dst, cols in _edge_blocks(m):
        parts = []
        for s, d, rec in zip(src.tolist(), dst.tolist(), _columns_to_records(cols)):
            data = "".join(f'<data key="{ids["edge", c]}">{_graphml_value(v)}</data>' for c, v in rec.items())
            parts.append(f'    <edge source="{node_id(s, k)}" target="{node_id(d, k + 1)}" id="{rec["action"]}">'
                         f'{data}</edge>\n')
        out.write("".join(parts))
    out.write("  </graph>\n</graphml>\n")
    return nodes, edges


def _json_value(v) -> str:
    # By type, without json.dumps for numbers: a million edges are formatted here.
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else "null"  # JSON has no inf or NaN: null, as mdl writes them
    if isinstance(v, int):
        return str(v)
    return json.dumps(v)


def _json_object(attrs: dict) -> str:
    return "{" + ", ".join(f"{_json_key(c)}: {_json_value(v)}" for c, v in attrs.items()) + "}"


_KEYS: dict[str, str] = {}


def _json_key(name: str) -> str:
    text = _KEYS.get(name)
    if text is None:
        text = _KEYS[name] = json.dumps(name)
    return text


def write_json(source, out) -> tuple[int, int]:
    """Write a machine (or a learn result's) as node-link JSON (networkx's
    ``node_link_data`` layout with ``edges="edges"``) to ``out``, block by block; returns
    (nodes, edges).  Read it back with ``networkx.node_link_graph(data, edges="edges")``;
    inf and NaN are null."""
    m = as_machine(source)
    nodes, edges, chi = counts(m)
    out.write('{"directed": true, "multigraph": true, "graph": ' + _json_object(graph_attributes(m)) + ',\n"nodes": [')
    first = True
    for k, b, cols in _node_blocks(m):
        out.write(("" if first else ",") + ",".join(
            "\n" + _json_object({"id": node_id(x, k), **rec}) for x, rec in zip(b.tolist(), _columns_to_records(cols))))
        first = False
    if chi:
        out.write(("" if first else ",") + "\n" + _json_object({"id": CHI_NODE, **_chi_node(m)}))
    out.write('\n],\n"edges": [')
    first = True
    for k, src, dst, cols in _edge_blocks(m):
        if not src.size:
            continue
        out.write(("" if first else ",") + ",".join(
            "\n" + _json_object({"source": node_id(s, k), "target": node_id(d, k + 1), "key": rec["action"], **rec})
            for s, d, rec in zip(src.tolist(), dst.tolist(), _columns_to_records(cols))))
        first = False
    out.write("\n]}\n")
    return nodes, edges


# -- DOT ----------------------------------------------------------------------------------


__all__ = ["CHI_NODE", "DOT_MAX_NODES", "Machine", "as_machine", "counts", "machine", "node_id", "to_networkx",
           "write_graphml", "write_json"]

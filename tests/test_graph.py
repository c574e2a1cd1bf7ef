"""The learned machine as a graph (mdl/learn/graph.py, mdl/ui/graph_cmd.py).

Every format is read back with networkx (or pydot for DOT) and its node and edge counts
compared with what the exploration reports: (state, depth) nodes = ``result.states`` (plus
the chi-infinity sink when a mode ends there), edges = ``result.pairs``, nodes per depth =
``stats.per_depth``.  The DOT of planar at N = 2 is a golden file; the highlighted path is
the learned program.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import shutil
import tracemalloc
from pathlib import Path

import networkx as nx
import pydot
import pytest

import mdl
from mdl.learn import dot, graph
from mdl.learn.learner import LearnResult
from mdl.ui import cli
from mdl.ui import graph_cmd as graph_cmd_module
from mdl.ui.graph_cmd import graph_cmd

ROOT = Path(__file__).resolve().parent.parent
PLANAR = str(ROOT / "programs" / "planar.mdl")
MAZE45 = str(ROOT / "programs" / "maze45.mdl")
GOLDEN = ROOT / "tests" / "cases" / "graph" / "planar_N2.dot"
# One mode never fires (time_limit, chi-infinity); from x = 2, (up, above[1]) is a no-op.
DRIFT = (ROOT / "tests" / "cases" / "drift.mdl").read_text()


@pytest.fixture(scope="module")
def planar5():
    return mdl.load(PLANAR).learn(method="dp")


@pytest.fixture(scope="module")
def planar2():
    return mdl.load(PLANAR).learn(horizon=2, method="dp")


@pytest.fixture(scope="module")
def drift():
    return mdl.load(DRIFT).learn(method="dp")


@pytest.fixture(scope="module")
def maze45():
    return mdl.load(MAZE45).learn(method="dp")


@pytest.fixture
def run(monkeypatch, tmp_path, capsys):
    """``mdl ARGS`` through cli.main with the graph command registered, from tmp_path:
    (exit code, stdout, stderr), never with a traceback."""
    monkeypatch.setitem(cli.cli.commands, "graph", graph_cmd)
    monkeypatch.chdir(tmp_path)

    def mdl_(*args: str) -> tuple[int, str, str]:
        code = cli.main(list(args))
        out, err = capsys.readouterr()
        assert "Traceback" not in err and "Traceback" not in out
        return code, out, err

    return mdl_


def chi_pairs(result) -> int:
    """(node, mode) pairs that end in chi-infinity, counted from the explorer's table."""
    ex, depth = result.explorer, result.layers.depth
    total = 0
    for k, ids in enumerate(depth[:-1]):
        rows = ids[~ex.goal[ids]] if k else ids
        total += int((ex.table.next[rows] == -1).sum())
    return total


def check_counts(G, result) -> None:
    chi = chi_pairs(result)
    assert G.number_of_nodes() == result.states + (chi > 0)
    assert G.number_of_edges() == result.pairs
    per_depth = {}
    for _v, d in G.nodes(data="depth"):
        per_depth[d] = per_depth.get(d, 0) + 1
    assert [per_depth[k] for k in range(result.horizon + 1)] == list(result.stats.per_depth)
    assert per_depth.get(-1, 0) == (chi > 0)


def program_path(G, result, root) -> list[int]:
    """The mode keys of the flagged edges, followed from the root: the highlighted path."""
    flagged = {(u, k): v for u, v, k, on in G.edges(keys=True, data="program") if on}
    keys, node = [], root
    while True:
        out = [(k, v) for (u, k), v in flagged.items() if u == node]
        if not out:
            break
        assert len(out) == 1
        keys.append(out[0][0])
        node = out[0][1]
    assert len(keys) == len(flagged)
    return keys


def actions(result) -> list[int]:
    return [result.explorer.model.modes.index(m) for m in result.program]


# -- networkx -----------------------------------------------------------------------------


def test_to_networkx_matches_the_exploration(planar5):
    G = graph.to_networkx(planar5)
    assert isinstance(G, nx.MultiDiGraph)
    check_counts(G, planar5)
    assert planar5.stats.chi == 0 and graph.CHI_NODE not in G
    root = G.nodes[(0, 0)]
    assert (root["x[1]"], root["x[2]"]) == (1.0, 1.0)
    assert root["value"] == pytest.approx(planar5.exact_cost, abs=1e-12)
    assert root["terminal"] == pytest.approx(math.sqrt(2))
    assert program_path(G, planar5, (0, 0)) == actions(planar5)
    # Every node of the path is flagged, and only those.
    assert sum(1 for _v, on in G.nodes(data="program") if on) == len(planar5.program) + 1
    assert G.graph["program"] == " ".join(m.key for m in planar5.program)


def test_edges_carry_the_transition(planar5):
    G = graph.to_networkx(planar5)
    ex = planar5.explorer
    for u, v, a, d in list(G.edges(keys=True, data=True))[:500]:
        x, k = u
        assert v == (int(ex.table.next[x, a]), k + 1)
        assert d["mode"] == planar5.explorer.model.modes[a].key and d["action"] == a
        assert d["duration"] == ex.table.at("tau", x, a) and d["cost"] == ex.table.at("cost", x, a)
        assert d["noop"] == (d["cause"] == "noop") and not d["chi"]
        if d["noop"]:
            assert v[0] == x and d["duration"] == 0.0


def test_the_result_graph_writes_as_graphml_as_it_is(planar2, tmp_path):
    # Plain str/int/float/bool attributes only: networkx's own writer takes the graph.
    G = graph.to_networkx(planar2)
    nx.write_graphml(G, tmp_path / "g.graphml")
    H = nx.read_graphml(tmp_path / "g.graphml")
    assert H.number_of_nodes() == G.number_of_nodes() and H.number_of_edges() == G.number_of_edges()


def test_learn_result_method_when_it_is_there(planar2):
    if not hasattr(LearnResult, "to_networkx"):
        pytest.skip("LearnResult.to_networkx is not added yet (mdl/learn/learner.py)")
    G, H = planar2.to_networkx(), graph.to_networkx(planar2)
    assert list(G.nodes(data=True)) == list(H.nodes(data=True)) and G.graph == H.graph
    assert [(u, v, k) for u, v, k in G.edges(keys=True)] == [(u, v, k) for u, v, k in H.edges(keys=True)]
    assert all(same(d[a], e[a]) for (*_1, d), (*_2, e) in zip(G.edges(keys=True, data=True),
                                                             H.edges(keys=True, data=True)) for a in d)


def test_chi_infinity_is_one_sink(drift):
    G = graph.to_networkx(drift)
    check_counts(G, drift)
    into = [(u, k) for u, v, k in G.in_edges(graph.CHI_NODE, keys=True)]
    assert len(into) == chi_pairs(drift) == 5  # (down, never) from each of the 5 nodes of depth < N
    assert all(G.edges[u, graph.CHI_NODE, k]["chi"] and G.edges[u, graph.CHI_NODE, k]["cause"] == "time_limit"
               for u, k in into)
    assert G.out_degree(graph.CHI_NODE) == 0 and G.nodes[graph.CHI_NODE]["chi"]
    assert G.nodes[graph.CHI_NODE]["value"] == math.inf
    # A multigraph: from x = 3 both (up, above[j]) are no-ops that end at the same node.
    parallel = [(u, v) for u, v in G.edges() if G.number_of_edges(u, v) > 1]
    assert parallel and all(G.edges[u, v, k]["noop"] for u, v in parallel for k in G[u][v])


def test_goal_nodes_end_their_program(maze45):
    G = graph.to_networkx(maze45)
    check_counts(G, maze45)
    goals = [v for v, d in G.nodes(data=True) if d["goal"] and d["depth"] > 0]
    assert goals and all(G.out_degree(v) == 0 for v in goals)
    assert program_path(G, maze45, (maze45.explorer.root, 0)) == actions(maze45)


def test_a_stopped_exploration_is_a_consistent_graph():
    result = mdl.load(PLANAR).learn(method="dp", max_states=500)
    assert result.stopped == "state_limit"
    G = graph.to_networkx(result)
    nodes = {(int(x), k) for k, ids in enumerate(result.layers.depth) for x in ids}
    assert set(G.nodes) == nodes  # every edge ends at a node of the layered graph
    assert G.number_of_edges() == graph.counts(graph.machine(result))[1]


# -- files --------------------------------------------------------------------------------


@pytest.mark.slow
def test_graphml_reads_back(run, planar5, tmp_path):
    code, out, err = run("graph", PLANAR, "--method", "dp", "-o", "m.graphml")
    assert code == 0 and out == ""
    assert "wrote m.graphml: 9748 nodes, 19410 edges" in err
    G = nx.read_graphml(tmp_path / "m.graphml", edge_key_type=int)
    assert isinstance(G, nx.MultiDiGraph)
    check_counts(G, planar5)
    node = G.nodes["n0_0"]
    assert node["state_id"] == 0 and node["goal"] is False and isinstance(node["x[1]"], float)
    assert G.graph["horizon"] == 5 and G.graph["problem"] == "planar"
    assert program_path(G, planar5, "n0_0") == actions(planar5)
    assert not list(tmp_path.glob(".m.graphml.*"))  # no temporary file left
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "m.graphml").stat().st_mode & 0o777 == 0o666 & ~umask  # as a plain open makes it


def test_json_reads_back_with_explicit_edges_keyword(run, drift, tmp_path):
    (tmp_path / "drift.mdl").write_text(DRIFT)
    code, out, err = run("graph", "drift.mdl", "--method", "dp", "--format", "json", "-q")
    assert code == 0 and err == ""
    data = json.loads(out)  # strict JSON: inf and NaN are null
    assert set(data) == {"directed", "multigraph", "graph", "nodes", "edges"}
    G = nx.node_link_graph(data, edges="edges")
    assert isinstance(G, nx.MultiDiGraph)
    check_counts(G, drift)
    assert G.nodes[graph.CHI_NODE]["value"] is None and G.nodes[graph.CHI_NODE]["x"] is None
    assert {k for _u, _v, k in G.in_edges(graph.CHI_NODE, keys=True)} == {2}


def test_streamed_files_equal_the_networkx_graph(drift):
    G = graph.to_networkx(drift)
    buf = io.StringIO()
    assert graph.write_graphml(drift, buf) == (G.number_of_nodes(), G.number_of_edges())
    H = nx.read_graphml(io.BytesIO(buf.getvalue().encode()), edge_key_type=int)
    name = {v: graph.node_id(*v) if v != graph.CHI_NODE else v for v in G}
    for v, d in G.nodes(data=True):
        assert all(same(H.nodes[name[v]][a], x) for a, x in d.items())
    for u, v, k, d in G.edges(keys=True, data=True):
        assert all(same(H.edges[name[u], name[v], k][a], x) for a, x in d.items())


def same(a, b) -> bool:
    """Equal, NaN equal to NaN."""
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))


@pytest.mark.slow
def test_streaming_keeps_memory_flat(monkeypatch):
    # Writing allocates by block, not by graph: with blocks of 512 nodes, a machine 5x larger
    # costs no more memory to write (the machine itself is the exploration's, already held).
    monkeypatch.setattr(graph, "BLOCK", 512)
    peaks = []
    for N in (4, 5):
        m = graph.machine(mdl.load(PLANAR).learn(horizon=N, method="dp"))
        for write in (graph.write_graphml, graph.write_json):
            tracemalloc.start()
            write(m, _Null())
            peaks.append(tracemalloc.get_traced_memory()[1])
            tracemalloc.stop()
    assert max(peaks) < 2e6
    assert max(peaks[2:]) < 1.5 * max(peaks[:2])


class _Null(io.TextIOBase):
    def write(self, s: str) -> int:
        return len(s)


# -- DOT ----------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # pydot's parser on newer pyparsing
def test_dot_of_planar_at_n2_is_the_golden_file(planar2):
    text = dot.to_dot(planar2)
    assert text == GOLDEN.read_text(encoding="utf-8")
    (drawn,) = pydot.graph_from_dot_data(text)
    nodes = [n for sub in drawn.get_subgraphs() for n in sub.get_nodes() if n.get_name() not in ("node", "graph")]
    assert len(nodes) == planar2.states == 71
    assert len(drawn.get_edges()) == planar2.pairs == 110
    # Modes between the same two nodes share one label, on the first of their edges.
    assert 'xlabel="(k1, xi1[1..2])"' in text


@pytest.mark.slow
def test_dot_highlights_the_learned_program(maze45):
    text = dot.to_dot(maze45)
    red = re.findall(r"^  (\S+) -> (\S+) \[xlabel=\"([^\"]+)\".*penwidth=2\.4", text, flags=re.MULTILINE)
    assert [label for _u, _v, label in red] == [m.key for m in maze45.program]
    assert all(red[i][1] == red[i + 1][0] for i in range(len(red) - 1))
    assert red[0][0] == f"n{maze45.explorer.root}_0"
    assert "palegreen" in text  # the goal nodes


def test_dot_refuses_a_machine_too_large_to_draw(planar5, run):
    with pytest.raises(mdl.MdlError, match=r"9748 nodes.*-N.*graphml"):
        dot.to_dot(planar5)
    code, _out, err = run("graph", PLANAR, "--method", "dp", "-o", "big.dot")
    assert code == 1 and "9748 nodes" in err and "--format graphml" in err
    assert not list(Path(".").iterdir())


def test_dot_is_drawn_by_graphviz_when_it_is_there(run, tmp_path):
    if shutil.which("dot") is None:
        pytest.skip("Graphviz's dot is not installed (apt-get install graphviz)")
    code, out, err = run("graph", PLANAR, "-N", "2", "-o", "m.png")
    assert code == 0 and out == "", err
    assert (tmp_path / "m.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    code, out, err = run("graph", PLANAR, "-N", "2", "-o", "m.svg")
    assert code == 0 and out == "" and "<svg" in (tmp_path / "m.svg").read_text()


def test_a_clear_message_without_graphviz(run, monkeypatch, tmp_path):
    monkeypatch.setattr(graph_cmd_module.shutil, "which", lambda name: None)
    code, out, err = run("graph", PLANAR, "-N", "2", "-o", "m.png")
    assert code == 3 and out == ""
    assert "Graphviz's dot program is not installed" in err and "-o m.dot" in err
    assert not list(tmp_path.iterdir())
    code, out, err = run("graph", PLANAR, "-N", "2", "-o", "m.dot")
    assert code == 0 and out == "" and (tmp_path / "m.dot").read_text().startswith("// mdl graph: planar, N = 2")


def test_command_line_usage(run, tmp_path):
    code, out, err = run("graph", PLANAR, "-N", "2")
    assert code == 0 and out.startswith("// mdl graph: planar") and "dot on stdout: 71 nodes, 110 edges" in err
    code, out, err = run("graph", PLANAR, "-N", "2", "--format", "graphml", "-o", "m.png")
    assert code == 2 and "cannot be drawn" in err
    code, out, err = run("graph", PLANAR, "-N", "2", "-o", str(tmp_path / "missing" / "m.dot"))
    assert code == 2 and "missing" in err and "does not exist" in err  # refused before exploring
    code, out, err = run("graph", "nope.mdl")
    assert code == 1 and "nope.mdl" in err
    code, out, err = run("graph", PLANAR, "--method", "dp", "--max-states", "300", "-o", "part.graphml")
    assert code == 3 and "incomplete" in err and (tmp_path / "part.graphml").exists()


def test_files_are_written_as_an_editor_would(run, tmp_path):
    # A link is followed, an existing file keeps its permissions, a device is refused.
    (tmp_path / "real.graphml").write_text("old")
    (tmp_path / "real.graphml").chmod(0o640)
    (tmp_path / "link.graphml").symlink_to("real.graphml")
    code, _out, err = run("graph", PLANAR, "-N", "2", "-o", "link.graphml")
    assert code == 0, err
    assert (tmp_path / "link.graphml").is_symlink() and (tmp_path / "real.graphml").read_text().startswith("<?xml")
    assert (tmp_path / "real.graphml").stat().st_mode & 0o777 == 0o640
    code, _out, err = run("graph", PLANAR, "-N", "2", "--format", "json", "-o", os.devnull)
    assert code == 2 and "not a regular file" in err
    assert Path(os.devnull).exists() and not Path(os.devnull).is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.graphml", "real.graphml"]

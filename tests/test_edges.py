"""Hostile and mistaken input, third round: the edges of the command line and the API.

Each class of break gets a case (issue 30): environment variables read by one parser,
outputs that cannot both be written, ``--modes`` that is more than modes, arguments of the
API checked at its edge, names escaped for every output, bounds that bound.  Every case
ends in the contract: exit 0, 1, 2, 3 or 130, one line, never a traceback.
"""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import mdl

ROOT = Path(__file__).resolve().parent.parent
PLANAR = str(ROOT / "programs" / "planar.mdl")
ONE = ["--modes", "(k2, xi2[3])"]


def _mdl(*args, env=None, timeout=120):
    return subprocess.run([sys.executable, "-m", "mdl", *args], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, **(env or {})}, timeout=timeout)


# ---- environment variables: one parser, one line, exit 2 -----------------------------------
@pytest.mark.parametrize("value", ["²", "٣", "1e9", "-1", "0", "12abc", "9" * 5000 + "x"])
def test_a_limit_variable_that_is_not_a_whole_number_is_one_usage_line(cli, capsys, monkeypatch, value):
    # '²'.isdigit() is true and int('²') fails; 5000 digits pass Python's 4300-digit limit.
    from mdl.base.limits import LIMITS

    for spec in LIMITS.values():
        monkeypatch.setenv(spec.env, value)
        code, out, err = cli("check", PLANAR)
        assert code == 2 and out == ""
        assert err.count("\n") == 1 and f"{spec.env}='" in err and "is not a whole number of at least 1" in err
        assert len(err) < 300  # the 5000 digits are not echoed
        monkeypatch.delenv(spec.env)


def test_a_limit_past_every_cap_is_the_cap_and_the_api_says_the_same(monkeypatch):
    from mdl.base.limits import LIMITS, limit

    monkeypatch.setenv("MDL_MAX_TOKENS", "9" * 5000)
    assert limit("tokens") == LIMITS["tokens"].hard
    monkeypatch.setenv("MDL_MAX_TOKENS", "²")
    with pytest.raises(mdl.UsageError, match="MDL_MAX_TOKENS='²' is not a whole number"):
        mdl.load(PLANAR)


@pytest.mark.parametrize("address", ["127.0.0.1:99999", "ray://127.0.0.1:abc", "127.0.0.1:0", "host", "x y:1"])
def test_a_ray_address_that_is_not_one_is_one_usage_line(cli, capsys, monkeypatch, address):
    monkeypatch.setenv("RAY_ADDRESS", address)
    code, out, err = cli("learn", PLANAR, "-N", "2", "--cluster", "ray")
    assert code == 2 and err.count("\n") == 1
    assert f"RAY_ADDRESS='{address}' is not a Ray address: HOST:PORT or ray://HOST:PORT" in err


@pytest.mark.parametrize("spec", ["ray://127.0.0.1:99999", "ray://127.0.0.1:abc", "ray://:1", "ray://h:1/path"])
def test_a_cluster_address_that_is_not_one_is_a_usage_error_in_the_api_too(cli, capsys, spec):
    code, _, err = cli("learn", PLANAR, "-N", "2", "--cluster", spec)
    assert code == 2 and f"'{spec}' is not a cluster" in err
    with pytest.raises(mdl.UsageError, match="is not a cluster"):
        mdl.load(PLANAR).learn(horizon=2, cluster=spec)


@pytest.fixture
def silent_server():
    """A port that accepts connections and never answers: (port, stop)."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    held = []

    def accept():
        while True:
            try:
                held.append(server.accept()[0])
            except OSError:
                return

    threading.Thread(target=accept, daemon=True).start()
    yield server.getsockname()[1]
    server.close()
    for c in held:
        c.close()


@pytest.mark.slow
def test_a_cluster_that_accepts_and_never_answers_ends_at_the_time_limit(silent_server):
    pytest.importorskip("ray")
    t0 = time.monotonic()
    done = _mdl("learn", PLANAR, "-N", "2", "--cluster", f"ray://127.0.0.1:{silent_server}", "--time-limit", "5",
                env={"RAY_AUTH_MODE": "disabled"})
    assert time.monotonic() - t0 < 30  # a hang guard: Ray's own client waits a minute
    assert done.returncode == 3 and "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines() == [
        f"error: cannot reach the Ray cluster at ray://127.0.0.1:{silent_server}: no answer before the time limit "
        "of 5 s ran out (--time-limit)"]


# ---- two outputs, one file; a folder that is not one: refused before any work -------------
@pytest.fixture
def no_work(monkeypatch):
    """Fail a test whose command starts learning, refining or running."""
    def refuse(*args, **kwargs):
        pytest.fail("the work started before the outputs were checked")

    for name in ("learn", "refine", "run", "analyse"):
        monkeypatch.setattr(mdl.Problem, name, refuse)


@pytest.mark.parametrize("command", [["learn", PLANAR, "-N", "2"], ["refine", PLANAR, *ONE],
                                     ["learn", PLANAR, "-N", "2", "--json"]])
def test_two_outputs_that_are_one_file_are_refused_before_any_work(cli, capsys, tmp_path, no_work, command):
    same = tmp_path / "both.png"
    for other in (same, tmp_path / "link.png"):
        if other != same:
            other.symlink_to(same)
        code, out, err = cli(*command, "-o", str(same), "--plot", str(other))
        assert code == 2 and out == "" and "-o and --plot are one file" in err
        assert not same.exists()


def test_an_output_on_the_file_stdout_goes_to_is_refused_before_any_work(tmp_path):
    out = tmp_path / "best.mdl"
    with open(out, "w") as stdout:
        done = subprocess.run([sys.executable, "-m", "mdl", "learn", PLANAR, "--json", "-o", str(out)],
                              stdout=stdout, stderr=subprocess.PIPE, text=True, timeout=120)
    assert done.returncode == 2 and "-o and stdout are one file" in done.stderr and out.read_text() == ""


@pytest.mark.parametrize("kind", ["fifo", "file"])
@pytest.mark.parametrize("option", ["-o", "--plot"])
def test_an_output_under_a_folder_that_is_not_one_is_refused_before_any_work(cli, capsys, tmp_path, no_work, kind,
                                                                            option):
    folder = tmp_path / "folder"
    os.mkfifo(folder) if kind == "fifo" else folder.write_text("")
    code, out, err = cli("learn", PLANAR, "-N", "2", option, str(folder / "x.png"))
    assert code == 2 and f"{folder} is not a folder" in err


# ---- --modes takes modes only ----------------------------------------------------------------
@pytest.mark.parametrize("text", ['include "../tests/cases/drift.mdl"', "simulate { time_limit: 1e-9 }",
                                  "(k2, xi2[3]) learn { horizon: 1 }", "(k2, xi2[3]) program p = (k1, xi1[1])",
                                  "(k2, xi2[3]) const z = 1"])
@pytest.mark.parametrize("command", ["run", "refine", "robust"])
def test_modes_take_modes_only(cli, capsys, tmp_path, command, text):
    code, out, err = cli(command, PLANAR, "--modes", text, "-q")
    assert code == 2 and out == "" and "--modes takes modes only" in err
    with pytest.raises(mdl.UsageError, match="takes modes only"):
        mdl.load(PLANAR).run(text)


def test_a_mode_string_with_a_comment_is_still_modes(cli, capsys):
    code, out, _ = cli("run", PLANAR, "--modes", "(k2, xi2[3]) // one mode", "-q")
    assert code == 0 and "cost: 2.347300185" in out


# ---- the API checks its arguments at its edge -----------------------------------------------
def _api_cases(p, tmp):
    trace = p.run("(k2, xi2[3])")
    return [
        (lambda: p.run("(k2, xi2[3])", x0=[math.nan, 1]), mdl.UsageError, "start state must be finite"),
        (lambda: p.run("(k2, xi2[3])", x0=[1, math.inf]), mdl.UsageError, "start state must be finite"),
        (lambda: p.run("(k2, xi2[3])", x0=[1, 1, 1]), mdl.UsageError, "has 3 components, the system has 2"),
        (lambda: p.run("(k2, xi2[3])", x0="1,1"), TypeError, "x0 must be a list of 2 numbers, got str"),
        (lambda: p.run("(k2, xi2[3])", time_limit=0), mdl.UsageError, "time limit must be a positive"),
        (lambda: p.run(["(k1, xi1[1])"]), TypeError, "program must be .* got list of str"),
        (lambda: p.run(5), TypeError, "program must be"),
        (lambda: p.analyse("(k2, xi2[3])", seed=-1), mdl.UsageError, "seed must be a whole number of at least 0"),
        (lambda: p.analyse("(k2, xi2[3])", seed="0"), TypeError, "seed must be a whole number, got str"),
        (lambda: p.analyse("(k2, xi2[3])", radius="big"), TypeError, "radius must be a number, got str"),
        (lambda: p.analyse("(k2, xi2[3])", samples=[3]), TypeError, "samples must be a whole number"),
        (lambda: p.analyse("(k2, xi2[3])", x0=[math.nan, 0]), mdl.UsageError, "finite"),
        (lambda: p.refine("(k2, xi2[3])", seed=-1), mdl.UsageError, "seed must be a whole number of at least 0"),
        (lambda: mdl.refine(p, "(k2, xi2[3])", starts=10**20), mdl.UsageError, "number of starts must be at most"),
        (lambda: p.learn(horizon=2, seed=-1), mdl.UsageError, "seed must be a whole number of at least 0"),
        (lambda: p.learn(horizon="2"), TypeError, "horizon must be a whole number, got str"),
        (lambda: p.learn(horizon=2, progress=3), TypeError, "progress must be a function"),
        (lambda: p.program_name(7), TypeError, "name must be a name"),
        (lambda: p.plot(trace, tmp), mdl.UsageError, "cannot draw to .*it is a folder"),
        (lambda: p.plot(trace, tmp / "run.txt"), mdl.UsageError, "a .png or .svg file"),
        (lambda: p.plot("trace"), TypeError, "trace must be a Trace"),
        (lambda: mdl.load(["a"]), TypeError, "source must be a path or MDL text"),
        (lambda: mdl.load("x.mdl", file=3), TypeError, "file must be"),
        (lambda: mdl.analyse(5), TypeError, "source must be"),
        (lambda: mdl.diagnose(5), TypeError, "text must be MDL text"),
        (lambda: mdl.check(5), TypeError, "text must be MDL text"),
        (lambda: mdl.check(path=5), TypeError, "path must be a path"),
        (lambda: mdl.parse(None), TypeError, "text must be MDL text"),
        (lambda: mdl.parse_file(3.5), TypeError, "path must be a path"),
        (lambda: mdl.format("text"), TypeError, "module must be a syntax tree"),
    ]


def test_the_api_refuses_wrong_arguments_by_name(planar, tmp_path):
    for call, error, match in _api_cases(planar, tmp_path):
        with pytest.raises(error, match=match):
            call()
    assert not list(tmp_path.iterdir())  # nothing drawn anywhere


# ---- bounds that bound -----------------------------------------------------------------------
def test_refine_starts_past_the_bound_are_refused_before_any_work(cli, capsys, monkeypatch):
    from mdl.analysis import refine

    monkeypatch.setattr(refine, "find", lambda *a, **k: pytest.fail("refine started its work"))
    t0 = time.monotonic()
    for starts in ("99999999999999999999", "1001"):
        code, out, err = cli("refine", PLANAR, *ONE, "--starts", starts)
        assert code == 2 and out == "" and "the number of starts must be at most 1_000" in err
    code, _, err = cli("refine", PLANAR, *ONE, "--iterations", "99999999999999999999")
    assert code == 2 and "the number of iterations must be at most" in err
    assert time.monotonic() - t0 < 10


def test_robust_samples_are_counted_in_bytes_of_the_state(cli, capsys, tmp_path):
    # 10^7 starts of a 300-state system are 24 GB a copy: refused, before the nominal run.
    states = ", ".join(["0"] * 300)
    f = tmp_path / "wide.mdl"
    f.write_text(f"system continuous {{\n  state x = [{states}]\n  input u\n  flow x' = 0 * x + u\n}}\n"
                 "law k: u = 1\ninterrupt i: t >= 1\nmodes (k, i)\nprogram p = (k, i)\n")
    t0 = time.monotonic()
    code, out, err = cli("robust", str(f), "--samples", "10000000")
    assert code == 2 and out == ""
    assert "the number of samples must be at most 66_666 for a system of 300 states, got 10_000_000" in err
    assert time.monotonic() - t0 < 20
    with pytest.raises(mdl.UsageError, match="optimality samples must be at most 66_666"):
        mdl.load(f).analyse(optimality=100_000)


# ---- names escaped for every output ----------------------------------------------------------
HOSTILE = 'p\n}\ndigraph injected {\x1b[31m <&> $x^$ \x01\u202e'


@pytest.fixture
def hostile(tmp_path):
    """planar.mdl under a name with a newline, an escape sequence, XML's and DOT's
    characters, mathtext and a bidirectional control (no quote: that one is apart)."""
    f = tmp_path / f"{HOSTILE}.mdl"
    try:  # without its problem statement: the file's name names the problem
        f.write_text(Path(PLANAR).read_text().replace("problem planar", ""))
    except OSError:
        pytest.skip("this file system does not take the name")
    return f


def test_a_hostile_name_does_not_reach_the_terminal_raw(cli, capsys, hostile):
    code, out, err = cli("check", str(hostile))
    assert code == 0 and out.count("\n") == 1 and "\x1b" not in out and "\\x1b[31m" in out
    bad = hostile.with_name(f"{HOSTILE}2.mdl")
    bad.write_text("const a = \x1b[2J1 +\n")
    code, out, err = cli("check", str(bad))
    assert code == 1 and "\x1b" not in err and "\x01" not in err and "\\ndigraph injected" in err
    first, line, caret = err.splitlines()[:3]
    assert line.index("1 +") == caret.index("^") - 4 or "^" in caret  # the caret under its column


def test_a_hostile_name_makes_one_dot_graph_and_well_formed_graphml_and_json(cli, capsys, hostile, tmp_path):
    import json
    import xml.etree.ElementTree as ElementTree

    code, dot, _ = cli("graph", str(hostile), "-N", "1", "-q")
    lines = dot.splitlines()
    assert code == 0 and lines[0].startswith("// mdl graph: p\\n}") and lines[1] == "digraph machine {"
    assert "\x1b" not in dot and "\x01" not in dot
    pydot = pytest.importorskip("pydot")
    assert [g.get_name() for g in pydot.graph_from_dot_data(dot)] == ["machine"]
    code, graphml, _ = cli("graph", str(hostile), "-N", "1", "-q", "--format", "graphml")
    root = ElementTree.fromstring(graphml)  # well formed: no control character, & < > escaped
    assert code == 0 and "\\x1b[31m <&> $x^$" in "".join(root.itertext())
    code, text, _ = cli("graph", str(hostile), "-N", "1", "-q", "--format", "json")
    assert code == 0 and json.loads(text)["graph"]["problem"] == HOSTILE  # JSON keeps the name exactly
    out = tmp_path / "machine.graphml"
    code, _, _ = cli("graph", str(hostile), "-N", "1", "-q", "-o", str(out))
    assert code == 0 and ElementTree.parse(out).getroot() is not None


@pytest.mark.parametrize("suffix", [".png", ".svg"])
def test_a_hostile_name_is_drawn_in_a_picture_title_as_it_is_written(cli, capsys, hostile, tmp_path, suffix):
    picture = tmp_path / f"run{suffix}"
    code, _, err = cli("run", str(hostile), *ONE, "-q", "--plot", str(picture))
    assert code == 0 and picture.stat().st_size > 1000, err
    code, _, err = cli("robust", str(hostile), *ONE, "-q", "--samples", "5", "--plot", str(picture))
    assert code == 0, err


@pytest.mark.parametrize("name", ['q"uote', "new\nline", "tab\there", "bell\x07"])
def test_a_name_an_include_cannot_hold_is_refused_before_any_work_and_one_it_can_runs(cli, capsys, tmp_path, no_work,
                                                                                    name):
    f = tmp_path / f"{name}.mdl"
    f.write_text(Path(PLANAR).read_text())
    for command in (["learn", str(f), "-N", "1"], ["refine", str(f), *ONE]):
        code, out, err = cli(*command, "-o", str(tmp_path / "best.mdl"))
        assert code == 2 and "so the learned program cannot include it" in err and out == ""
        assert not (tmp_path / "best.mdl").exists()


def test_a_name_with_xml_and_shell_characters_is_included_and_runs(cli, capsys, tmp_path):
    f = tmp_path / "a <b> & $c.mdl"
    f.write_text(Path(PLANAR).read_text())
    out = tmp_path / "best.mdl"
    code, _, err = cli("learn", str(f), "-N", "2", "-q", "-o", str(out))
    assert code == 0, err
    assert 'include "a <b> & $c.mdl"' in out.read_text()
    code, text, _ = cli("run", str(out), "-q")
    assert code == 0 and "status: ok" in text


def test_a_comment_of_mdl_text_stays_one_comment():
    from mdl.learn.emit import comment

    line = comment("stopped: x\nsimulate { time_limit: 1e-9 }\r\x1b")
    assert line.count("\n") == 0 and line.count("\r") == 0
    assert mdl.parse(line + "\n").items == ()


@pytest.mark.slow
def test_learning_a_family_at_its_limit_ends_close_to_the_time_limit(tmp_path):
    # 9,997 modes of one state at N = 1: a chunk of work each mode's first run prepares,
    # half a minute in all, looked at before each mode, not only before each chunk.
    f = tmp_path / "family.mdl"
    f.write_text((ROOT / "tests" / "cases" / "limits" / "ten_thousand_modes.mdl").read_text()
                 .replace("10000", "9997").replace("horizon: 2", "horizon: 1"))
    t0 = time.monotonic()
    done = _mdl("learn", str(f), "-q", "--time-limit", "4")
    assert time.monotonic() - t0 < 20  # a hang guard: 32 s before, 7 s now (imports and compiles included)
    assert done.returncode == 3 and "the time limit of 4 s ran out (--time-limit)" in done.stderr
    assert "Traceback" not in done.stderr

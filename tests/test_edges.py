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
from mdl.ui.cli import main

ROOT = Path(__file__).resolve().parent.parent
PLANAR = str(ROOT / "programs" / "planar.mdl")
ONE = ["--modes", "(k2, xi2[3])"]


def cli(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return code, out, err


def _mdl(*args, env=None, timeout=120):
    return subprocess.run([sys.executable, "-m", "mdl", *args], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, **(env or {})}, timeout=timeout)


# ---- environment variables: one parser, one line, exit 2 -----------------------------------
@pytest.mark.parametrize("value", ["²", "٣", "1e9", "-1", "0", "12abc", "9" * 5000 + "x"])
def test_a_limit_variable_that_is_not_a_whole_number_is_one_usage_line(capsys, monkeypatch, value):
    # '²'.isdigit() is true and int('²') fails; 5000 digits pass Python's 4300-digit limit.
    from mdl.base.limits import LIMITS

    for spec in LIMITS.values():
        monkeypatch.setenv(spec.env, value)
        code, out, err = cli(capsys, "check", PLANAR)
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
def test_a_ray_address_that_is_not_one_is_one_usage_line(capsys, monkeypatch, address):
    monkeypatch.setenv("RAY_ADDRESS", address)
    code, out, err = cli(capsys, "learn", PLANAR, "-N", "2", "--cluster", "ray")
    assert code == 2 and err.count("\n") == 1
    assert f"RAY_ADDRESS='{address}' is not a Ray address: HOST:PORT or ray://HOST:PORT" in err


@pytest.mark.parametrize("spec", ["ray://127.0.0.1:99999", "ray://127.0.0.1:abc", "ray://:1", "ray://h:1/path"])
def test_a_cluster_address_that_is_not_one_is_a_usage_error_in_the_api_too(capsys, spec):
    code, _, err = cli(capsys, "learn", PLANAR, "-N", "2", "--cluster", spec)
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
    assert time.monotonic() - t0 < 12  # Ray's own client waits a minute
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
def test_two_outputs_that_are_one_file_are_refused_before_any_work(capsys, tmp_path, no_work, command):
    same = tmp_path / "both.png"
    for other in (same, tmp_path / "link.png"):
        if other != same:
            other.symlink_to(same)
        code, out, err = cli(capsys, *command, "-o", str(same), "--plot", str(other))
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
def test_an_output_under_a_folder_that_is_not_one_is_refused_before_any_work(capsys, tmp_path, no_work, kind,
                                                                            option):
    folder = tmp_path / "folder"
    os.mkfifo(folder) if kind == "fifo" else folder.write_text("")
    code, out, err = cli(capsys, "learn", PLANAR, "-N", "2", option, str(folder / "x.png"))
    assert code == 2 and f"{folder} is not a folder" in err


# ---- --modes takes modes only ----------------------------------------------------------------
@pytest.mark.parametrize("text", ['include "../tests/cases/drift.mdl"', "simulate { time_limit: 1e-9 }",
                                  "(k2, xi2[3]) learn { horizon: 1 }", "(k2, xi2[3]) program p = (k1, xi1[1])",
                                  "(k2, xi2[3]) const z = 1"])
@pytest.mark.parametrize("command", ["run", "refine", "robust"])
def test_modes_take_modes_only(capsys, tmp_path, command, text):
    code, out, err = cli(capsys, command, PLANAR, "--modes", text, "-q")
    assert code == 2 and out == "" and "--modes takes modes only" in err
    with pytest.raises(mdl.UsageError, match="takes modes only"):
        mdl.load(PLANAR).run(text)


def test_a_mode_string_with_a_comment_is_still_modes(capsys):
    code, out, _ = cli(capsys, "run", PLANAR, "--modes", "(k2, xi2[3]) // one mode", "-q")
    assert code == 0 and "cost: 2.347300185" in out

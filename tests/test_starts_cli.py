"""``mdl learn --starts`` and ``mdl robust --starts`` (mdl/ui/cli.py, mdl/learn/emit.py):
the header, JSON keys, the learned text running as it is, and errors with their exit codes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import mdl

PROGRAMS = Path(__file__).resolve().parent.parent / "programs"
PLANAR = str(PROGRAMS / "planar.mdl")
BOX = "box([0.997, 0.997], [1.003, 1.003], 12)"


@pytest.fixture(autouse=True)
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_learn_over_starts_says_what_robustness_bought(cli, capsys):
    code, out, err = cli("learn", PLANAR, "--method", "dp", "--starts", BOX, "-o", "robust.mdl")
    assert code == 0, err
    text = Path("robust.mdl").read_text()
    assert f"// over 12 starts ({BOX}), objective mean: " in text
    assert "// the single-start optimum (k2, xi2[3]) (k1, xi1[3]) (k2, xi2[1]) (k1, xi1[4]) (k2, xi2[5]) gives" in text
    assert "mean over 12 starts" in err and "the single-start optimum gives" in err
    # The text runs as it is, from x0, to the cost its header gives from x0.
    code, out, err = cli("run", "robust.mdl", "--json")
    assert code == 0
    from_x0 = json.loads(out)["cost"]
    assert f"from x0: {mdl.base.numbers.short(from_x0, 12)}" in text


def test_learn_json_has_the_start_set_keys(cli, capsys):
    code, out, _ = cli("learn", PLANAR, "--method", "dp", "--starts", BOX, "--objective", "max", "--json")
    assert code == 0
    r = json.loads(out)
    assert r["objective"] == "max" and r["starts"] == 12 and len(r["costs_per_start"]) == 12
    assert r["cost"] == max(r["costs_per_start"])
    assert r["nominal"]["program"] == ["(k2, xi2[3])", "(k1, xi1[3])", "(k2, xi2[1])", "(k1, xi1[4])", "(k2, xi2[5])"]
    assert r["cost"] <= r["nominal"]["cost"]
    # Each start's cost is what `mdl run --x0` gives from it.
    points = mdl.load(PLANAR).start_set(BOX).resolve(0)
    for x, c in zip(points[:3], r["costs_per_start"]):
        code, out, _ = cli("run", PLANAR, "--modes", " ".join(r["program"]), "--x0",
                            ",".join(repr(float(v)) for v in x), "--json")
        assert json.loads(out)["cost"] == c


def test_learn_json_without_starts_keeps_its_keys(cli, capsys):
    code, out, _ = cli("learn", PLANAR, "-N", "2", "--json")
    assert code == 0 and "objective" not in json.loads(out) and "costs_per_start" not in json.loads(out)


@pytest.mark.parametrize("value, message", [
    ("[[1, 1], [2]]", "--starts:1:10: error: start 2 must be a state of 2 components, got 1 component"),
    ("box([1, 1], [0, 0], 3)", "--starts:1:1: error: the box is empty"),
    ("[[1, 1]] } simulate { time_limit: 1e-9", "--starts:1:"),
])
def test_a_bad_start_set_is_a_usage_error_with_its_caret(cli, capsys, value, message):
    code, out, err = cli("learn", PLANAR, "--starts", value)
    assert code == 2 and out == ""
    assert message in err and "^" in err


def test_an_objective_without_starts_is_a_usage_error(cli, capsys):
    code, _, err = cli("learn", PLANAR, "--objective", "max")
    assert code == 2 and "give the starts too" in err


def test_robust_over_starts_compares_programs(cli, capsys):
    code, out, _ = cli("robust", PLANAR, "--modes", "(k2, xi2[3]) (k1, xi1[3])", "--starts", BOX)
    assert code == 0
    lines = out.splitlines()
    assert lines[0] == "program: (k2, xi2[3]) (k1, xi1[3])"
    assert lines[1] == "starts: 12"
    assert lines[2].startswith("cost over the starts: mean ") and lines[3].startswith("quantiles: 5% ")
    assert lines[4] == "chi-infinity: 0 of 12"
    assert len(lines) == 5 + 1 + 12  # the table of the starts
    code, out, _ = cli("robust", PLANAR, "--modes", "(k2, xi2[3]) (k1, xi1[3])", "--starts", BOX, "--json")
    r = json.loads(out)
    costs = [s["cost"] for s in r["per_start"]]
    assert r["mean"] == pytest.approx(np.mean(costs), rel=1e-15) and r["max"] == max(costs)
    assert r["quantiles"]["0.5"] == pytest.approx(np.median(costs), rel=1e-15)


def test_robust_over_the_file_s_starts_counts_chi_infinity(cli, capsys, tmp_path):
    text = Path(PLANAR).read_text().replace("learn {", "learn { starts: [[1, 1], [0.5, -10], [0.1, 0.1]] ", 1)
    Path("p.mdl").write_text(text)
    # Under k1, x1' = x1 + 0.1 x2: from (1, 1) x1 grows and never meets xi2[1]'s level
    # x1^2 < M delta (chi-infinity, diverged); from (0.5, -10) it falls through it; from
    # (0.1, 0.1) the level already holds (a no-op).
    code, out, _ = cli("robust", "p.mdl", "--modes", "(k1, xi2[1])", "--starts", "file", "--json")
    assert code == 0
    r = json.loads(out)
    assert r["starts"] == 3 and r["chi_infinity"] == 1 and r["chi_causes"] == {"diverged": 1}
    assert [s["end"] for s in r["per_start"]] == ["diverged", "end", "end"]
    assert r["mean"] is None and r["max"] is None  # inf: JSON has none
    assert r["finite"] == 2 and r["quantiles"]["0.5"] == pytest.approx((10.012492197250394 + 0.1414213562373095) / 2)
    code, out, _ = cli("robust", "p.mdl", "--modes", "(k1, xi2[1])", "--starts", "file")
    assert "chi-infinity: 1 of 3 (1 diverged)" in out and "(of the 2 finite)" in out


@pytest.mark.parametrize("extra", [["--samples", "5"], ["--radius", "0.01"], ["--x0", "1,1"], ["--optimality", "2"]])
def test_appendix_a_s_options_with_starts_are_a_usage_error(cli, capsys, extra):
    code, out, err = cli("robust", PLANAR, "--modes", "(k2, xi2[3])", "--starts", BOX, *extra)
    assert code == 2 and out == "" and "with --starts the program runs from every start" in err

"""``mdl robust``: the command around mdl/analysis/robust.py (exit codes, JSON, plot, messages)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mdl.ui.cli import main

PLANAR = str(Path(__file__).resolve().parent.parent / "programs" / "planar.mdl")
MODES = "(k2, xi2[3]) (k1, xi1[3]) (k2, xi2[1])"


def test_json_has_the_documented_keys_and_a_square_sensitivity(cli, capsys):
    code, out, _ = cli("robust", PLANAR, "--modes", MODES, "--json", "--samples", "40", "--radius", "1e-4")
    assert code == 0
    record = json.loads(out)
    for key in ("sensitivity", "margins", "monte_carlo", "warnings"):
        assert key in record
    S = record["sensitivity"]
    assert len(S) == 2 and all(len(row) == 2 for row in S)
    assert len(record["margins"]) == 3  # one per switch
    # the final state lies on the surface x1^2 = 0.75 of the last interrupt: x1 is pinned
    assert abs(S[0][0]) < 1e-6 and abs(S[0][1]) < 1e-6


def test_text_summary_and_plot(cli, capsys, tmp_path):
    png = tmp_path / "robust.png"
    code, out, err = cli("robust", PLANAR, "--modes", MODES, "--samples", "20", "--plot", str(png))
    assert code == 0
    assert out.startswith("status: ok")
    assert "sensitivity dx_f/dx0:" in out
    assert png.stat().st_size > 1000


@pytest.mark.parametrize("args, message", [
    (("--radius", "0"), "radius"),
    (("--radius", "-1"), "radius"),
    (("--radius", "nan"), "radius"),
])
def test_degenerate_radius_is_a_usage_error(cli, capsys, args, message):
    code, out, err = cli("robust", PLANAR, "--modes", MODES, *args)
    assert code == 2 and out == ""
    assert message in err and "Traceback" not in err


def test_a_program_ending_in_chi_infinity_is_refused(capsys):
    code = main(["robust", PLANAR, "--modes", "(k1, xi2[1])"])
    _, err = capsys.readouterr()
    assert code == 3
    assert "chi" in err.lower() and "Traceback" not in err


def test_the_docs_document_every_key_of_the_robust_record(capsys):
    import re

    page = (Path(__file__).resolve().parent.parent / "docs" / "commands.md").read_text(encoding="utf-8")
    table = page.split("`mdl robust --json` prints one object:", 1)[1].split("\n\n", 2)[1]
    rows = {}
    for line in table.splitlines()[2:]:
        key, what = line.strip("|").split("|", 1)
        for k in re.findall(r"`(\w+)`", key):
            rows[k] = what
    program = Path(__file__).resolve().parent.parent / "programs" / "planar.mdl"
    assert main(["robust", str(program), "--modes", "(k2, xi2[3]) (k1, xi1[3])", "--samples", "4",
                 "--optimality", "1", "--json", "-q"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert set(record) == set(rows)
    for part in ("monte_carlo", "optimality"):
        documented = set(re.findall(r"`(\w+)`", rows[part])) - {"null", "ball", "ok", "not_optimal"}
        assert set(record[part]) == documented, part
    documented = set(re.findall(r"`(\w+)`", rows["margins"])) - {"interrupt", "noop", "null"}
    assert set(record["margins"][0]) == documented


def test_a_no_op_has_no_rate_and_no_margin_to_print(capsys):
    """A no-op is no switch: its L_f g and margin are '-', not 'nan'."""
    from mdl.ui.cli import main

    code = main(["robust", str(Path(__file__).resolve().parent.parent / "programs" / "planar.mdl"),
                 "--modes", "(k1, xi1[3]) (k1, xi1[1])", "--samples", "0"])
    out = capsys.readouterr().out
    assert code == 0 and "nan" not in out
    row = next(line for line in out.splitlines() if line.strip().startswith("2 "))
    assert row.split()[4:6] == ["-", "-"] and row.endswith("(no-op)")  # switch, mode (2 words), tau, ..., margin

"""mdl check, mdl fmt and mdl lsp on the command line: every error and the warnings, stdin,
and a clear word when the server's extra is missing.  Exit code, stdout and stderr apart."""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

from mdl.ui.cli import main

ROOT = Path(__file__).resolve().parent.parent
PLANAR = ROOT / "programs" / "planar.mdl"

THREE_ERRORS = """system continuous {
  state x = [1, 1]
  input u[2]
  flow x' = u
}
law k1: u = x ** 2
law k2: u = -y
interrupt xi: norm(x) < 0.1
modes (k1, xi), (k2, xi)
modes (k2, nope)
cost { terminal: norm(x) }
"""


def run(capsys, monkeypatch, args, stdin: bytes | None = None):
    if stdin is not None:
        monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(stdin), encoding="utf-8"))
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_check_reports_every_error_in_one_pass(capsys, monkeypatch, tmp_path):
    path = tmp_path / "three.mdl"
    path.write_text(THREE_ERRORS)
    code, out, err = run(capsys, monkeypatch, ["check", str(path)])
    assert code == 1 and out == ""
    heads = [line for line in err.splitlines() if line.startswith(str(path))]
    assert [h.split(": error: ")[0].removeprefix(f"{path}:") for h in heads] == ["6:15", "7:14", "10:12"], err
    assert "power is written `^`" in heads[0] and "undefined name 'y'" in heads[1]
    assert "undefined interrupt 'nope'" in heads[2]
    # k1 was left out with its syntax error: its use in `modes` is not reported again
    assert "k1" not in err.split("\n", 3)[-1]


def test_check_prints_warnings_and_passes(capsys, monkeypatch, tmp_path):
    path = tmp_path / "nocost.mdl"
    path.write_text(THREE_ERRORS.replace("x ** 2", "x").replace("-y", "-x").replace("modes (k2, nope)\n", "")
                    .replace("cost { terminal: norm(x) }\n", ""))
    code, out, err = run(capsys, monkeypatch, ["check", str(path)])
    assert code == 0 and out.startswith(f"{path}: ok:")
    assert f"{path}:9:1: warning: no 'cost' block" in err


def test_check_and_fmt_read_stdin(capsys, monkeypatch):
    code, out, err = run(capsys, monkeypatch, ["check", "-"], PLANAR.read_bytes())
    assert (code, err) == (0, "") and out.startswith("<stdin>: ok: continuous system, 2 states, 10 modes")
    code, out, err = run(capsys, monkeypatch, ["check", "-"], b"law k: u = \n")
    assert code == 1 and err.startswith("<stdin>:1:")
    code, out, err = run(capsys, monkeypatch, ["fmt", "-"], b"const  A=1 // kept\n")
    assert (code, out, err) == (0, "const A = 1  // kept\n", "")
    code, out, err = run(capsys, monkeypatch, ["fmt", "--check", "-"], b"const  A=1\n")
    assert code == 1 and out == "" and "would reformat <stdin>" in err
    code, out, err = run(capsys, monkeypatch, ["fmt", "-"], b"const A = \xff\n")
    assert code == 1 and "invalid UTF-8" in err


def test_lsp_without_pygls_says_how_to_install_it(capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pygls", None)  # as if the lsp extra were not installed
    monkeypatch.setitem(sys.modules, "pygls.lsp", None)
    monkeypatch.setitem(sys.modules, "pygls.lsp.server", None)
    monkeypatch.delitem(sys.modules, "mdl.lsp.server", raising=False)
    code, out, err = run(capsys, monkeypatch, ["lsp"])
    assert code == 3 and out == ""
    assert err.strip().splitlines() == ["error: mdl lsp needs the lsp extra (pygls is missing): pip install 'mdl[lsp]'"]


def test_mdl_works_without_the_server_package():
    # Nothing but `mdl lsp` imports mdl.lsp, so a missing extra never breaks the rest.
    code = ("import sys; sys.modules['pygls'] = None; import mdl, mdl.ui.cli; "
            "print(sorted(m for m in sys.modules if m.startswith(('mdl.lsp', 'pygls', 'lsprotocol'))))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert done.stdout.strip() == "['pygls']"

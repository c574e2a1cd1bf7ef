"""Every file mdl writes is whole or not there: programs (-o), formatted sources, pictures.

What the target already is (a link, a file with hard links, a device, a file with its own
permissions) is kept as a user of ``sed -i`` expects, and an output that would overwrite
the problem being read is refused before any work is done.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from mdl.base.files import NotRegular, same_file, write_atomic

ROOT = Path(__file__).resolve().parent.parent
PLANAR = (ROOT / "programs" / "planar.mdl").read_text()


@pytest.fixture
def planar(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "planar.mdl").write_text(PLANAR)
    return tmp_path / "planar.mdl"


def test_a_new_file_gets_the_umask_mode_not_the_temporary_files(tmp_path):
    old = os.umask(0o027)
    try:
        write_atomic(tmp_path / "a.mdl", "x\n")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.mdl").stat().st_mode) == 0o640
    assert (tmp_path / "a.mdl").read_bytes() == b"x\n"


def test_an_existing_file_keeps_its_mode_and_no_temporary_is_left(tmp_path):
    f = tmp_path / "a.mdl"
    f.write_text("old\n")
    f.chmod(0o604)
    write_atomic(f, "new\r\n")  # text is written as it is: no newline translation
    assert stat.S_IMODE(f.stat().st_mode) == 0o604
    assert f.read_bytes() == b"new\r\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mdl"]


def test_a_link_stays_a_link_and_its_target_gets_the_text(tmp_path):
    (tmp_path / "sub").mkdir()
    target = tmp_path / "sub" / "real.mdl"
    target.write_text("old\n")
    link = tmp_path / "link.mdl"
    link.symlink_to(target)
    write_atomic(link, "new\n")
    assert link.is_symlink() and target.read_text() == "new\n"
    assert sorted(p.name for p in (tmp_path / "sub").iterdir()) == ["real.mdl"]


def test_a_file_with_hard_links_is_rewritten_in_place(tmp_path):
    a, b = tmp_path / "a.mdl", tmp_path / "b.mdl"
    a.write_text("old\n")
    os.link(a, b)
    write_atomic(a, "new\n")
    assert b.read_text() == "new\n" and a.stat().st_ino == b.stat().st_ino


def test_a_device_or_a_pipe_is_refused_never_replaced(tmp_path):
    with pytest.raises(NotRegular):
        write_atomic(os.devnull, "anything\n")
    assert Path(os.devnull).exists() and not Path(os.devnull).is_file()
    fifo = tmp_path / "pipe.mdl"
    os.mkfifo(fifo)
    with pytest.raises(NotRegular):
        write_atomic(fifo, "x")  # and no open: a FIFO without a reader would block
    assert stat.S_ISFIFO(fifo.stat().st_mode)


@pytest.mark.parametrize("option", ["-o", "--plot"])
def test_an_output_onto_a_device_is_a_usage_error_before_learning(cli, planar, capsys, option):
    target = os.devnull if option == "-o" else "/dev/null.png"
    if option == "--plot":
        os.symlink(os.devnull, planar.parent / "dev.png")
        target = str(planar.parent / "dev.png")
    code, out, err = cli("learn", planar, option, target, "-q")
    assert code == 2 and "not a regular file" in err and out == ""


def test_a_failure_while_drawing_leaves_the_old_file_untouched(tmp_path):
    f = tmp_path / "p.png"
    f.write_bytes(b"old picture")

    def draw(fh):
        fh.write(b"half a pict")
        raise RuntimeError("the drawing failed")

    with pytest.raises(RuntimeError):
        write_atomic(f, draw)
    assert f.read_bytes() == b"old picture"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.png"]


def test_a_folder_is_refused(tmp_path):
    with pytest.raises(IsADirectoryError):
        write_atomic(tmp_path, "x")


def test_same_file_sees_links_and_hard_links(tmp_path):
    a = tmp_path / "a.mdl"
    a.write_text("x")
    os.link(a, tmp_path / "h.mdl")
    (tmp_path / "s.mdl").symlink_to(a)
    assert same_file(a, tmp_path / "h.mdl") and same_file(tmp_path / "s.mdl", a)
    assert same_file(tmp_path / "." / "a.mdl", a)
    assert not same_file(a, tmp_path / "missing.mdl")


@pytest.mark.parametrize("how", ["itself", "hard link", "link", "included"])
def test_an_output_over_the_problem_is_refused_before_learning(cli, planar, capsys, how):
    tmp = planar.parent
    problem, out = planar, planar
    if how == "hard link":
        os.link(planar, tmp / "other.mdl")
        problem = tmp / "other.mdl"
    elif how == "link":
        (tmp / "out.mdl").symlink_to(planar)
        out = tmp / "out.mdl"
    elif how == "included":
        (tmp / "outer.mdl").write_text('include "planar.mdl"\n')
        problem = tmp / "outer.mdl"
    code, out_text, err = cli("learn", problem, "-o", out, "-q")
    assert code == 2 and "writing there would replace it" in err
    assert planar.read_text() == PLANAR and out_text == ""


def test_a_picture_path_is_checked_before_learning(cli, planar, capsys):
    code, out, err = cli("learn", planar, "--plot", "planar.pdf", "-o", "best.mdl")
    assert code == 2 and ".png or .svg" in err
    assert not (planar.parent / "best.mdl").exists() and out == ""
    code, _, err = cli("learn", planar, "--plot", planar.with_suffix(".png"), "-q", "-o", "best.mdl")
    assert code == 0
    assert planar.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("option", ["--plot", "-o"])
def test_an_output_in_a_missing_folder_is_refused_before_learning(cli, planar, capsys, option):
    # Learning, then -o, then the picture: a missing folder found only at the picture
    # would come after the work and after -o was written.
    target = str(planar.parent / "no" / ("p.png" if option == "--plot" else "best.mdl"))
    others = ["-o", "best.mdl"] if option == "--plot" else ["--plot", "p.png"]
    code, out, err = cli("learn", planar, option, target, *others, "-q")
    assert code == 2 and out == ""
    assert "cannot write: the folder" in err and "does not exist" in err
    assert not (planar.parent / "best.mdl").exists() and not (planar.parent / "p.png").exists()


def test_a_picture_through_a_link_into_a_missing_folder_is_refused_before_learning(cli, planar, capsys):
    (planar.parent / "p.png").symlink_to(planar.parent / "gone" / "p.png")
    code, _, err = cli("learn", planar, "--plot", "p.png", "-o", "best.mdl", "-q")
    assert code == 2 and "does not exist" in err and not (planar.parent / "best.mdl").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_picture_in_a_read_only_folder_is_refused_before_learning(cli, planar, capsys):
    ro = planar.parent / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        code, _, err = cli("learn", planar, "--plot", str(ro / "p.png"), "-o", "best.mdl", "-q")
    finally:
        ro.chmod(0o755)
    assert code == 2 and "is not writable" in err and not (planar.parent / "best.mdl").exists()


def test_a_program_written_through_a_link_includes_the_problem_from_the_links_target(cli, planar, capsys):
    tmp = planar.parent
    (tmp / "keep").mkdir()
    (tmp / "keep" / "best.mdl").write_text("")
    (tmp / "best.mdl").symlink_to(tmp / "keep" / "best.mdl")
    code, _, _ = cli("learn", planar, "-o", tmp / "best.mdl", "-q")
    assert code == 0
    assert 'include "../planar.mdl"' in (tmp / "keep" / "best.mdl").read_text()
    code, out, _ = cli("run", tmp / "best.mdl", "-q")
    assert code == 0 and "status: ok" in out


# ---- the file behind a stream (where `mdl learn > FILE` writes) ------------------------------
def test_stream_file_names_the_regular_file_a_stream_writes_to(tmp_path):
    import io

    from mdl.base.files import stream_file

    target = tmp_path / "sub" / "best.mdl"
    target.parent.mkdir()
    with open(target, "w") as fh:
        assert Path(stream_file(fh)).resolve() == target.resolve()
    with open(target, "a") as fh:
        os.unlink(target)  # deleted while open: its name no longer leads to it
        assert stream_file(fh) is None
    r, w = os.pipe()
    with os.fdopen(r) as rf, os.fdopen(w, "w") as wf:
        assert stream_file(wf) is None and stream_file(rf) is None
    assert stream_file(io.StringIO()) is None
    with open(os.devnull, "w") as null:
        assert stream_file(null) is None  # a device

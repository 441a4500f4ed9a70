"""The output policy (tauctl.output): atomic regular files with the umask, devices and FIFOs in
place, directories and sockets refused, missing parents named, transactions all-or-nothing."""

from __future__ import annotations

import os
import socket
import stat
import threading

import pytest
from tauctl import output
from tauctl.errors import OutputError


def _names(d):
    return sorted(p.name for p in d.iterdir())


@pytest.fixture
def umask027():
    old = os.umask(0o027)
    try:
        yield
    finally:
        os.umask(old)


def test_new_file_gets_the_umask_mode_and_no_temporary_stays(tmp_path, umask027):
    p = tmp_path / "a.csv"
    output.write_text(p, "x\n", option="--out")
    assert p.read_text() == "x\n"
    assert stat.S_IMODE(p.stat().st_mode) == 0o640  # 0666 & ~0027, not mkstemp's 0600
    assert _names(tmp_path) == ["a.csv"]


def test_existing_file_keeps_its_mode_and_is_replaced_whole(tmp_path):
    p = tmp_path / "a.json"
    p.write_text("old")
    p.chmod(0o604)
    output.write_text(p, "new", option="--out")
    assert p.read_text() == "new"
    assert stat.S_IMODE(p.stat().st_mode) == 0o604


def test_failure_inside_the_block_leaves_the_target_as_it_was(tmp_path):
    p = tmp_path / "a.csv"
    p.write_text("old")
    with pytest.raises(RuntimeError), output.open_output(p, option="--out") as fh:
        fh.write("partial")
        raise RuntimeError("boom")
    assert p.read_text() == "old"
    assert _names(tmp_path) == ["a.csv"]


def test_interrupt_inside_the_block_removes_the_temporary(tmp_path):
    p = tmp_path / "a.csv"
    with pytest.raises(KeyboardInterrupt), output.open_output(p, option="--out") as fh:
        fh.write("partial")
        raise KeyboardInterrupt
    assert _names(tmp_path) == []


def test_dev_null_is_written_in_place_and_stays_a_device():
    output.write_text("/dev/null", "x" * 10000, option="--out")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")
def test_dev_full_is_an_error_naming_the_option_and_stays_a_device():
    with pytest.raises(OutputError, match=r"^--out: /dev/full: cannot write: No space left"):
        output.write_text("/dev/full", "x" * 100000, option="--out")
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)


def test_fifo_is_written_in_place(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    output.write_bytes(fifo, b"abc" * 1000, option="--out")
    reader.join(timeout=60)
    assert got == [b"abc" * 1000]
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_directory_and_socket_are_refused(tmp_path):
    with pytest.raises(OutputError, match="is a directory"):
        output.write_text(tmp_path, "x", option="--out")
    sock_path = tmp_path / "s.sock"
    s = socket.socket(socket.AF_UNIX)
    try:
        s.bind(str(sock_path))
        with pytest.raises(OutputError, match="is a socket"):
            output.write_text(sock_path, "x", option="--report")
    finally:
        s.close()
    assert stat.S_ISSOCK(os.lstat(sock_path).st_mode)


def test_missing_parent_is_an_error_naming_it(tmp_path):
    target = tmp_path / "no" / "such" / "x.csv"
    with pytest.raises(OutputError, match=r"--header: .*the directory .*no/such does not exist"):
        output.write_text(target, "x", option="--header")
    assert not (tmp_path / "no").exists()
    with pytest.raises(OutputError, match="does not exist"):
        output.check_output(target, option="--out")


def test_parent_that_is_a_file_is_an_error(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputError, match="is not a directory"):
        output.write_text(tmp_path / "f" / "x", "x", option="--out")


def test_existing_file_without_overwrite_is_refused_with_the_hint(tmp_path):
    p = tmp_path / "log"
    p.write_text("keep")
    with pytest.raises(OutputError, match=r"exists \(use --force to overwrite\)"):
        output.check_output(p, option="--out", overwrite=False,
                            exists_hint=" (use --force to overwrite)")
    assert p.read_text() == "keep"


def test_symlink_to_a_file_replaces_the_file_and_keeps_the_link(tmp_path):
    real = tmp_path / "real.csv"
    real.write_text("old")
    link = tmp_path / "link.csv"
    link.symlink_to(real)
    output.write_text(link, "new", option="--out")
    assert link.is_symlink() and real.read_text() == "new"


def test_dash_is_standard_output_when_allowed(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    output.write_text("-", "to stdout\n", option="--out", stdout=True)
    assert capsys.readouterr().out == "to stdout\n"
    assert _names(tmp_path) == []
    output.write_text("-", "a file named -", option="--out")  # not allowed: a file named "-"
    assert (tmp_path / "-").read_text() == "a file named -"


def test_transaction_commits_all_files_together(tmp_path):
    with output.Transaction() as tx:
        d = tx.directory(tmp_path / "charts", option="--out")
        a = tx.open(d / "a.csv", option="--out")
        a.write("1\n")
        b = tx.open(d / "b.png", option="--out", binary=True)
        b.write(b"\x89PNG")
        assert _names(d) != ["a.csv", "b.png"]  # nothing in place before the commit
    assert _names(tmp_path / "charts") == ["a.csv", "b.png"]


def test_transaction_failure_leaves_nothing_and_removes_the_new_folder(tmp_path):
    with pytest.raises(ValueError), output.Transaction() as tx:
        d = tx.directory(tmp_path / "charts", option="--out")
        tx.open(d / "a.csv", option="--out").write("1\n")
        raise ValueError("the plot failed")
    assert _names(tmp_path) == []


def test_transaction_keeps_a_folder_that_existed(tmp_path):
    (tmp_path / "charts").mkdir()
    (tmp_path / "charts" / "mine.txt").write_text("user's")
    with pytest.raises(ValueError), output.Transaction() as tx:
        d = tx.directory(tmp_path / "charts", option="--out")
        tx.open(d / "a.csv", option="--out").write("1\n")
        raise ValueError
    assert _names(tmp_path / "charts") == ["mine.txt"]


def test_transaction_rename_failure_restores_the_files_already_replaced(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    a.write_text("old a")
    tx = output.Transaction()
    tx.open(a, option="--out").write("new a")
    tx.open(b, option="--out").write("new b")
    b.mkdir()  # something else took the second name while we were writing
    with pytest.raises(OutputError, match="b.csv: became a directory"):
        tx.commit()
    assert a.read_text() == "old a"
    assert _names(tmp_path) == ["a.csv", "b.csv"] and b.is_dir()


def test_path_for_libraries_that_write_by_name_keeps_the_suffix(tmp_path):
    with output.Transaction() as tx:
        p = tx.path(tmp_path / "fig.png", option="--out")
        assert p.suffix == ".png" and p.parent == tmp_path and p.name.startswith(".fig.png.")
        p.write_bytes(b"data")
    assert (tmp_path / "fig.png").read_bytes() == b"data"
    assert _names(tmp_path) == ["fig.png"]


def test_output_error_is_also_an_oserror():
    with pytest.raises(OSError):
        output.write_text("/proc/no-such-dir/x", "x", option="--out")


def test_dev_fd_writes_through_the_open_descriptor_at_its_offset(tmp_path):
    # /dev/fd/N and /proc/self/fd/N name this process's descriptor: written through it (at the
    # offset a shell redirection left), never replaced by a new file
    p = tmp_path / "redirected.txt"
    with open(p, "w") as f:
        f.write("before\n")
        f.flush()
        ino = os.fstat(f.fileno()).st_ino
        output.write_text(f"/dev/fd/{f.fileno()}", "through the fd\n", option="--out")
        output.write_text(f"/proc/self/fd/{f.fileno()}", "and again\n", option="--out")
        f.write("after\n")
    assert p.read_text() == "before\nthrough the fd\nand again\nafter\n"
    assert p.stat().st_ino == ino
    assert output.writes_stdout("/dev/stdout") and output.writes_stdout("-")
    assert not output.writes_stdout("/dev/stderr") and not output.writes_stdout("out.csv")

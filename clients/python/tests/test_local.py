"""Finding the pamrc binary and starting `pamrc serve`: the failure paths (the success
path is every server test)."""

from __future__ import annotations

import os
import stat
import sys
from pathlib import Path

import pytest

from pamrc.local import LISTENING_RE, BinaryNotFound, LocalServer, ServerStartError, find_pamrc_binary


def test_listening_line_forms():
    for line, addr in [
        ("pamrc serve listening on 127.0.0.1:43211", "127.0.0.1:43211"),
        ("INFO pamrc: gRPC listening on grpc://127.0.0.1:5", "127.0.0.1:5"),
        ("listening on [::1]:50051 (grpc)", "[::1]:50051"),
        ("listening on localhost:7", "localhost:7"),
    ]:
        m = LISTENING_RE.search(line)
        assert m and m.group(1) == addr, line
    assert LISTENING_RE.search("listening soon") is None


def test_pamrc_bin_must_be_an_executable(monkeypatch, tmp_path):
    monkeypatch.setenv("PAMRC_BIN", str(tmp_path / "missing"))
    with pytest.raises(BinaryNotFound, match="PAMRC_BIN"):
        find_pamrc_binary()


def test_explicit_binary_wins(monkeypatch, tmp_path):
    exe = tmp_path / "pamrc"
    exe.write_text("#!/bin/sh\nexit 0\n")
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("PAMRC_BIN", "/nonexistent")
    assert find_pamrc_binary(exe) == exe


def _script(tmp_path: Path, body: str) -> Path:
    exe = tmp_path / "fake-pamrc"
    exe.write_text(f"#!{sys.executable}\n{body}\n")
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    return exe


@pytest.mark.skipif(os.name != "posix", reason="shebang scripts")
def test_a_server_that_exits_is_reported_with_its_output(tmp_path):
    exe = _script(tmp_path, "import sys; print('bad flag --sim', file=sys.stderr); sys.exit(2)")
    with pytest.raises(ServerStartError) as ei:
        LocalServer(binary=exe, startup_timeout_s=60).start()
    assert "exited with 2" in str(ei.value) and "bad flag --sim" in str(ei.value)


@pytest.mark.skipif(os.name != "posix", reason="shebang scripts")
def test_a_server_that_never_reports_its_address_times_out(tmp_path):
    exe = _script(tmp_path, "import time; print('starting', flush=True); time.sleep(30)")
    server = LocalServer(binary=exe, startup_timeout_s=1.0)
    with pytest.raises(ServerStartError, match="no 'listening on HOST:PORT' line"):
        server.start()
    assert not server.running


@pytest.mark.skipif(os.name != "posix", reason="shebang scripts")
def test_the_address_is_read_from_stdout(tmp_path):
    exe = _script(
        tmp_path, "import time; print('pamrc serve listening on 127.0.0.1:45678', flush=True); time.sleep(30)"
    )
    with LocalServer(binary=exe, startup_timeout_s=60) as server:
        assert server.address == "127.0.0.1:45678" and server.running
        assert server.dashboard_url == ""
        assert server.argv[1:5] == ["serve", "--sim", "1", "--grpc"] and "--data-dir" in server.argv
        data = server.data_dir
        assert data is not None and data.is_dir()
    assert not data.exists()  # the temporary data directory goes with the server
    assert not server.running


@pytest.mark.skipif(os.name != "posix", reason="shebang scripts")
def test_the_dashboard_address_is_read_from_the_same_line(tmp_path):
    line = (
        "pamrc serve listening on 127.0.0.1:45680 (rigs: sim-0; auth: single-user: no keys, every local caller is "
        "an admin; plaintext), dashboard on http://127.0.0.1:45681/"
    )
    exe = _script(tmp_path, f"import time; print({line!r}, flush=True); time.sleep(30)")
    with LocalServer(binary=exe, startup_timeout_s=60, args=["--http", "127.0.0.1:0"]) as server:
        assert (server.address, server.dashboard_url) == ("127.0.0.1:45680", "http://127.0.0.1:45681")
        assert server.argv[-2:] == ["--http", "127.0.0.1:0"]


def test_the_repositorys_release_binary_is_found_from_a_hint(monkeypatch, tmp_path):
    repo = tmp_path / "checkout"
    (repo / "clients" / "python" / "examples").mkdir(parents=True)
    (repo / "Cargo.toml").write_text('[package]\nname = "pamrc"\nversion = "0.1.0"\n')
    exe = repo / "target" / "release" / "pamrc"
    exe.parent.mkdir(parents=True)
    exe.write_text("#!/bin/sh\n")
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    for var in ("PAMRC_BIN", "CARGO_TARGET_DIR"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    monkeypatch.chdir(tmp_path)
    assert find_pamrc_binary(hints=[repo / "clients" / "python" / "examples"]) == exe


def test_no_binary_anywhere_names_the_places_tried(monkeypatch, tmp_path):
    for var in ("PAMRC_BIN",):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("CARGO_TARGET_DIR", str(tmp_path / "no-target"))
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    monkeypatch.chdir(tmp_path)
    import pamrc.local as local

    monkeypatch.setattr(local, "__file__", str(tmp_path / "site-packages" / "pamrc" / "local.py"))
    with pytest.raises(BinaryNotFound) as ei:
        find_pamrc_binary()
    msg = str(ei.value)
    assert "cargo build --release" in msg and "no-target" in msg and "PATH" in msg


@pytest.mark.skipif(os.name != "posix", reason="shebang scripts")
def test_repr_shows_the_address_and_the_pid(tmp_path):
    exe = _script(
        tmp_path, "import time; print('pamrc serve listening on 127.0.0.1:45679', flush=True); time.sleep(30)"
    )
    server = LocalServer(binary=exe, startup_timeout_s=60)
    assert repr(server) == "LocalServer(address='', pid=None, not started)"
    with server:
        assert server.pid is not None and server.proc is not None and server.pid == server.proc.pid
        assert repr(server) == f"LocalServer(address='127.0.0.1:45679', pid={server.pid}, running)"
    assert repr(server).startswith(f"LocalServer(address='127.0.0.1:45679', pid={server.pid}, exited with ")

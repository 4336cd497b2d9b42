"""Shared fixtures: one real ``pamrc serve --sim 2`` process for the whole run.

The server binds ``127.0.0.1:0`` and reports its address on stdout; every client call has
a timeout (``TIMEOUT_S``), every stream an idle timeout (``STREAM_IDLE_S``). The binary
comes from ``PAMRC_BIN``, ``PATH``, ``$CARGO_TARGET_DIR/release``, the repository's
``target/release`` or ``~/.cache/pamrc-target/release`` (see ``pamrc.local``); without
one the server tests fail (they do not skip): build it with ``cargo build --release``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator, List

import pytest
from util import TIMEOUT_S, WAIT_TIMEOUT_S, started_server

import pamrc
from pamrc.local import LocalServer, find_pamrc_binary

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="session")
def pamrc_bin() -> Path:
    """The binary under test."""
    return find_pamrc_binary(hints=[REPO])


@pytest.fixture(scope="session")
def server(pamrc_bin: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[LocalServer]:
    """``pamrc serve --sim 2 --grpc 127.0.0.1:0``, run in a temporary directory."""
    work = tmp_path_factory.mktemp("serve")
    srv = started_server(pamrc_bin, work)
    yield srv
    srv.stop()


def _client(server: LocalServer, client_id: str) -> pamrc.Client:
    return server.client(client_id=client_id, timeout_s=TIMEOUT_S, wait_timeout_s=WAIT_TIMEOUT_S)


@pytest.fixture
def client(server: LocalServer) -> Iterator[pamrc.Client]:
    """A client named ``pytest-main``; after the test, the server must still be running
    (it never panics on input) and hold no session of this client. Grants are released
    (a deleted session leaves its creator holding the rigs' grants until their ttl)."""
    c = _client(server, "pytest-main")
    c.wait_ready(TIMEOUT_S)
    yield c
    assert server.running, "pamrc serve died during the test\n" + server.output_tail()
    leftovers = [s.session_id for s in c.sessions() if s.owner == "pytest-main" and s.state.name != "DELETED"]
    held = [r.id for r in c.rigs() if r.holder == "pytest-main"]
    for sid in leftovers:
        c.session(sid).delete()
    for rid in held:
        c.release(rid)
    c.close()
    assert not leftovers, f"test left sessions {leftovers} (grants {held})"


@pytest.fixture
def other(server: LocalServer) -> Iterator[pamrc.Client]:
    """A second client, ``pytest-other``."""
    c = _client(server, "pytest-other")
    yield c
    for s in c.sessions():
        if s.owner == "pytest-other" and s.state.name != "DELETED":
            c.session(s.session_id).delete()
    for r in c.rigs():
        if r.holder == "pytest-other":
            c.release(r.id)
    c.close()


@pytest.fixture
def rig_ids(client: pamrc.Client) -> List[str]:
    """The two simulated rigs' ids, sorted."""
    ids = sorted(r.id for r in client.rigs())
    assert len(ids) == 2, ids
    return ids

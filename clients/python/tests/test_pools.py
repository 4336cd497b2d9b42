"""Pools of equivalent rigs through the Python client, against a real
``pamrc serve --sim 2 --pool std=sim-0,sim-1`` of this module (single-user mode): the pool
as ``Client.pools()`` lists it, sessions on ``pool:std`` taking its free members in order
and refused (UNAVAILABLE, naming the pool) when none is free, and a queue item on
``pool:std`` keeping what was asked (``requested_rig_ids``) beside the rig it ran on."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterator

import pytest
from util import TIMEOUT_S, WAIT_TIMEOUT_S, started_server

import pamrc
from pamrc.local import LocalServer

REPO = Path(__file__).resolve().parents[3]
TINY = REPO / "examples" / "protocols" / "tiny.json"


@pytest.fixture(scope="module")
def pooled(pamrc_bin: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[LocalServer]:
    """``pamrc serve --sim 2 --pool std=sim-0,sim-1``."""
    work = tmp_path_factory.mktemp("serve-pools")
    srv = started_server(pamrc_bin, work, ["--pool", "std=sim-0,sim-1"])
    yield srv
    srv.stop()


@pytest.fixture
def pc(pooled: LocalServer) -> Iterator[pamrc.Client]:
    """A client of the pooled server; its sessions are deleted and its grants released
    after the test."""
    c = pooled.client(client_id="pytest-pools", timeout_s=TIMEOUT_S, wait_timeout_s=WAIT_TIMEOUT_S)
    c.wait_ready(TIMEOUT_S)
    yield c
    assert pooled.running, "pamrc serve died during the test\n" + pooled.output_tail()
    for s in c.sessions():
        if s.owner == "pytest-pools" and s.state.name != "DELETED":
            c.session(s.session_id).delete()
    for r in c.rigs():
        if r.holder == "pytest-pools":
            c.release(r.id)
    c.close()


def test_the_pool_is_listed_with_its_members_and_how_many_are_free(pc):
    pools = pc.pools()
    assert pools == [
        pamrc.RigPool(
            name="std",
            members=(
                pamrc.PoolMember("sim-0", online=True, compatible=True, excluded=""),
                pamrc.PoolMember("sim-1", online=True, compatible=True, excluded=""),
            ),
            free=2,
        )
    ]
    assert pools[0].target == "pool:std" and pools[0].rig_ids == ("sim-0", "sim-1")
    # The rigs themselves are listed as before.
    assert sorted(r.id for r in pc.rigs()) == ["sim-0", "sim-1"]


def test_sessions_on_the_pool_take_its_free_members_in_order_then_are_refused(pc):
    first = pc.create_session("pool:std", reset_seed=1)
    assert first.rig_ids == ("sim-0",) and first.info.rig_ids == ("sim-0",)
    assert pc.pools()[0].free == 1
    second = pc.create_session(["pool:std"], reset_seed=2)
    assert second.rig_ids == ("sim-1",)
    assert pc.pools()[0].free == 0
    with pytest.raises(pamrc.Unavailable) as e:
        pc.create_session("pool:std")
    assert "pool `std`" in str(e.value) and "sim-0, sim-1" in str(e.value), str(e.value)
    assert e.value.method == "/pamrc.v1.Sessions/CreateSession"
    # The rigs are really the sessions': a step of one shows on its rig.
    first.washout(pamrc.Sine(), 20)
    assert pc.rig("sim-0").session_id == first.id and pc.rig("sim-1").session_id == second.id
    first.delete()
    # A member is free again: the next session on the pool takes it.
    third = pc.create_session("pool:std")
    assert third.rig_ids == ("sim-0",)
    third.delete()
    second.delete()
    assert pc.pools()[0].free == 2


def test_an_unknown_pool_is_refused_naming_the_pools_there_are(pc):
    with pytest.raises(pamrc.PamrcError) as e:
        pc.create_session("pool:nope")
    assert "nope" in str(e.value) and "std" in str(e.value), str(e.value)


def test_a_queue_item_on_the_pool_keeps_what_was_asked_and_names_the_rig_it_ran_on(pc):
    doc = json.loads(TINY.read_text())
    # sim-0 is busy with a session: the item runs on the pool's other member.
    busy = pc.create_session("sim-0")
    try:
        item = pc.queue.submit(doc, rigs=["pool:std"], label="py-pool")
        assert item.requested_rig_ids == ("pool:std",)
        done = item.wait(WAIT_TIMEOUT_S)
        assert done.state is pamrc.QueueItemState.DONE, done.error
        assert done.requested_rig_ids == ("pool:std",)
        assert done.rig_ids == ("sim-1",)
        assert done.results()[-1].label == "closed"
        listed = {i.item_id: i for i in pc.queue.list(states=["done"])}
        assert listed[item.item_id].requested_rig_ids == ("pool:std",)
        assert listed[item.item_id].rig_ids == ("sim-1",)
    finally:
        busy.delete()

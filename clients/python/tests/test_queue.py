"""The experiment queue through the Python client against the real server of conftest.py
(single-user mode: the test clients are local admins named by their client id)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from util import STREAM_IDLE_S

import pamrc
from pamrc.queue_api import QueueItemState, load_protocol

REPO = Path(__file__).resolve().parents[3]
PROTOCOLS = REPO / "examples" / "protocols"
TINY = PROTOCOLS / "tiny.json"
WAIT_S = 120.0


def tiny(seed: int, closed: int = 100) -> dict:
    doc = json.loads(TINY.read_text())
    doc["session"]["reset_seed"] = seed
    doc["phases"][-1]["steps"] = closed
    return doc


def test_every_shipped_protocol_file_loads_and_a_malformed_one_names_its_field():
    files = sorted(PROTOCOLS.glob("*.json"))
    assert len(files) >= 6, files
    for f in files:
        p = load_protocol(f)
        assert p.phases, f
    bad = tiny(1)
    bad["phases"][1]["steps"] = "many"
    with pytest.raises(pamrc.ProtocolFileError) as e:
        load_protocol(bad)
    assert "phases[1].steps" in str(e.value) and "\n" not in str(e.value)
    bad = tiny(1)
    bad["phases"][0]["signals"][0]["sine"]["period"] = 1.0
    with pytest.raises(pamrc.ProtocolFileError) as e:
        load_protocol(bad)
    assert "period" in str(e.value)
    with pytest.raises(pamrc.ProtocolFileError) as e:
        load_protocol({"phases": []})
    assert "`phases`" in str(e.value)


def test_submit_wait_results_recording_and_the_watch_stream(client, rig_ids):
    rig = rig_ids[0]
    q = client.queue
    with q.watch(idle_timeout_s=STREAM_IDLE_S) as w:
        first = next(w)
        assert first.kind == "snapshot"
        a = q.submit(tiny(21), rigs=[rig], label="py-a")
        b = q.submit(TINY, rigs=[rig])
        assert a.owner == "pytest-main" and a.label == "py-a" and b.label == "tiny sine"
        assert b.wait(WAIT_S).state is QueueItemState.DONE
        assert a.refresh().state is QueueItemState.DONE
        assert a.finished_s is not None and b.started_s is not None and b.started_s >= a.finished_s
        seen = []
        for e in w:
            if e.kind == "transition" and e.item_id in (a.item_id, b.item_id):
                seen.append((e.item_id, e.to_state))
            if (b.item_id, QueueItemState.DONE) in seen:
                break
    want = [QueueItemState.QUEUED, QueueItemState.RUNNING, QueueItemState.DONE]
    assert [s for i, s in seen if i == a.item_id] == want
    assert [s for i, s in seen if i == b.item_id] == want
    results = a.results()
    assert [r.label for r in results] == ["washout", "collect", "train", "forced", "closed"]
    assert results[2].train is not None and results[2].train.train_nmse[0] < 0.1
    df = a.recording().to_pandas()
    assert len(df) == a.total_steps == 100 + 400 + 100 + 100
    items = {i.item_id for i in q.list(states=["done"], rig_id=rig)}
    assert {a.item_id, b.item_id} <= items


def test_cancel_move_pause_and_the_rigs_view(client, other, rig_ids):
    rig = rig_ids[1]
    q = client.queue
    q.pause(rig, reason="arranging")
    try:
        x = q.submit(tiny(1), rigs=[rig])
        y = other.queue.submit(tiny(2), rigs=[rig])
        z = q.submit(tiny(3), rigs=[rig])
        assert (x.position, y.position, z.position) == (1, 2, 3)
        view = next(r for r in q.rigs() if r.rig_id == rig)
        assert view.paused and view.queued == 3 and "arranging" in view.paused_by
        # Another client's item is not ours to cancel (single-user mode keeps names apart).
        with pytest.raises(pamrc.PermissionDenied):
            q.cancel(y.item_id)
        assert other.queue.cancel(y.item_id).state is QueueItemState.CANCELLED
        assert q.move(z.item_id, 0).position == 1
        order = [i.item_id for i in q.list(states=["queued"], rig_id=rig)]
        assert order == [z.item_id, x.item_id]
        with pytest.raises(pamrc.FailedPrecondition):
            q.move(y.item_id, 0)
    finally:
        q.resume(rig)
    assert z.wait(WAIT_S).state is QueueItemState.DONE
    assert x.wait(WAIT_S).state is QueueItemState.DONE
    assert x.started_s is not None and z.finished_s is not None and x.started_s >= z.finished_s


def test_refusals_are_typed(client, rig_ids):
    q = client.queue
    with pytest.raises(pamrc.NotFound):
        q.submit(tiny(1), rigs=["no-such-rig"])
    with pytest.raises(pamrc.NotFound):
        q.get("q999999")
    with pytest.raises(pamrc.InvalidArgument):
        q.get("not-an-id")
    huge = tiny(1, closed=800_000)
    huge["phases"][0]["steps"] = 800_000  # each phase within its own limit, the sum not
    with pytest.raises(pamrc.ResourceExhausted) as e:
        q.submit(huge, rigs=[rig_ids[0]])
    assert "--queue-max-steps" in str(e.value)

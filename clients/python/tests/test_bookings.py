"""Bookings through the Python client (``client.bookings``) against real ``pamrc serve``
processes of this module:

- a single-user server with the dashboard (``--http``) and explicit booking rules: add,
  list, cancel with datetimes and Unix ms, the refusals (overlap, past, horizon, unknown
  rig) and the iCalendar feed ``GET /api/bookings.ics`` parsed with ``icalendar``;
- a server with keys and ``--booking-approval admin``: pending until an admin approves, a
  rejection, the roles, the weekly hours, a rig booked now refused to another principal,
  and the notice and the end of another principal's session when a booking begins.

Without keys, callers book as their client ids, bound by the rules like operators (a
keyless caller is no admin to the bookings: it does not override other callers' bookings).
"""

from __future__ import annotations

import re
import subprocess
import time
import urllib.request
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Dict, Iterator, Optional, Tuple

import icalendar
import pytest
from util import LONG_PHASE_STEPS, STREAM_IDLE_S, TIMEOUT_S, WAIT_TIMEOUT_S, started_server, wait_for

import pamrc
from pamrc.bookings import unix_ms, utc_of_ms
from pamrc.local import LocalServer

HORIZON_DAYS = 14
#: Weekly hours of the single-user server and of the keyed one.
SINGLE_USER_MAX_HOURS = 12
MAX_HOURS = 6
WARN_S = 3600


def day_ahead(days: float, hour: int = 10) -> datetime:
    """``days`` from now at ``hour``:00 UTC (a whole hour: windows of tests do not touch)."""
    d = datetime.now(timezone.utc) + timedelta(days=days)
    return d.replace(hour=hour, minute=0, second=0, microsecond=0)


# ----------------------------------------------------------------------------------------
# Without a server
# ----------------------------------------------------------------------------------------


def test_times_are_datetimes_naive_ones_utc_or_unix_ms():
    aware = datetime(2026, 12, 25, 14, 0, tzinfo=timezone.utc)
    assert unix_ms("start", aware) == 1_798_207_200_000
    assert unix_ms("start", aware.replace(tzinfo=None)) == 1_798_207_200_000
    cet = timezone(timedelta(hours=1))
    assert unix_ms("start", datetime(2026, 12, 25, 15, 0, tzinfo=cet)) == 1_798_207_200_000
    assert unix_ms("start", 1_798_207_200_123) == 1_798_207_200_123
    assert unix_ms("start", aware + timedelta(microseconds=1500)) == 1_798_207_200_001
    assert utc_of_ms(1_798_207_200_000) == aware and utc_of_ms(0).tzinfo is timezone.utc
    for bad in ("2026-12-25", 1.5e12, True, None):
        with pytest.raises(pamrc.InvalidArgument, match="start must be a datetime"):
            unix_ms("start", bad)  # type: ignore[arg-type]


def test_the_notice_fields_and_the_notice_event_of_a_protocol_run():
    from pamrc.models import protocol_event_from_proto
    from pamrc.v1 import service_pb2 as pb

    text = "booking b3 of `bob` on sim-0 begins at 2026-12-25 14:00:00 UTC and will end this session then"
    ev = protocol_event_from_proto(pb.ProtocolEvent(notice=text))
    assert ev == pamrc.Notice(text) and str(ev) == text
    assert pamrc.StepEvent.from_proto(pb.StepEvent(n=4, notice=text)).notice == text
    assert pamrc.StepEvent.from_proto(pb.StepEvent(n=4)).notice == ""
    assert pamrc.SessionInfo.from_proto(pb.SessionInfo(session_id="s1", notice=text)).notice == text
    step = protocol_event_from_proto(pb.ProtocolEvent(step=pb.StepEvent(n=5, notice=text)))
    assert isinstance(step, pamrc.StepEvent) and step.notice == text


# ----------------------------------------------------------------------------------------
# A single-user server with the dashboard
# ----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def booking_server(pamrc_bin: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[LocalServer]:
    """``pamrc serve --sim 2 --http 127.0.0.1:0`` with explicit booking rules."""
    work = tmp_path_factory.mktemp("serve-bookings")
    srv = started_server(
        pamrc_bin,
        work,
        [
            "--http",
            "127.0.0.1:0",
            "--booking-horizon-days",
            str(HORIZON_DAYS),
            "--booking-max-hours-per-week",
            str(SINGLE_USER_MAX_HOURS),
            "--booking-warn-s",
            "120",
        ],
    )
    yield srv
    srv.stop()


@pytest.fixture
def bc(booking_server: LocalServer) -> Iterator[pamrc.Client]:
    """A client of the booking server; its live bookings are cancelled after the test."""
    c = booking_server.client(client_id="pytest-bookings", timeout_s=TIMEOUT_S)
    c.wait_ready(TIMEOUT_S)
    yield c
    assert booking_server.running, "pamrc serve died during the test\n" + booking_server.output_tail()
    for b in c.bookings.list(principal="pytest-bookings"):
        c.bookings.cancel(b, reason="test cleanup")
    c.close()


def test_add_list_and_cancel_with_datetimes(bc):
    start = day_ahead(2)
    end = start + timedelta(hours=2)
    b = bc.bookings.add("sim-0", start, end, note="class 1; week 1")
    assert re.fullmatch(r"b\d+", b.booking_id), b
    assert (b.principal, b.target, b.rig_ids, b.state, b.note) == (
        "pytest-bookings",
        "sim-0",
        ("sim-0",),
        "approved",
        "class 1; week 1",
    )
    # Approved at once by the rule (--booking-approval auto).
    assert b.decided_by == "auto" and b.live
    assert (b.start, b.end) == (start, end) and b.start.tzinfo is not None and b.duration == timedelta(hours=2)
    assert (b.start_unix_ms, b.end_unix_ms) == (unix_ms("start", start), unix_ms("end", end))
    assert b.created is not None and b.created <= datetime.now(timezone.utc) + timedelta(seconds=5)
    # Naive datetimes are UTC, ints are Unix ms.
    naive = day_ahead(3).replace(tzinfo=None)
    c = bc.bookings.add("sim-1", naive, naive + timedelta(hours=1))
    assert c.start == naive.replace(tzinfo=timezone.utc) and c.end == c.start + timedelta(hours=1)
    ms = unix_ms("start", day_ahead(3, hour=14))
    d = bc.bookings.add("sim-1", ms, ms + 30 * 60_000)
    assert (d.start_unix_ms, d.end_unix_ms) == (ms, ms + 1_800_000)

    listing = bc.bookings.list()
    assert [x.booking_id for x in listing] == [b.booking_id, c.booking_id, d.booking_id], "start order"
    assert len(listing) == 3 and listing[0] == b and listing.get(c.booking_id) == c
    assert listing.rules == pamrc.BookingRules(
        max_hours_per_week=SINGLE_USER_MAX_HOURS, horizon_days=HORIZON_DAYS, approval="auto", warn_before_s=120.0
    )
    assert [x.booking_id for x in bc.bookings.list(rig_id="sim-1")] == [c.booking_id, d.booking_id]
    assert list(bc.bookings.list(principal="somebody-else")) == []
    # The window of the listing: only what ends after frm and begins before to.
    window = bc.bookings.list(frm=naive - timedelta(hours=1), to=naive + timedelta(minutes=30))
    assert [x.booking_id for x in window] == [c.booking_id]

    gone = bc.bookings.cancel(b.booking_id, reason="moved")
    assert (gone.booking_id, gone.state, gone.reason, gone.decided_by) == (
        b.booking_id,
        "cancelled",
        "moved",
        "pytest-bookings",
    )
    assert not gone.live
    assert b.booking_id not in [x.booking_id for x in bc.bookings.list()]
    closed = bc.bookings.list(include_closed=True)
    assert closed.get(b.booking_id).state == "cancelled"
    # The freed window can be booked again.
    again = bc.bookings.add("sim-0", start, end)
    assert again.booking_id != b.booking_id and again.state == "approved"


def test_an_overlap_the_past_the_horizon_and_a_reversed_window_are_refused(bc):
    start = day_ahead(4)
    b = bc.bookings.add("sim-0", start, start + timedelta(hours=2))
    with pytest.raises(pamrc.FailedPrecondition) as e:
        bc.bookings.add("sim-0", start + timedelta(hours=1), start + timedelta(hours=3))
    assert b.booking_id in str(e.value) and "overlaps" in str(e.value), str(e.value)
    assert e.value.method == "/pamrc.v1.Bookings/AddBooking"
    # Touching windows do not overlap ([start, end) is half open), nor does another rig.
    after = bc.bookings.add("sim-0", start + timedelta(hours=2), start + timedelta(hours=3))
    other = bc.bookings.add("sim-1", start, start + timedelta(hours=2))
    assert after.state == other.state == "approved"

    now = datetime.now(timezone.utc)
    with pytest.raises(pamrc.InvalidArgument, match="in the past"):
        bc.bookings.add("sim-0", now - timedelta(hours=3), now - timedelta(hours=2))
    with pytest.raises(pamrc.InvalidArgument, match="horizon"):
        bc.bookings.add("sim-0", now + timedelta(days=HORIZON_DAYS + 1), now + timedelta(days=HORIZON_DAYS + 1.1))
    with pytest.raises(pamrc.InvalidArgument, match="before it begins"):
        bc.bookings.add("sim-0", day_ahead(5), day_ahead(5) - timedelta(hours=1))
    with pytest.raises(pamrc.NotFound) as e:
        bc.bookings.add("sim-9", day_ahead(5), day_ahead(5) + timedelta(hours=1))
    assert "sim-9" in str(e.value)
    with pytest.raises(pamrc.NotFound):
        bc.bookings.cancel("b999999")
    with pytest.raises(pamrc.InvalidArgument, match="like b3"):
        bc.bookings.cancel("q7")
    # A time the request cannot carry is refused before any call.
    sent = bc.rpc_counts["/pamrc.v1.Bookings/AddBooking"]
    with pytest.raises(pamrc.InvalidArgument, match="end must be a datetime"):
        bc.bookings.add("sim-0", day_ahead(5), "tomorrow")  # type: ignore[arg-type]
    assert bc.rpc_counts["/pamrc.v1.Bookings/AddBooking"] == sent


def _feed(server: LocalServer) -> icalendar.Calendar:
    assert server.dashboard_url.startswith("http://127.0.0.1:"), server.dashboard_url
    with urllib.request.urlopen(server.dashboard_url + "/api/bookings.ics", timeout=TIMEOUT_S) as resp:
        assert resp.status == 200
        assert resp.headers["Content-Type"].startswith("text/calendar")
        body = resp.read()
    return icalendar.Calendar.from_ical(body)


def test_the_icalendar_feed_lists_the_bookings_with_their_windows(bc, booking_server):
    start = day_ahead(6)
    b = bc.bookings.add("sim-1", start, start + timedelta(minutes=90), note="feed; check, escaped")
    cancelled = bc.bookings.cancel(bc.bookings.add("sim-0", start, start + timedelta(hours=1)), reason="x")
    events = {str(e["UID"]): e for e in _feed(booking_server).walk("VEVENT")}
    ev = events[f"{b.booking_id}@pamrc"]
    assert ev.decoded("DTSTART") == b.start and ev.decoded("DTEND") == b.end
    assert str(ev["STATUS"]) == "CONFIRMED"
    assert str(ev["SUMMARY"]) == "sim-1 booked by pytest-bookings"
    assert "feed; check, escaped" in str(ev["DESCRIPTION"]) and b.booking_id in str(ev["DESCRIPTION"])
    # Every listed booking is in the feed, with the same window.
    for x in bc.bookings.list():
        e = events[f"{x.booking_id}@pamrc"]
        assert (e.decoded("DTSTART"), e.decoded("DTEND")) == (x.start, x.end), x
    # A cancelled booking is left out, or marked cancelled.
    gone = events.get(f"{cancelled.booking_id}@pamrc")
    assert gone is None or str(gone["STATUS"]) == "CANCELLED"


# ----------------------------------------------------------------------------------------
# A server with keys, bookings approved by an admin
# ----------------------------------------------------------------------------------------


def add_key(binary: Path, data: Path, name: str, role: str) -> str:
    """``pamrc keys add NAME --role ROLE --data-dir DATA``: the key it prints once."""
    out = subprocess.run(
        [str(binary), "keys", "add", name, "--role", role, "--data-dir", str(data)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return out.stdout.strip()


@pytest.fixture(scope="module")
def approvals(
    pamrc_bin: Path, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Tuple[LocalServer, Dict[str, pamrc.Client]]]:
    """``pamrc serve --sim 2 --booking-approval admin --booking-warn-s 3600`` with keys
    for an admin (``root``), two operators (``lab-a``, ``lab-b``) and an observer
    (``watcher``), and a client of each."""
    data = tmp_path_factory.mktemp("serve-approvals")
    keys = {
        "root": add_key(pamrc_bin, data, "root", "admin"),
        "lab-a": add_key(pamrc_bin, data, "lab-a", "operator"),
        "lab-b": add_key(pamrc_bin, data, "lab-b", "operator"),
        "watcher": add_key(pamrc_bin, data, "watcher", "observer"),
    }
    srv = started_server(
        pamrc_bin,
        data,
        [
            "--booking-approval",
            "admin",
            "--booking-max-hours-per-week",
            str(MAX_HOURS),
            "--booking-warn-s",
            str(WARN_S),
        ],
        data_dir=data,
    )
    clients = {
        name: srv.client(api_key=key, timeout_s=TIMEOUT_S, wait_timeout_s=WAIT_TIMEOUT_S) for name, key in keys.items()
    }
    yield srv, clients
    for c in clients.values():
        c.close()
    srv.stop()


@pytest.fixture
def keyed(approvals) -> Iterator[Dict[str, pamrc.Client]]:
    """The clients of the keyed server; after the test every live booking is cancelled
    (by the admin) and the operators' sessions are deleted."""
    srv, clients = approvals
    yield clients
    assert srv.running, "pamrc serve died during the test\n" + srv.output_tail()
    root = clients["root"]
    for b in root.bookings.list():
        root.bookings.cancel(b, reason="test cleanup")
    for name in ("lab-a", "lab-b"):
        c = clients[name]
        for s in c.sessions():
            if s.owner == name and s.state.name != "DELETED":
                c.session(s.session_id).delete()


def test_a_booking_is_pending_until_an_admin_approves_it(keyed):
    a, root = keyed["lab-a"], keyed["root"]
    start = day_ahead(2, hour=8)
    b = a.bookings.add("sim-0", start, start + timedelta(hours=1), note="lab course")
    assert (b.state, b.decided_by, b.principal) == ("pending", "", "lab-a")
    assert a.bookings.list().rules.approval == "admin"
    # A pending booking holds its window against other bookings.
    with pytest.raises(pamrc.FailedPrecondition, match=b.booking_id):
        keyed["lab-b"].bookings.add("sim-0", start, start + timedelta(minutes=30))
    # Only an admin decides.
    with pytest.raises(pamrc.PermissionDenied) as e:
        a.bookings.approve(b.booking_id)
    assert (e.value.needed_role, e.value.held_role) == ("admin", "operator")
    ok = root.bookings.approve(b)
    assert (ok.booking_id, ok.state, ok.decided_by) == (b.booking_id, "approved", "root")
    assert a.bookings.list(principal="lab-a").get(b.booking_id).state == "approved"
    with pytest.raises(pamrc.FailedPrecondition, match="not pending"):
        root.bookings.approve(b)
    # An admin's own booking is approved at once.
    mine = root.bookings.add("sim-1", start, start + timedelta(hours=1))
    assert (mine.state, mine.decided_by) == ("approved", "root")


def test_a_rejection_says_why_and_the_roles_are_checked(keyed):
    a, root, watcher = keyed["lab-a"], keyed["root"], keyed["watcher"]
    start = day_ahead(2, hour=12)
    b = a.bookings.add("sim-1", start, start + timedelta(hours=1))
    with pytest.raises(pamrc.InvalidArgument, match="reason"):
        root.bookings.reject(b, "")
    no = root.bookings.reject(b, "exam week")
    assert (no.state, no.reason, no.decided_by) == ("rejected", "exam week", "root")
    assert b.booking_id not in [x.booking_id for x in watcher.bookings.list()]
    assert watcher.bookings.list(include_closed=True).get(b.booking_id).state == "rejected"
    # Observers list but do not book; another operator does not cancel lab-a's booking.
    with pytest.raises(pamrc.PermissionDenied) as e:
        watcher.bookings.add("sim-1", start, start + timedelta(hours=1))
    assert (e.value.needed_role, e.value.held_role) == ("operator", "observer")
    c = a.bookings.add("sim-1", start, start + timedelta(hours=1))
    with pytest.raises(pamrc.PermissionDenied, match="lab-a"):
        keyed["lab-b"].bookings.cancel(c)
    # An admin cancels anyone's, saying why.
    with pytest.raises(pamrc.InvalidArgument, match="why"):
        root.bookings.cancel(c)
    assert root.bookings.cancel(c, reason="room closed").state == "cancelled"


def test_the_weekly_hours_bound_operators(keyed):
    b = keyed["lab-b"]
    start = day_ahead(9, hour=6)
    with pytest.raises(pamrc.ResourceExhausted) as e:
        b.bookings.add("sim-1", start, start + timedelta(hours=MAX_HOURS + 1))
    assert "lab-b" in str(e.value) and "--booking-max-hours-per-week" in str(e.value), str(e.value)
    assert b.bookings.add("sim-1", start, start + timedelta(hours=MAX_HOURS - 1)).state == "pending"


def test_a_rig_booked_now_is_refused_to_another_principal(keyed):
    a, bob, root = keyed["lab-a"], keyed["lab-b"], keyed["root"]
    now = datetime.now(timezone.utc)
    booking = root.bookings.approve(a.bookings.add("sim-1", now, now + timedelta(minutes=30)))
    assert booking.state == "approved"
    with pytest.raises(pamrc.FailedPrecondition) as e:
        bob.create_session("sim-1")
    assert booking.booking_id in str(e.value) and "lab-a" in str(e.value), str(e.value)
    with pytest.raises(pamrc.FailedPrecondition, match=booking.booking_id):
        bob.acquire("sim-1")
    # Its principal uses it.
    with a.create_session("sim-1", reset_seed=3) as s:
        s.washout(pamrc.Sine(), 10)
    # Cancelled, it bars nobody.
    a.bookings.cancel(booking)
    with bob.create_session("sim-1") as s:
        assert s.rig_ids == ("sim-1",)


def test_another_principals_session_is_warned_then_ended_when_the_booking_begins(keyed):
    a, bob, root = keyed["lab-a"], keyed["lab-b"], keyed["root"]
    sine = pamrc.Sine()
    # Two of the longest phases: the protocol outlasts the test by far.
    run = bob.run_protocol(
        [pamrc.Phase.washout(sine, LONG_PHASE_STEPS), pamrc.Phase.washout(sine, LONG_PHASE_STEPS)],
        "sim-0",
        idle_timeout_s=STREAM_IDLE_S,
    )
    started = next(run)
    assert isinstance(started, pamrc.Started)
    assert run.session is not None
    session = run.session
    assert session.refresh().notice == ""
    steps = session.steps(idle_timeout_s=STREAM_IDLE_S)
    assert next(steps).notice == ""
    # lab-a books sim-0 from a few seconds on; within --booking-warn-s of its start.
    start = datetime.now(timezone.utc) + timedelta(seconds=8)
    booking = root.bookings.approve(a.bookings.add("sim-0", start, start + timedelta(minutes=10)))

    def warned() -> Optional[pamrc.SessionInfo]:
        info = session.refresh()
        return info if info.notice else None

    info = wait_for(warned, "the session's notice")
    assert booking.booking_id in info.notice and "lab-a" in info.notice, info.notice
    noticed = next(e for e in steps if e.notice)
    assert booking.booking_id in noticed.notice, noticed.notice
    # The protocol's stream says it once, then ends with ABORTED naming the booking.
    events = []
    with pytest.raises(pamrc.errors.Aborted) as e:
        for ev in run:
            events.append(ev)
    notices = [ev for ev in events if isinstance(ev, pamrc.Notice)]
    assert len(notices) == 1 and booking.booking_id in notices[0].text, events[-5:]
    assert run.notices == [notices[0].text]
    message = str(e.value)
    assert booking.booking_id in message and "lab-a" in message and "sim-0" in message, message
    assert time.time() >= start.timestamp() - 1.0, "ended before the booking began"
    # The session's step stream ends the same way.
    with pytest.raises(pamrc.errors.Aborted, match=booking.booking_id):
        for _ in steps:
            pass
    # Now the rig is lab-a's.
    with pytest.raises(pamrc.FailedPrecondition, match=booking.booking_id):
        bob.create_session("sim-0")
    with a.create_session("sim-0") as s:
        assert s.rig_ids == ("sim-0",)

"""ReservoirPy 0.4.2 interop (issue 26): pamrc's ridge convention against ReservoirPy's
``Ridge``, readouts to and from ReservoirPy nodes, and :class:`pamrc.reservoirpy.PamNode`,
a rig as a ReservoirPy node, fitted and run in ReservoirPy models against the real server
(the shared ``pamrc serve --sim 2`` of conftest.py).

pamrc's ridge (``crates/pamrc-core/src/reservoir/ridge.rs``) z-scores the states with the
training rows' mean and population standard deviation and regularises the standardised
weights with an absolute lambda, the intercept unpenalised; ReservoirPy's ``Ridge`` centres
only. They agree when ReservoirPy fits the states divided by sigma with ``ridge = lambda``
(``pamrc.reservoirpy.pamrc_ridge``).
"""

from __future__ import annotations

import json
from typing import Any, Tuple

import numpy as np
import pytest

import pamrc

rpy = pytest.importorskip(
    "reservoirpy", minversion="0.4.2", reason='ReservoirPy 0.4.2 is not installed: pip install "pamrc[reservoirpy]"'
)

from reservoirpy.nodes import RLS, Ridge  # noqa: E402

from pamrc.reservoirpy import PamNode, pamrc_ridge, standard_scale  # noqa: E402

#: Relative agreement asked for (issue 26).
REL_TOL = 1e-6
TAU_S = 0.1


def rel(a: Any, b: Any) -> float:
    """max |a - b| / max |b|."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-300))


def nmse(y: Any, target: Any) -> float:
    """Paper Eq. 8: mean squared error over the target's variance."""
    y, target = np.asarray(y).reshape(-1), np.asarray(target).reshape(-1)
    return float(np.mean((y - target) ** 2) / np.var(target))


def sine_mpa(n: int, period_s: float = 1.2, offset: int = 0) -> np.ndarray:
    """0.3 + 0.2 sin(2 pi t / period), MPa, at t = k tau."""
    k = np.arange(offset, offset + n)
    return 0.3 + 0.2 * np.sin(2 * np.pi * k * TAU_S / period_s)


def ridge_reference(x: np.ndarray, y: np.ndarray, lam: float) -> Tuple[np.ndarray, np.ndarray]:
    """ridge.rs's ``solve`` in numpy: z-scored, centred normal equations plus lambda I,
    back to raw units (K x D weights, K intercepts)."""
    mean, sd = standard_scale(x)
    z = (x - mean) / sd
    yc = y - y.mean(axis=0)
    beta = np.linalg.solve(z.T @ z + lam * np.eye(x.shape[1]), z.T @ yc)
    w = beta / sd[:, None]
    return w.T, y.mean(axis=0) - mean @ w


def synthetic(seed: int, rows: int = 500, dim: int = 6) -> Tuple[np.ndarray, np.ndarray]:
    """States with very different column scales (as a rig's MPa, N and mm are) and a
    constant column, targets a linear map of them plus noise."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(rows, dim)) * np.array([0.01, 1.0, 100.0, 5.0, 0.3, 1.0])[:dim] + np.arange(dim)
    x[:, -1] = 2.5
    y = x @ rng.normal(size=(dim, 2)) + 0.1 * rng.normal(size=(rows, 2)) + 3.0
    return x, y


# ----------------------------------------------------------------------------------------
# Without a server
# ----------------------------------------------------------------------------------------


def test_reservoirpy_is_the_pinned_release():
    assert rpy.__version__ == "0.4.2", f"the conventions here were read from ReservoirPy 0.4.2, found {rpy.__version__}"


@pytest.mark.parametrize("lam", [1e-6, 1e-2, 1.0, 100.0])
def test_pamrc_ridge_is_ridge_rs_solve(lam):
    x, y = synthetic(1)
    node = pamrc_ridge(x, y, lam)
    w, b = ridge_reference(x, y, lam)
    assert rel(np.asarray(node.Wout).T, w) < 1e-9 and rel(node.bias, b) < 1e-9
    # The constant column keeps sigma = 1 and weight 0, as in ridge.rs.
    assert np.allclose(np.asarray(node.Wout)[-1], 0.0, atol=1e-12)
    assert rel(node.run(x), x @ w.T + b) < 1e-9


def test_reservoirpy_ridge_on_raw_states_is_pamrc_with_a_lambda_per_column():
    """The documented mapping the other way: ReservoirPy's ``Ridge(ridge=r)`` on raw
    states penalises column j like pamrc's z-scored fit with lambda_j = r sigma_j^2, which
    is why pamrc_ridge rescales instead."""
    x, y = synthetic(2)
    x = x[:, :-1]
    r = 0.5
    raw = Ridge(ridge=r).fit(x, y)
    mean, sd = standard_scale(x)
    z = (x - mean) / sd
    beta = np.linalg.solve(z.T @ z + np.diag(r / sd**2), z.T @ (y - y.mean(axis=0)))
    assert rel(np.asarray(raw.Wout), beta / sd[:, None]) < 1e-9
    assert rel(np.asarray(raw.Wout), np.asarray(pamrc_ridge(x, y, r).Wout)) > 1e-3  # not the same fit


def test_readout_to_reservoirpy_and_back():
    doc = {
        "format": "pamrc.readout.v1",
        "owner": "alice",
        "rigs": ["sim-0"],
        "sensors": ["pressure", "length"],
        "subsamples": 2,
        "clamp_mpa": [0.0, 0.5],
        "readout": {"dim": 4, "outputs": 1, "weights": [1.0, -2.0, 0.5, 3.0], "bias": [0.25], "lambda": 1e-3},
    }
    ro = pamrc.Readout(json=json.dumps(doc), state_dim=4, outputs=1, lambda_=1e-3, document=doc, owner="alice")
    node = ro.to_reservoirpy(name="readout")
    assert np.asarray(node.Wout).shape == (4, 1) and node.ridge == 1e-3 and node.name == "readout"
    x = np.random.default_rng(0).normal(size=(7, 4))
    assert rel(node.run(x), ro.predict(x)) < 1e-15
    back = pamrc.Readout.from_reservoirpy(node, ro)
    assert back.document["sensors"] == ["pressure", "length"] and back.document["subsamples"] == 2
    assert back.document["format"] == "pamrc.readout.v1" and back.owner == "alice"
    assert np.array_equal(back.weights, ro.weights) and np.array_equal(back.bias, ro.bias)
    assert json.loads(back.json)["readout"]["weights"] == [1.0, -2.0, 0.5, 3.0]
    # A node fitted in ReservoirPy (Wout D x K, bias K) becomes K x D weights.
    x, y = synthetic(3, dim=4)
    fitted = Ridge(ridge=1e-3).fit(x, y)
    two = pamrc.Readout.from_reservoirpy(fitted, sensors=["pressure", "length"], subsamples=2)
    assert two.weights.shape == (2, 4) and rel(two.predict(x), fitted.run(x)) < 1e-12
    with pytest.raises(ValueError, match="no fitted Wout"):
        pamrc.Readout.from_reservoirpy(Ridge(ridge=1.0))
    with pytest.raises(ValueError, match="like=session.readout"):
        pamrc.Readout.from_reservoirpy(fitted)


# ----------------------------------------------------------------------------------------
# Against the shared server
# ----------------------------------------------------------------------------------------


def replayed(session: pamrc.Session, first: int, steps: int) -> Tuple[np.ndarray, np.ndarray]:
    """States and targets of steps first .. first + steps - 1 of a recording session, from
    the recording (every step, in order)."""
    states, targets = [], []
    with session.steps(include_state=True, from_step=first, idle_timeout_s=30.0) as stream:
        for ev in stream:
            assert ev.n == first + len(states), (ev.n, first, len(states))
            states.append(ev.state)
            targets.append(ev.target)
            if len(states) == steps:
                break
    return np.asarray(states), np.asarray(targets)


@pytest.mark.parametrize("lam", [1e-2, 1.0])
def test_server_ridge_and_reservoirpy_ridge_give_the_same_weights_and_nmse(client, rig_ids, lam):
    u = sine_mpa(2601)
    with client.create_session(rig_ids[0], record=True, reset_seed=11) as s:
        s.washout(pamrc.Sequence(u[:600]), 600)
        first = s.collect(pamrc.Sequence(u[600:]), 2000).first_step
        fit = s.train(lam)
        doc = s.readout()
        x, y = replayed(s, first, 2000)
    assert x.shape == (2000, 20) and y.shape == (2000, 1)
    assert np.array_equal(y[:, 0], u[601:2601]), "the collected target is the next input"
    node = pamrc_ridge(x, y, lam)
    assert fit.lambda_ == lam and fit.rows == 2000
    assert rel(np.asarray(node.Wout).T, doc.weights) < REL_TOL, (lam, rel(np.asarray(node.Wout).T, doc.weights))
    assert rel(node.bias, doc.bias) < REL_TOL
    # The same NMSE (Eq. 8) on the training rows: the server's, ReservoirPy's outputs', and
    # the readout document's (Readout.to_reservoirpy) outputs'.
    ours = nmse(node.run(x), y)
    assert abs(ours - fit.train_nmse[0]) <= REL_TOL * fit.train_nmse[0] + 1e-15, (ours, fit.train_nmse)
    assert abs(nmse(doc.to_reservoirpy().run(x), y) - ours) <= REL_TOL * ours
    # And ReservoirPy's own Ridge on the z-scored states is that fit (pamrc_ridge's recipe).
    mean, sd = standard_scale(x)
    direct = Ridge(ridge=lam).fit((x - mean) / sd, y)
    assert rel(np.asarray(direct.Wout).T / sd, doc.weights) < REL_TOL


def test_pam_node_is_a_reservoir_of_a_reservoirpy_model(client, rig_ids):
    u = sine_mpa(3401)
    with PamNode.create(client, rig_ids[1], reset_seed=5, name="pam") as pam:
        assert (pam.input_dim, pam.output_dim) == (1, 20)
        s = pam.session
        readout = Ridge(ridge=1e-6, name="readout")
        model = pam >> readout
        fit_first = s.refresh().steps
        before = dict(client.rpc_counts)
        model.fit(u[:2000, None], u[1:2001, None], warmup=200)
        sent = {k: v - before.get(k, 0) for k, v in client.rpc_counts.items() if v != before.get(k, 0)}
        # One Run and one StreamSteps for 2,000 steps, not a call per step.
        assert sent == {"/pamrc.v1.Sessions/Run": 1, "/pamrc.v1.Sessions/StreamSteps": 1}, sent
        # The states the model was fitted on are every step of the phase, in order: the
        # recording has the same ones, and fitting them again gives the same weights.
        x, _ = replayed(s, fit_first, 2000)
        again = Ridge(ridge=1e-6).fit(x[200:], u[201:2001, None])
        assert rel(readout.Wout, again.Wout) < 1e-12 and rel(readout.bias, again.bias) < 1e-12
        # Run on: the rig carries on from where the fit left it.
        y = model.run(u[2000:3400, None])
        assert y.shape == (1400, 1) and pam.steps_driven == 3400
        score = nmse(y[100:], u[2101:3401])
        print(f"PamNode >> Ridge: one-step-ahead NMSE {score:.2e}")
        assert score < 0.01, score
        # The fitted readout runs server-side too.
        put = pam.put_readout(readout)
        assert np.array_equal(s.readout().weights, np.asarray(readout.Wout).T) and put.state_dim == 20


def test_pam_node_rejects_what_the_rig_cannot_take(client, rig_ids):
    with client.create_session(rig_ids[0], reset_seed=1) as s:
        with pytest.raises(ValueError, match="record=True"):
            PamNode(s)
    with PamNode.create(client, rig_ids[0], reset_seed=1) as pam:
        with pytest.raises(ValueError, match="feature dimension"):
            pam.run(np.zeros((10, 2)))  # ReservoirPy's own check
        with pytest.raises(pamrc.InvalidArgument, match="T x 1 pressures"):
            pam.drive(np.zeros((10, 2)))
        with pytest.raises(pamrc.InvalidArgument, match="pressure limits"):
            pam.drive(np.full(5, 9.0))
        assert pam.run(np.full((3, 1), 0.2)).shape == (3, 20)  # the node still works


def test_pam_node_learns_online_in_reservoirpy(client, rig_ids):
    """``pam >> RLS()``: ReservoirPy's online learning, one step at a time through the rig;
    the same as RLS on the states the recording kept."""
    u = sine_mpa(401)
    with PamNode.create(client, rig_ids[1], reset_seed=6) as pam:
        pam.run(u[:100, None])  # washout
        first = pam.session.refresh().steps
        rls = RLS(alpha=1e-2, forgetting=0.999)
        model = pam >> rls
        model.partial_fit(u[100:400, None], u[101:401, None])
        x, _ = replayed(pam.session, first, 300)
    ref = RLS(alpha=1e-2, forgetting=0.999)
    ref.partial_fit(x, u[101:401, None])
    assert rel(rls.Wout, ref.Wout) < 1e-12 and rel(rls.bias, ref.bias) < 1e-12

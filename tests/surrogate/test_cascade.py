"""CascadeEnsemble: a state network feeding a committee (enginecal.surrogate.cascade)."""

from __future__ import annotations

import numpy as np
import pytest

from enginecal.surrogate import CascadeEnsemble, MLPSurrogate, error_metrics


def _table(n, seed):
    rng = np.random.default_rng(seed)
    x1 = rng.uniform(0.0, 1.0, n)
    x2 = rng.uniform(0.0, 1.0, n)
    cmv = np.where(rng.uniform(size=n) < 0.5, "blocked", "unblocked").astype(object)
    state = 1.0 + x1 * x2 + 0.3 * (cmv == "blocked")  # e.g. a manifold pressure
    y = np.exp(0.8 * state + 0.3 * x1)  # a positive output of the inputs and the state
    return {"x1": x1, "x2": x2, "cmv": cmv, "state": state, "y": y}


@pytest.fixture(scope="module")
def fitted():
    t = _table(300, 0)
    m = CascadeEnsemble(("state",), n_members=3, hidden=(5, 5), feature_hidden=(5, 5),
                        max_epochs=150, seed=1)
    return m.fit(t, "y", inputs=["x1", "x2", "cmv"]), t


def test_cascade_learns_a_function_of_its_inputs(fitted):
    m, _ = fitted
    test = _table(200, 5)
    ok = error_metrics(test["y"], m.predict(test), 0.02)["within"]
    assert ok > 0.95
    assert m.input_names_ == ["x1", "x2", "cmv"]
    assert m.structure_ == "state:3-5-5-1 → 3×4-5-5-1"
    # members take the inputs and the predicted state
    assert m.members_[0].feature_names_in_ == ["x1", "x2", "cmv", "state_net"]


def test_gradient_is_the_chain_rule_through_every_network(fitted):
    m, _ = fitted
    pts = _table(5, 9)
    g = m.predict_gradient(pts)
    for j, name in enumerate(("x1", "x2")):
        h = 1e-6
        up, dn = dict(pts), dict(pts)
        up[name] = pts[name] + h
        dn[name] = pts[name] - h
        fd = (m.predict(up) - m.predict(dn)) / (2 * h)
        np.testing.assert_allclose(g[:, j], fd, rtol=1e-5, atol=1e-7)
    assert np.all(g[:, 2] == 0.0)  # the CMV switch has no derivative
    # the compiled one-point path agrees with the table path
    M = m._matrix(pts)
    for i in range(len(M)):
        v, gi = m.value_and_gradient(M[i])
        assert v == pytest.approx(m.predict(pts)[i], rel=1e-12)
        np.testing.assert_allclose(gi[:2], g[i, :2], rtol=1e-10, atol=1e-12)


def test_committee_spread_marks_extrapolation(fitted):
    m, t = fitted
    assert m.in_domain(t).mean() > 0.98
    far = {"x1": np.array([0.5, 1.0]), "x2": np.array([0.5, 1.6]),
           "cmv": np.array(["blocked", "blocked"], dtype=object)}
    inside = m.in_domain(far)
    assert inside[0] and not inside[1]  # x2 outside its training range
    assert m.spread(far)[0] <= m.spread_limit_


def test_save_load_round_trip(fitted, tmp_path):
    m, t = fitted
    p = m.save(tmp_path / "c.json")
    m2 = CascadeEnsemble.load(p)
    np.testing.assert_array_equal(m2.predict(t), m.predict(t))
    np.testing.assert_array_equal(m2.in_domain(t), m.in_domain(t))
    assert m2.spread_limit_ == m.spread_limit_ and m2.structure_ == m.structure_
    # every network's domain is rebuilt from the training inputs kept once in the file
    for a, b in [(m.domain_, m2.domain_), (m.members_[0].domain_, m2.members_[0].domain_),
                 (m.feature_networks_["state"].domain_, m2.feature_networks_["state"].domain_)]:
        assert a.threshold == b.threshold
        np.testing.assert_array_equal(a.points, b.points)


def test_bad_parameters_are_one_line_errors():
    t = _table(50, 0)
    with pytest.raises(ValueError, match="n_members"):
        CascadeEnsemble(("state",), n_members=0).fit(t, "y", inputs=["x1", "x2", "cmv"])
    with pytest.raises(ValueError, match="missing column"):
        CascadeEnsemble(("pressure",)).fit(t, "y", inputs=["x1", "x2", "cmv"])
    with pytest.raises(ValueError, match="feature_transforms"):
        CascadeEnsemble(("state",), feature_transforms={"state": "sqrt"}).fit(
            t, "y", inputs=["x1", "x2", "cmv"])


def test_one_member_reduces_to_one_network():
    t = _table(200, 2)
    m = CascadeEnsemble(("state",), n_members=1, hidden=(4, 4), feature_hidden=(4, 4),
                        max_epochs=60).fit(t, "y", inputs=["x1", "x2", "cmv"])
    assert isinstance(m.members_[0], MLPSurrogate)
    assert np.all(m.spread(t) == 0.0)


def test_the_search_judges_the_committee():
    t = _table(300, 3)
    crit = __import__("enginecal.surrogate", fromlist=["ErrorCriterion"]).ErrorCriterion(
        tolerance=0.02, fraction=0.9)
    m = CascadeEnsemble(("state",), n_members=2, feature_hidden=(5, 5), start=2,
                        max_hidden=6, max_epochs=100, criterion=crit).fit(
        t, "y", inputs=["x1", "x2", "cmv"])
    hist = m.search_["history"]
    assert hist and all(r["restart"] == "2 members" for r in hist)
    assert m.search_["met"] == hist[-1]["accepted"]
    assert m.members_[0].structure_ == hist[-1]["structure"] or not m.search_["met"]


def test_a_small_table_gets_state_networks_it_can_fit():
    t = _table(40, 4)
    m = CascadeEnsemble(("state",), n_members=1, hidden=(2, 2), feature_hidden=(12, 12),
                        max_epochs=20).fit(t, "y", inputs=["x1", "x2", "cmv"])
    assert m.feature_networks_["state"].n_parameters_ <= 40


def test_committee_network_is_exactly_the_members_mean():
    """committee_network: one network whose output is the mean of its members' (in ln y for a
    log output), with the chain-rule gradient of that mean; members of another table are
    refused."""
    from enginecal.surrogate import committee_network

    t = _table(200, 5)
    for transform in ("identity", "log"):
        ms = [MLPSurrogate((4, 3), n_restarts=1, max_epochs=40, seed=s,
                           output_transform=transform).fit(t, "y", inputs=["x1", "x2", "cmv"])
              for s in (1, 2, 3)]
        c = committee_network(ms, t, "y")
        assert c.hidden == (12, 9) and c.structure_ == "3-12-9-1"
        q = _table(50, 6)
        each = np.array([m.predict(q) for m in ms])
        mean = np.exp(np.log(each).mean(axis=0)) if transform == "log" else each.mean(axis=0)
        np.testing.assert_allclose(c.predict(q), mean, rtol=1e-12)
        g = np.mean([m.predict_gradient(q) / (m.predict(q)[:, None] if transform == "log"
                                               else 1.0) for m in ms], axis=0)
        g = g * (mean[:, None] if transform == "log" else 1.0)
        np.testing.assert_allclose(c.predict_gradient(q), g, rtol=1e-9, atol=1e-12)
        assert np.array_equal(c.in_domain(q), ms[0].in_domain(q))
        assert c.train_rmse_ < max(m.train_rmse_ for m in ms)
    other = MLPSurrogate((4, 3), n_restarts=1, max_epochs=20).fit(
        _table(150, 7), "y", inputs=["x1", "x2", "cmv"])
    with pytest.raises(ValueError, match=r"members\[1\]"):
        committee_network([ms[0], other])


def test_state_committee_feeds_the_cascade_and_survives_save(tmp_path):
    t = _table(300, 8)
    kw = dict(n_members=2, hidden=(4, 4), feature_hidden=(4, 4), max_epochs=60, seed=2)
    one = CascadeEnsemble(("state",), **kw).fit(t, "y", inputs=["x1", "x2", "cmv"])
    four = CascadeEnsemble(("state",), feature_members=4, feature_max_epochs=80, **kw).fit(
        t, "y", inputs=["x1", "x2", "cmv"])
    assert four.feature_networks_["state"].hidden == (16, 16)
    # the committee state is the better state network on fresh rows
    q = _table(400, 9)
    err = [np.sqrt(np.mean((m.feature_networks_["state"].predict(q) - q["state"]) ** 2))
           for m in (one, four)]
    assert err[1] < err[0]
    path = tmp_path / "c.json"
    four.save(path)
    back = CascadeEnsemble.load(path)
    assert back.feature_members == 4 and back.feature_max_epochs == 80
    np.testing.assert_array_equal(back.predict(q), four.predict(q))
    with pytest.raises(ValueError, match="feature_members"):
        CascadeEnsemble(("state",), feature_members=0).fit(t, "y", inputs=["x1", "x2", "cmv"])

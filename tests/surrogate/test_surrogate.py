"""MLP surrogate: network derivatives, LM training, search, domain, files, ONNX, bad data."""

from __future__ import annotations

import itertools
import json
import warnings

import numpy as np
import pytest

from enginecal.surrogate import (
    ErrorCriterion,
    MLPSurrogate,
    error_metrics,
    export_onnx,
    load_model,
    save_model,
    split_indices,
    structure_search,
)
from enginecal.surrogate import network as net


def smooth(X):
    """A smooth positive test function of 5 inputs in [-1, 1] (range ~1.5..5)."""
    return (np.exp(0.5 * X[:, 0]) * (1 + 0.3 * np.sin(2 * X[:, 1])) + X[:, 2] * X[:, 3]
            + 0.2 * X[:, 4] ** 2 + 2.0)


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(1)
    X = rng.uniform(-1, 1, (700, 5))
    return X, smooth(X)


@pytest.fixture(scope="module")
def fitted(data):
    X, y = data
    return MLPSurrogate((8, 8), n_restarts=2, max_epochs=150, seed=3).fit(X[:500], y[:500])


def test_weight_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    w = net.init_nguyen_widrow(rng, 3, 4, 5)
    x = rng.uniform(-1, 1, (7, 3))
    _, J = net.weight_jacobian(w, x, 4, 5)
    h = 1e-6
    for k in range(len(w)):
        d = np.zeros_like(w)
        d[k] = h
        fd = (net.forward(w + d, x, 4, 5) - net.forward(w - d, x, 4, 5)) / (2 * h)
        np.testing.assert_allclose(J[:, k], fd, rtol=1e-6, atol=1e-8)


def test_input_gradient_matches_finite_differences(fitted, data):
    X = data[0][:20]
    g = fitted.gradient(X)
    h = 1e-6
    for j in range(X.shape[1]):
        d = np.zeros(X.shape[1])
        d[j] = h
        fd = (fitted.predict(X + d) - fitted.predict(X - d)) / (2 * h)
        np.testing.assert_allclose(g[:, j], fd, rtol=1e-5, atol=1e-7)
    for i in range(5):  # the compiled one-point kernel gives the same value and gradient
        v, gi = fitted.value_and_gradient(X[i])
        assert v == pytest.approx(fitted.predict(X[i:i + 1])[0], rel=1e-12)
        np.testing.assert_allclose(gi, g[i], rtol=1e-10, atol=1e-12)


def test_lm_learns_a_smooth_function(fitted, data):
    X, y = data
    m = error_metrics(y[500:], fitted.predict(X[500:]))
    assert m["rel_rmse"] < 5e-3
    assert m["within"] == 1.0
    assert fitted.score(X[500:], y[500:]) > 0.999
    assert fitted.structure_ == "5-8-8-1"
    assert fitted.n_parameters_ == 5 * 8 + 8 + 8 * 8 + 8 + 8 + 1
    assert len(fitted.records_) == 2 and all(r.epochs > 10 for r in fitted.records_)
    # msereg decreases monotonically (LM only accepts improving steps)
    h = fitted.records_[0].perf_history
    assert all(b <= a for a, b in itertools.pairwise(h))


def test_same_seed_same_network(data):
    X, y = data
    a = MLPSurrogate((4, 4), n_restarts=1, max_epochs=20, seed=7).fit(X[:300], y[:300])
    b = MLPSurrogate((4, 4), n_restarts=1, max_epochs=20, seed=7).fit(X[:300], y[:300])
    c = MLPSurrogate((4, 4), n_restarts=1, max_epochs=20, seed=8).fit(X[:300], y[:300])
    np.testing.assert_array_equal(a.weights_, b.weights_)
    assert not np.array_equal(a.weights_, c.weights_)


def test_gamma_below_one_shrinks_the_weights(data):
    X, y = data
    plain = MLPSurrogate((6, 6), gamma=1.0, n_restarts=1, max_epochs=80, seed=2).fit(X, y)
    reg = MLPSurrogate((6, 6), gamma=0.9, n_restarts=1, max_epochs=80, seed=2).fit(X, y)
    assert np.mean(reg.weights_ ** 2) < 0.5 * np.mean(plain.weights_ ** 2)


def test_early_stopping_on_noisy_data():
    rng = np.random.default_rng(5)
    X = rng.uniform(-1, 1, (400, 2))
    y = X[:, 0] + 3.0 + 0.3 * rng.standard_normal(400)
    m = MLPSurrogate((12, 12), n_restarts=1, max_epochs=300, early_stopping=True,
                     seed=1).fit(X, y)
    r = m.records_[0]
    assert r.stop_reason == "validation" and r.epochs < 300
    assert r.validation_mse is not None


def test_lm_beats_sklearn_lbfgs_on_the_same_structure(data):
    """LM reaches a lower test error than MLPRegressor(lbfgs), same data and structure."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.neural_network import MLPRegressor

    X, y = data
    lm = MLPSurrogate((8, 8), n_restarts=1, max_epochs=150, seed=0).fit(X[:500], y[:500])
    lo, hi = X[:500].min(0), X[:500].max(0)
    ylo, yhi = y[:500].min(), y[:500].max()
    xn = lambda A: (A - lo) * 2 / (hi - lo) - 1  # noqa: E731 (same normalisation as LM)
    sk = MLPRegressor(hidden_layer_sizes=(8, 8), activation="tanh", solver="lbfgs",
                      alpha=0.0, max_iter=2000, tol=0.0, random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        sk.fit(xn(X[:500]), (y[:500] - ylo) * 2 / (yhi - ylo) - 1)
    sk_pred = (sk.predict(xn(X[500:])) + 1) * (yhi - ylo) / 2 + ylo
    e_lm = error_metrics(y[500:], lm.predict(X[500:]))["rmse"]
    e_sk = error_metrics(y[500:], sk_pred)["rmse"]
    assert e_lm < e_sk


def test_split_is_reproducible_and_stratified():
    g = np.array([0] * 80 + [1] * 20)
    a = split_indices(100, 0.2, 4, g)
    b = split_indices(100, 0.2, 4, g)
    np.testing.assert_array_equal(a[1], b[1])
    assert np.sum(g[a[1]] == 1) == 4 and np.sum(g[a[1]] == 0) == 16
    assert len(np.intersect1d(a[0], a[1])) == 0 and len(a[0]) + len(a[1]) == 100


def test_structure_search_grows_until_the_criterion_holds(data):
    X, y = data
    cols = {f"x{k}": X[:, k] for k in range(5)} | {"y": y}
    res = structure_search(cols, "y", inputs=[f"x{k}" for k in range(5)], start=1, step=1,
                           max_hidden=8, n_restarts=2, max_epochs=100,
                           criterion=ErrorCriterion(tolerance=0.01, fraction=0.95), seed=0)
    assert res.met
    sizes = [int(h["structure"].split("-")[1]) for h in res.history]
    assert sizes == sorted(sizes) and sizes[0] == 1  # started small, grew by one
    assert res.structure == res.history[-1]["structure"]
    last = res.history[-1]["structure"]
    assert not any(h["accepted"] for h in res.history if h["structure"] != last)
    assert res.test_metrics["within"] >= 0.95
    assert res.test_metrics["rmse"] <= 1.5 * res.train_metrics["rmse"]


def test_structure_search_rejects_overfitted_networks():
    rng = np.random.default_rng(2)
    X = rng.uniform(-1, 1, (150, 2))
    y = 10.0 + rng.standard_normal(150)  # pure noise: any fit beyond the mean is overfitting
    res = structure_search(X, y, start=3, max_hidden=4, n_restarts=1, max_epochs=200,
                           criterion=ErrorCriterion(tolerance=0.5, fraction=0.9,
                                                    overfit_ratio=1.05), seed=0)
    assert not res.met
    assert any("overfitted" in h["reason"] for h in res.history)


def test_domain_flags_out_of_range_and_holes():
    rng = np.random.default_rng(3)
    X = rng.uniform(0, 1, (600, 2))
    X = X[(X[:, 0] < 0.4) | (X[:, 0] > 0.6) | (X[:, 1] < 0.4) | (X[:, 1] > 0.6)]  # a hole
    m = MLPSurrogate((3, 3), n_restarts=1, max_epochs=5).fit(X, X[:, 0] + X[:, 1] + 1)
    assert m.in_domain(X).mean() > 0.99
    q = np.array([[0.2, 0.2], [1.5, 0.5], [0.5, 0.5]])
    np.testing.assert_array_equal(m.in_domain(q), [True, False, False])
    reasons = m.domain_.reasons(q, m.feature_names_in_)
    assert reasons[0] == "" and "outside the training range" in reasons[1]
    assert "nearest training point" in reasons[2]
    with pytest.raises(ValueError, match=r"^row 0: x0 = 1.5 outside the training range"):
        m.check_domain(q[1:2])


def test_categorical_levels_outside_training_are_flagged():
    rng = np.random.default_rng(4)
    n = 300
    rpm = rng.uniform(600, 6500, n)
    cmv = np.where(rpm < 3000, rng.choice(["unblocked", "blocked"], n), "unblocked")
    t = {"rpm": rpm, "cmv": cmv.astype(object), "y": rpm / 1000 + (cmv == "blocked") + 1}
    m = MLPSurrogate((3, 3), n_restarts=1, max_epochs=30).fit(t, "y", inputs=["rpm", "cmv"])
    assert m.categories_ == {"cmv": ["unblocked", "blocked"]}
    q = {"rpm": np.array([2000.0, 6000.0, 6000.0]),
         "cmv": np.array(["blocked", "unblocked", "blocked"], dtype=object)}
    np.testing.assert_array_equal(m.in_domain(q), [True, True, False])
    with pytest.raises(ValueError, match=r"^cmv: row 0 = 'open': allowed"):
        m.predict({"rpm": np.array([1000.0]), "cmv": np.array(["open"], dtype=object)})


@pytest.mark.parametrize("ext", ["json", "npz"])
def test_save_load_predict_identical(fitted, data, tmp_path, ext):
    path = save_model(fitted, tmp_path / f"m.{ext}", extra={"note": "test"})
    m2 = load_model(path)
    X = data[0]
    np.testing.assert_array_equal(m2.predict(X), fitted.predict(X))
    np.testing.assert_array_equal(m2.gradient(X[:5]), fitted.gradient(X[:5]))
    np.testing.assert_array_equal(m2.in_domain(X[:50]), fitted.in_domain(X[:50]))
    assert m2.structure_ == "5-8-8-1" and m2.extra_ == {"note": "test"}
    assert not list(tmp_path.glob(".*tmp*"))


def test_onnx_export_matches(fitted, data, tmp_path):
    import onnxruntime as ort

    path = export_onnx(fitted, tmp_path / "m.onnx")
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    X = data[0]
    y = sess.run(None, {"x": X})[0][:, 0]
    np.testing.assert_allclose(y, fitted.predict(X), rtol=1e-6)
    assert sess.get_modelmeta().custom_metadata_map["structure"] == "5-8-8-1"


def test_bad_model_files(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps({"format": "other"}))
    with pytest.raises(ValueError, match=r"format 'other': not an enginecal surrogate"):
        load_model(p)
    p.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_model(p)
    with pytest.raises(ValueError, match="file not found"):
        load_model(tmp_path / "none.json")


def one_line(exc) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_bad_training_data():
    rng = np.random.default_rng(0)
    t = {"a": rng.uniform(size=50), "b": rng.uniform(size=50), "y": rng.uniform(size=50)}
    m = MLPSurrogate((2, 2), max_epochs=2, n_restarts=1)
    with pytest.raises(ValueError) as e:
        m.fit(t, "y", inputs=["a", "c"])
    assert one_line(e).startswith("columns: 'c' missing")
    t_nan = dict(t, b=np.where(np.arange(50) == 7, np.nan, t["b"]))
    with pytest.raises(ValueError) as e:
        m.fit(t_nan, "y", inputs=["a", "b"])
    assert one_line(e).startswith("b: row 7 = nan: inputs must be finite")
    with pytest.raises(ValueError) as e:
        m.fit(dict(t, y=np.full(50, 3.0)), "y", inputs=["a", "b"])
    assert one_line(e).startswith("y: constant 3.0: the output must vary")
    with pytest.raises(ValueError) as e:
        MLPSurrogate((18, 18)).fit(t, "y", inputs=["a", "b"])
    assert one_line(e) == ("data: 50 training rows: a 2-18-18-1 network has 415 parameters; "
                           "at least 415 rows are needed (or a smaller structure)")
    with pytest.raises(ValueError) as e:
        MLPSurrogate((2, 2), gamma=1.5).fit(t, "y", inputs=["a", "b"])
    assert one_line(e).startswith("gamma: 1.5: must be within (0, 1]")


def _as_version_1(d: dict) -> dict:
    """A saved model in the layout of version 1 (earlier enginecal): one flat object."""
    s = d["state"]
    return {"format": d["format"], "version": 1, "enginecal_version": "0.1.0",
            "structure": s["structure"], "hidden": d["params"]["hidden"],
            "inputs": s["inputs"], "output": s["output"], "categories": s["categories"],
            "x_lo": s["x_lo"], "x_hi": s["x_hi"], "y_lo": s["y_lo"], "y_hi": s["y_hi"],
            "weights": s["weights"], "train_rmse": s["train_rmse"],
            "params": {k: v for k, v in d["params"].items() if k not in ("inputs", "output")},
            "domain": s["domain"], "extra": s["extra"]}


def test_version_1_files_still_load(fitted, data, tmp_path):
    p = tmp_path / "v1.json"
    p.write_text(json.dumps(_as_version_1(json.loads(save_model(fitted, tmp_path / "m.json")
                                                     .read_text()))))
    m1 = load_model(p)
    X = data[0]
    np.testing.assert_array_equal(m1.predict(X), fitted.predict(X))
    np.testing.assert_array_equal(m1.in_domain(X[:50]), fitted.in_domain(X[:50]))
    assert m1.get_params() == fitted.get_params()
    assert json.loads(m1.save(tmp_path / "v2.json").read_text())["version"] == 2


# ------------------------------------------------------------------ log output transform
def _skewed_table(n=300, seed=3):
    rng = np.random.default_rng(seed)
    a, b = rng.uniform(-1.0, 1.0, n), rng.uniform(0.0, 1.0, n)
    return {"a": a, "b": b, "y": 10.0 * np.exp(2.0 * a + b * b)}  # 1.4 .. 200, skewed


def test_log_output_fits_relative_errors_and_its_gradients_are_exact():
    t = _skewed_table()
    m = MLPSurrogate((6, 6), n_restarts=2, max_epochs=200, seed=0, output_transform="log")
    m.fit(t, "y", inputs=["a", "b"])
    rel = m.predict(t) / t["y"] - 1.0
    assert np.max(np.abs(rel)) < 0.02  # ln(y) is quadratic: a small net fits it everywhere
    x = np.array([0.3, 0.6])
    v, g = m.value_and_gradient(x)
    assert v == pytest.approx(float(m.predict({"a": 0.3, "b": 0.6})[0]), rel=1e-12)
    h = 1e-6
    fd = [(m.predict({"a": 0.3 + h * (j == 0), "b": 0.6 + h * (j == 1)})[0]
           - m.predict({"a": 0.3 - h * (j == 0), "b": 0.6 - h * (j == 1)})[0]) / (2 * h)
          for j in range(2)]
    np.testing.assert_allclose(g, fd, rtol=1e-6)
    np.testing.assert_allclose(m.predict_gradient({"a": 0.3, "b": 0.6})[0], fd, rtol=1e-6)
    assert m.train_rmse_ == pytest.approx(np.sqrt(np.mean((m.predict(t) - t["y"]) ** 2)))


def test_log_output_is_saved_and_refuses_a_non_positive_output(tmp_path):
    t = _skewed_table(120)
    m = MLPSurrogate((3, 3), n_restarts=1, max_epochs=30, output_transform="log")
    m.fit(t, "y", inputs=["a", "b"]).save(tmp_path / "m.json")
    back = MLPSurrogate.load(tmp_path / "m.json")
    assert back.output_transform == "log"
    np.testing.assert_array_equal(back.predict(t), m.predict(t))
    t["y"][5] = 0.0
    with pytest.raises(ValueError, match=r'^y: 0 \(row 5\): output_transform = "log" needs'):
        MLPSurrogate((3, 3), output_transform="log").fit(t, "y", inputs=["a", "b"])
    with pytest.raises(ValueError, match=r"^output_transform: 'sqrt': 'identity' or 'log'"):
        MLPSurrogate((3, 3), output_transform="sqrt").fit(t, "y", inputs=["a", "b"])


def test_structure_search_judges_on_the_given_test_rows():
    t = _skewed_table(200)
    res = structure_search(t, "y", inputs=["a", "b"], start=2, max_hidden=2, n_restarts=1,
                           max_epochs=20, test_index=list(range(150, 200)))
    assert res.test_metrics["n"] == 50 and res.train_metrics["n"] == 150
    assert list(res.test_index) == list(range(150, 200))
    with pytest.raises(ValueError, match=r"^test_index: 1 rows: need 1 \.\. 199 distinct"):
        structure_search(t, "y", inputs=["a", "b"], start=2, max_hidden=2, test_index=[200])


def test_log_output_is_held_near_its_training_range_far_outside():
    t = _skewed_table(200)
    m = MLPSurrogate((4, 4), n_restarts=1, max_epochs=60, output_transform="log")
    m.fit(t, "y", inputs=["a", "b"])
    far = {"a": 40.0, "b": -30.0}  # far outside: the linear output extrapolates
    lo, hi = m._log_bounds()
    v = float(m.predict(far)[0])
    assert np.exp(lo) * (1 - 1e-12) <= v <= np.exp(hi) * (1 + 1e-12)
    z = m.y_lo_ + (m.y_hi_ - m.y_lo_) * 0.5
    assert lo < z < hi and hi - m.y_hi_ == pytest.approx(0.1 * (m.y_hi_ - m.y_lo_))
    from enginecal.surrogate import network as net

    xn = m._normalise_x(np.array([[40.0, -30.0]]))
    z_raw = float((net.forward(m.weights_, xn, 4, 4)[0] + 1.0) * (m.y_hi_ - m.y_lo_) / 2.0
                  + m.y_lo_)
    assert v == pytest.approx(np.exp(min(max(z_raw, lo), hi)), rel=1e-12)
    vv, g = m.value_and_gradient(np.array([40.0, -30.0]))
    assert vv == pytest.approx(v, rel=1e-12)
    held = not lo <= z_raw <= hi
    assert np.all(g == 0.0) == held and np.all(m.predict_gradient(far) == 0.0) == held

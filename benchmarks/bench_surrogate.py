"""Benchmark: MLP surrogate training, structure search, evaluation latency, LM vs lbfgs.

Prints
* the Levenberg–Marquardt training time of a 5-18-18-1 network on 2000 samples (target
  ≤ 30 s) and its test error (SYSTEM.md §8 anchor: rel. test RMSE ≤ 2e-3),
* the structure-search time (Fig. 3-6) on the MAF reference campaign when one is given
  (``--runs``, a store or export; default: the bundled default-engine campaign if present),
* the latency of one evaluation with its input gradient of a 6-24-24-1 network (target
  ≤ 20 µs; numba compile time printed separately) and the batch throughput,
* LM against scikit-learn's MLPRegressor (lbfgs) on the same data and structure.

The 2000-sample set is a smooth engine-like function of five inputs (documented in
``_engine_like``) so that the figure does not depend on a campaign being present.

    python benchmarks/bench_surrogate.py [--runs STORE|FILE] [--json]
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np

from enginecal.surrogate import MLPSurrogate, error_metrics, structure_search

_DATA = Path(__file__).resolve().parents[1] / "src/enginecal/sensors/data"
BUNDLED = [_DATA / "maf_reference_runs.parquet", _DATA / "maf_reference2_runs.parquet"]


def _engine_like(n: int, seed: int):
    """Air-flow-like response: speed × MAP with cam and CMV interactions (kg/h scale)."""
    rng = np.random.default_rng(seed)
    rpm = rng.uniform(600, 6500, n)
    icl = rng.uniform(95, 135, n)
    ecl = rng.uniform(91, 131, n)
    map_kpa = rng.uniform(20, 101, n)
    cmv = rng.integers(0, 2, n).astype(float)
    ve = (0.9 - 0.25 * ((rpm - 3800) / 3000) ** 2 - 0.002 * (icl - 115) ** 2 / 4
          - 0.0015 * (icl - 115) * (ecl - 111) / 4 - cmv * 0.2 * np.clip((rpm - 2500) / 4000, 0, 1))
    y = 2.4e-3 * rpm / 120 * map_kpa * 1e3 / (287 * 300) * ve * 3600
    return np.column_stack([rpm, icl, ecl, map_kpa, cmv]), y


def _lbfgs(X, y, Xt, hidden, seed):
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.neural_network import MLPRegressor

    lo, hi, ylo, yhi = X.min(0), X.max(0), y.min(), y.max()
    xn = lambda A: (A - lo) * 2 / (hi - lo) - 1  # noqa: E731  (same scaling as LM)
    m = MLPRegressor(hidden_layer_sizes=hidden, activation="tanh", solver="lbfgs", alpha=0.0,
                     max_iter=3000, max_fun=30000, tol=0.0, random_state=seed)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        m.fit(xn(X), (y - ylo) * 2 / (yhi - ylo) - 1)
    dt = time.perf_counter() - t0
    return (m.predict(xn(Xt)) + 1) * (yhi - ylo) / 2 + ylo, dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, nargs="+", default=None)
    ap.add_argument("--no-search", action="store_true", help="skip the structure search")
    ap.add_argument("--epochs", type=int, default=300)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    res: dict = {}

    # 1. 5-18-18-1 on 2000 samples (1600 train / 400 test)
    X, y = _engine_like(2000, 0)
    m = MLPSurrogate((18, 18), n_restarts=1, max_epochs=args.epochs, seed=0)
    m.fit(X[:1600], y[:1600])
    met = error_metrics(y[1600:], m.predict(X[1600:]))
    res["train_5_18_18_1_2000_s"] = m.fit_seconds_
    res["train_5_18_18_1_epochs"] = m.records_[0].epochs
    res["lm_test_rel_rmse"] = met["rel_rmse"]
    res["lm_test_within_5pct"] = met["within"]
    p_sk, t_sk = _lbfgs(X[:1600], y[:1600], X[1600:], (18, 18), 0)
    res["lbfgs_test_rel_rmse"] = error_metrics(y[1600:], p_sk)["rel_rmse"]
    res["lbfgs_train_s"] = t_sk

    # 2. structure search on the MAF reference campaign
    bundled = BUNDLED if all(p.is_file() for p in BUNDLED) else None
    src = None if args.no_search else args.runs or bundled
    if src is not None:
        from enginecal.engines.spec import load_engine
        from enginecal.sensors.maf import REF_FEATURES, reference_training_table
        from enginecal.sensors.runs import read_runs

        runs, _ = read_runs(src)
        keep = ((np.abs(np.asarray(runs["p_amb_kpa"], float) - 101.325) <= 0.05)
                & (np.asarray(runs["imep_net_kpa"], float) > 0))  # as build_maf_sensor
        runs = {k: np.asarray(v)[keep] for k, v in runs.items()}
        table, sd = reference_training_table(runs, load_engine().geometry.displacement_m3)
        sr = structure_search(table, "speed_density_ve", inputs=list(REF_FEATURES), start=4,
                              n_restarts=3, max_epochs=args.epochs, seed=0, stratify="cmv")
        res["search_runs"] = len(runs["rpm"])
        res["search_structure"] = sr.structure
        res["search_criterion_met"] = sr.met
        res["search_s"] = sr.seconds
        res["search_trainings"] = len(sr.history)
        res["search_test_within_5pct"] = sr.test_metrics["within"]
        tr, te = sr.train_index, sr.test_index
        Xm = np.column_stack([np.asarray(table[k], float) if k != "cmv" else
                              (np.asarray(table[k]) == "blocked").astype(float)
                              for k in REF_FEATURES])
        yv = np.asarray(table["speed_density_ve"], float)
        h = int(sr.structure.split("-")[1])
        lm = MLPSurrogate((h, h), n_restarts=1, max_epochs=args.epochs, seed=0).fit(Xm[tr], yv[tr])
        p_sk, t_sk = _lbfgs(Xm[tr], yv[tr], Xm[te], (h, h), 0)
        res["maf_lm_test_rmse_kg_per_h"] = error_metrics(yv[te] * sd[te],
                                                         lm.predict(Xm[te]) * sd[te])["rmse"]
        res["maf_lm_train_s"] = lm.fit_seconds_
        res["maf_lbfgs_test_rmse_kg_per_h"] = error_metrics(yv[te] * sd[te],
                                                            p_sk * sd[te])["rmse"]
        res["maf_lbfgs_train_s"] = t_sk

    # 3. latency of one evaluation with gradient, 6-24-24-1
    rng = np.random.default_rng(1)
    X6 = rng.uniform(-1, 1, (900, 6))
    y6 = np.sin(X6).sum(1) + 5.0
    m6 = MLPSurrogate((24, 24), n_restarts=1, max_epochs=5, seed=0).fit(X6, y6)
    x = np.ascontiguousarray(X6[0])
    t0 = time.perf_counter()
    m6.value_and_gradient(x)  # first call: numba compile or cache load
    res["value_and_gradient_first_call_s"] = time.perf_counter() - t0
    n = 20000
    lat = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            m6.value_and_gradient(x)
        lat.append((time.perf_counter() - t0) / n * 1e6)
    res["value_and_gradient_6_24_24_1_us"] = float(np.median(lat))
    Xb = rng.uniform(-1, 1, (100_000, 6))
    m6.predict(Xb[:10])
    t0 = time.perf_counter()
    m6.predict(Xb)
    res["batch_predict_per_s"] = len(Xb) / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    m6.gradient(Xb)
    res["batch_gradient_per_s"] = len(Xb) / (time.perf_counter() - t0)

    if args.json:
        print(json.dumps(res))
        return
    print("MLP surrogate benchmark")
    print(f"  5-18-18-1, 2000 samples, LM: {res['train_5_18_18_1_2000_s']:.1f} s "
          f"({res['train_5_18_18_1_epochs']} epochs; target <= 30 s), test rel. RMSE "
          f"{res['lm_test_rel_rmse']:.2e}, {res['lm_test_within_5pct']:.1%} within ±5 %")
    print(f"  same data, sklearn MLPRegressor lbfgs: {res['lbfgs_train_s']:.1f} s, test rel. "
          f"RMSE {res['lbfgs_test_rel_rmse']:.2e}")
    if "search_s" in res:
        print(f"  structure search on {res['search_runs']} MAF reference runs: "
              f"{res['search_structure']} (criterion met: {res['search_criterion_met']}), "
              f"{res['search_trainings']} trainings in {res['search_s']:.0f} s, "
              f"{res['search_test_within_5pct']:.1%} of test runs within ±5 %")
        print(f"  MAF data, same structure: LM test RMSE {res['maf_lm_test_rmse_kg_per_h']:.3f} "
              f"kg/h in {res['maf_lm_train_s']:.1f} s; lbfgs "
              f"{res['maf_lbfgs_test_rmse_kg_per_h']:.3f} kg/h in {res['maf_lbfgs_train_s']:.1f} s")
    print(f"  6-24-24-1 value + gradient: {res['value_and_gradient_6_24_24_1_us']:.2f} µs per "
          f"call (target <= 20 µs); first call {res['value_and_gradient_first_call_s'] * 1e3:.0f}"
          " ms (numba compile or cache load)")
    print(f"  batch: {res['batch_predict_per_s']:.3g} predictions/s, "
          f"{res['batch_gradient_per_s']:.3g} gradients/s")


if __name__ == "__main__":
    main()

"""Regenerate the bundled calibration data of the default engine (src/enginecal/calibration/data).

1. runs (or resumes) the calibration campaign: plan ``calibration`` (dissertation eq. 5-3:
   700–6000 rpm, load fraction 0.05–1 of the row's own full load, ICL 100–130, ECL 91–126,
   spark 0–50, blocked CMV only at ≤ 3000 rpm and ≤ 400 kPa), ``--n`` rows (default 1000,
   seed 5) into ``work/calibration_campaign/calibration.sqlite`` — kill it at any time, the
   next call resumes — and exports it to ``calibration_runs.parquet``;
2. trains the inverse networks of §5.3 (``fuel_inverse.json``, ``map_inverse.json``,
   ``burn_inverse.json``) on it and on the sensor campaigns' reference-ambient runs inside
   the same domain (:mod:`enginecal.calibration.inverse`), each validated on 10 % of the
   calibration runs held out of its structure search, and draws their parity figure
   (Figs. 5-6 to 5-8) to ``docs/figures/calibration_parity.png``;
3. with ``--burn-sensor`` also rebuilds the sensors' burn-duration network
   (src/enginecal/sensors/data/burn_sensor.json) with the calibration runs added to its
   training data and its output learned on a log scale (two causes of its 80 %: its runs sat
   mostly at high MAP, where the MAF campaigns' throttle placement puts them, and the raw
   duration's long tail dominated the least squares). Not yet what is bundled: it raises the
   share within ±5 % (83 % of a hold-out that now includes the light loads) but a few
   extrapolated corners (late spark, early ICL) give errors of several times the duration,
   so the hold-out RMSE is 15° against the bundled sensor's 3.9°.

    python scripts/build_calibration_data.py [--campaigns 5:1000,6:1000] [--workers 2]
                                             [--skip-campaign] [--burn-sensor]

``--campaigns`` lists the sampled campaigns as ``seed:rows``; each has its own store
(``calibration.sqlite`` for seed 5, ``calibration_seed<S>.sqlite`` otherwise), and their runs
are bundled together in ``calibration_runs.parquet``. A second Latin hypercube of another seed
adds rows without disturbing the first (a larger hypercube of the same seed would not contain
the rows already run). ``--include-runs FILE`` adds runs exported earlier from a campaign whose
store is no longer at hand (e.g. a copy of the bundled ``calibration_runs.parquet``, to extend it
with ``--campaigns 6:1000`` alone).

The campaign takes about 10 s per row and worker on this kind of machine (each row runs at
wide-open throttle first, then at its load); step 2 a few minutes.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from enginecal.sensors.burn import CASCADE_SETTINGS

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "src/enginecal/calibration/data"
SENSOR_DATA = ROOT / "src/enginecal/sensors/data"
WORK = ROOT / "work/calibration_campaign"
FIGURES = ROOT / "docs/figures"
SEED = 5
CAMPAIGNS = "5:1000,6:1000"
"""The bundled campaigns (seed:rows): 1000 rows held 84 % of the burn network's hold-out within
±5 %, 788 training rows 88 % of it (the training fit is 99–100 %: the network is limited by
data, not by its structure), so a second hypercube of 1000 rows is added toward the
dissertation's 2000 runs."""
NETWORK_SETTINGS = {"seed": 0, "start": 8, "max_hidden": 20, "n_restarts": 3}
ROLE_SETTINGS = {"burn": {"max_hidden": 12}}
"""The burn cascade's members take eight inputs (the six and two predicted states); from 8 to
12 neurons per layer held out 94–96 % in a committee of six, larger ones less (variance)."""
"""The search starts at 8 neurons per layer (the dissertation's inverse networks were 6-12-12-1
and 6-24-24-1): from 4, the fuel network met the search's criterion at 6-5-5-1 on its 178
test runs but held out only 94.9 % within ±5 % (6-8-8-1 to 6-12-12-1: 96–98 %)."""
SEARCH_FRACTION = 0.97
"""The structure search accepts a network when 97 % of its test runs are within ±5 %, so that
the independent hold-out (~100 runs: ±2 % sampling error at 1 σ) meets the 95 % criterion
with a margin; searched to 95 %, the fuel and MAP networks stopped at 6-4-4-1 and 6-7-7-1
with 94.9 % of the hold-out within ±5 %."""


def main() -> None:
    from enginecal.calibration.inverse import (
        INVERSE_OUTPUTS,
        calibration_training_table,
        fit_inverse_network,
        parity_figure,
    )
    from enginecal.calibration.problem import Bounds
    from enginecal.doe.campaign import run_campaign
    from enginecal.doe.plan import load_plan
    from enginecal.doe.results import read_runs
    from enginecal.engines.spec import load_engine

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--campaigns", default=CAMPAIGNS,
                    help="sampled campaigns as seed:rows, comma separated")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--skip-campaign", action="store_true",
                    help="only export the existing store and retrain")
    ap.add_argument("--burn-sensor", action="store_true",
                    help="also rebuild the sensors' burn-duration network")
    ap.add_argument("--roles", default="fuel,map,burn",
                    help="inverse networks to (re)train (comma list; default all three)")
    ap.add_argument("--include-runs", action="append", default=[], type=Path,
                    help="an exported run table (.parquet) to bundle with the campaigns' runs")
    args = ap.parse_args()
    spec = load_engine()
    WORK.mkdir(parents=True, exist_ok=True)
    DATA.mkdir(parents=True, exist_ok=True)
    campaigns = []
    for item in args.campaigns.split(","):
        seed, _, n = item.partition(":")
        if not (seed.strip().isdigit() and n.strip().isdigit() and int(n) > 0):
            raise SystemExit(f"--campaigns: {item!r} is not seed:rows (e.g. 6:1000)")
        campaigns.append((int(seed), int(n)))
    stores = []
    for seed, n in campaigns:
        name = "calibration" if seed == SEED else f"calibration_seed{seed}"
        store = WORK / f"{name}.sqlite"
        if not args.skip_campaign:
            table = load_plan("calibration").sample(n, seed=seed, spec=spec)
            table.to_parquet(WORK / f"{name}_plan.parquet")
            run_campaign(table, store, spec, workers=args.workers, timeout_s=400.0,
                         retry_failed=True)
        stores.append(store)
    runs_file = export_stores(stores, DATA / "calibration_runs.parquet", args.include_runs)
    runs, counts = read_runs([runs_file])
    print(f"calibration runs: {counts}", flush=True)
    bounds = Bounds.from_spec(spec)
    cal = calibration_training_table(runs, bounds, source="calibration")
    sensor_runs, _sensor_counts = read_runs(
        [SENSOR_DATA / f"{n}_runs.parquet" for n in ("maf_reference", "maf_reference2", "burn")])
    sensor = calibration_training_table(sensor_runs, bounds, source="sensor_campaigns")
    print(f"training rows: {len(cal['rpm'])} calibration, {len(sensor['rpm'])} from the "
          "sensor campaigns", flush=True)
    from enginecal.surrogate import ErrorCriterion, load_model

    crit = ErrorCriterion(fraction=SEARCH_FRACTION)
    roles = [r for r in args.roles.split(",") if r]
    models = {}
    for role in INVERSE_OUTPUTS:
        if role not in roles:
            models[role] = load_model(DATA / f"{role}_inverse.json")
            continue
        model = fit_inverse_network(
            [cal, sensor], role, **{**NETWORK_SETTINGS, **ROLE_SETTINGS.get(role, {})},
            criterion=crit, progress=lambda r: print(
                f"  {r['structure']} #{r['restart']}: {r['test_within']:.3f} {r['reason']}",
                flush=True))
        model.extra_["report"]["campaign_counts"] = counts
        model.save(DATA / f"{role}_inverse.json")
        models[role] = model
        h = model.extra_["report"]["holdout"]
        print(f"{role}: {model.structure_}, held-out {h['within']:.1%} of {h['n']} within ±5 % "
              f"(rel. RMS {h['rel_rmse']:.3f})", flush=True)
    FIGURES.mkdir(parents=True, exist_ok=True)
    parity_figure(models, FIGURES / "calibration_parity.png",
                  "Inverse networks on held-out calibration runs (dissertation Figs. 5-6 to 5-8)")
    if args.burn_sensor:
        rebuild_burn_sensor(runs_file)


def export_stores(stores: list[Path], out: Path, include: list[Path] = ()) -> Path:
    """The runs of several stores, and of run tables exported earlier, in one Parquet file
    (written atomically; the same run (seed, run id) in two sources is refused)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from enginecal.doe.store import export_store
    from enginecal.io import atomic_write, check_input_file

    tables = []
    for store in stores:
        part = WORK / f"{store.stem}_runs.parquet"
        export_store(store, part)
        tables.append(pq.read_table(part))
    tables += [pq.read_table(check_input_file(f, "--include-runs")) for f in include]
    table = pa.concat_tables(tables, promote_options="default")
    # a run is named by its campaign's seed and its row in that campaign's plan
    ids = list(zip(table.column("seed").to_pylist(), table.column("run_id").to_pylist(),
                   strict=True))
    if len(set(ids)) != len(ids):
        raise SystemExit("--include-runs: a run (seed, run_id) is both in a store and in an "
                         "included table")
    return atomic_write(out, lambda tmp: pq.write_table(table, tmp))


BURN_SENSOR_SOURCES = ("burn_runs.parquet", "maf_reference_runs.parquet",
                       "maf_reference2_runs.parquet")
"""The sensor campaigns the burn network is trained on (in src/enginecal/sensors/data/),
before the calibration runs."""


BURN_SENSOR_SETTINGS = {"seed": 0, **CASCADE_SETTINGS}
"""The burn sensor as a cascade (enginecal.sensors.burn.CASCADE_SETTINGS): a residual-fraction
committee feeding a committee of six burn networks; one network of the six features held out
80–87 %."""


def rebuild_burn_sensor(calibration_runs_file: Path) -> None:
    """The sensors' burn network on the burn and MAF-reference campaigns plus the calibration
    runs (same six inputs; the calibration runs fill the light loads)."""
    from enginecal.doe.results import read_runs
    from enginecal.sensors.burn import build_burn_sensor

    files = [*(SENSOR_DATA / n for n in BURN_SENSOR_SOURCES), calibration_runs_file]
    runs, counts = read_runs(files)
    burn = build_burn_sensor(runs, **BURN_SENSOR_SETTINGS, progress=lambda r: print(
        f"  burn sensor {r['structure']} #{r['restart']}: {r['test_within']:.3f}", flush=True))
    burn.report["runs"] = counts
    pkg = SENSOR_DATA.parent.parent  # the paths the tests read them from, package-relative
    burn.report["sources"] = [str(f.resolve().relative_to(pkg)) for f in files]
    burn.save(SENSOR_DATA / "burn_sensor.json")
    r = burn.report
    print(json.dumps({"burn_sensor": burn.model.structure_, "criterion_met": r["criterion_met"],
                      "test_within_5pct": r["test_within_5pct"],
                      "holdout_within": r["holdout"]["within"]}), flush=True)


if __name__ == "__main__":
    main()

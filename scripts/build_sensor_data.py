"""Regenerate the bundled default-engine sensor campaigns and sensors (src/enginecal/sensors/data).

Runs (or resumes) three campaigns on the default engine into ``work/sensor_campaign/``:

* ``maf_reference`` — 1000 runs, seed 1, and 800 more, seed 4 (``maf_reference2``): Table
  3-2 at the reference ambient (MBT spark);
* ``maf`` — 400 runs, seed 2: Table 3-2 with p_amb over 0.7-1.3 atm;
* ``burn`` — 400 runs, seed 3: the same ranges with the spark swept 0-50 deg BTDC;

exports each to ``src/enginecal/sensors/data/<store>_runs.parquet`` and builds the MAF sensor
(``maf_sensor.json``, with the temperature exponent measured on the engine by
``fit_temperature_exponent``) and the burn-duration sensor (``burn_sensor.json``) there by the
structure search of Fig. 3-6 with its default criterion. About an hour on 2 cores.

``--upgrade-files`` only rewrites the bundled sensor files in the current file format (no
campaign, no training): each is read (any version), saved again and checked to predict
bit-identically on the bundled runs.

    python scripts/build_sensor_data.py [--workers 2] [--skip-campaigns] [--upgrade-files]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "src/enginecal/sensors/data"
WORK = ROOT / "work/sensor_campaign"
CAMPAIGNS = (("maf_reference", 1000, 1, "maf_reference"), ("maf", 400, 2, "maf"),
             ("maf_reference", 800, 4, "maf_reference2"), ("burn", 400, 3, "burn"))


BURN_SETTINGS = {"seed": 0, "max_hidden": 16}
"""Structure search of the bundled burn sensor (capped at 16 neurons: see main)."""
MAF_SETTINGS = {"seed": 0}


def upgrade_files() -> None:
    """Rewrite the bundled sensors in the current format; refuse unless every prediction and
    domain flag on the bundled runs stays bit-identical."""
    import numpy as np

    from enginecal.sensors.burn import BURN_INPUTS, BurnDurationSensor
    from enginecal.sensors.maf import SENSOR_INPUTS, MafSensor
    from enginecal.sensors.runs import read_runs

    runs, _ = read_runs(sorted(DATA.glob("*_runs.parquet")))
    rng = np.random.default_rng(0)
    n = len(runs["rpm"])
    maf_q = {k: runs[k] for k in SENSOR_INPUTS if k in runs}
    maf_q["p_amb_kpa"] = np.where(rng.uniform(size=n) < 0.5, 101.325,
                                  rng.uniform(70.0, 130.0, n))
    maf_q["t_amb_k"] = rng.uniform(270.0, 325.0, n)
    burn_q = {k: runs[k] for k in BURN_INPUTS}
    for cls, name, q, settings in ((MafSensor, "maf_sensor.json", maf_q, MAF_SETTINGS),
                                   (BurnDurationSensor, "burn_sensor.json", burn_q,
                                    BURN_SETTINGS)):
        path = DATA / name
        old = cls.load(path).set_params(**settings)  # version 1 did not store the settings
        before = (old.predict(q), old.in_domain(q))
        tmp = path.with_name(f".{name}.upgrade")
        old.save(tmp)
        new = cls.load(tmp)
        after = (new.predict(q), new.in_domain(q))
        if not all(np.array_equal(a, b) for a, b in zip(before, after, strict=True)):
            tmp.unlink()
            raise SystemExit(f"{name}: predictions changed on upgrade; file left as it was")
        tmp.replace(path)
        print(f"{name}: version {cls._version}, {n} runs predict bit-identically")


def main() -> None:
    from enginecal.cli.sensor import maf_summary
    from enginecal.doe.campaign import run_campaign
    from enginecal.doe.plan import load_plan
    from enginecal.doe.store import export_store
    from enginecal.engines.spec import load_engine
    from enginecal.sensors.burn import build_burn_sensor
    from enginecal.sensors.maf import build_maf_sensor
    from enginecal.sensors.runs import read_runs

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--skip-campaigns", action="store_true",
                    help="only export the existing stores and rebuild the sensors")
    ap.add_argument("--sensors", default="maf,burn", help="which sensors to rebuild")
    ap.add_argument("--upgrade-files", action="store_true",
                    help="only rewrite the bundled sensor files in the current format")
    args = ap.parse_args()
    if args.upgrade_files:
        upgrade_files()
        return
    spec = load_engine()
    WORK.mkdir(parents=True, exist_ok=True)
    DATA.mkdir(parents=True, exist_ok=True)
    exports = {}
    for plan, n, seed, name in CAMPAIGNS:
        store = WORK / f"{name}.sqlite"
        if not args.skip_campaigns:
            table = load_plan(plan).sample(n, seed=seed)
            table.to_parquet(WORK / f"{name}_plan.parquet")
            run_campaign(table, store, spec, workers=args.workers, timeout_s=40.0)
        exports[name] = export_store(store, DATA / f"{name}_runs.parquet")
        print(f"{name}: -> {exports[name]}")
    todo = set(args.sensors.split(","))
    if "maf" in todo:
        runs, counts = read_runs([exports["maf_reference"], exports["maf_reference2"],
                                  exports["maf"]])
        maf = build_maf_sensor(runs, displacement_m3=spec.geometry.displacement_m3,
                               **MAF_SETTINGS)
        maf.report["runs"] = counts
        maf.calibrate_temperature(spec)
        maf.save(DATA / "maf_sensor.json")
        print(json.dumps(maf_summary(maf), indent=1))
    if "burn" in todo:
        runs, counts = read_runs([exports["burn"], exports["maf_reference"],
                                  exports["maf_reference2"]])
        # The burn duration does not meet the ±5 % criterion at any size on this data (see
        # the report); the search is capped at 16 neurons per layer so that a rebuild stays
        # under ~10 minutes.
        burn = build_burn_sensor(runs, **BURN_SETTINGS, progress=lambda r: print(
            r["structure"], r["restart"], f"{r['test_within']:.3f}", r["reason"], flush=True))
        burn.report["runs"] = counts
        burn.save(DATA / "burn_sensor.json")
        r = burn.report
        print(f"burn sensor {burn.model.structure_}: criterion met {r['criterion_met']}, "
              f"test {r['test_within_5pct']:.1%} within ±5 %, hold-out "
              f"{r['holdout']['within']:.1%}")


if __name__ == "__main__":
    main()

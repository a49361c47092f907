"""The stages of ``enginecal run``, in order (docs/pipeline.md; dissertation chapters 2–7).

spec → engine (chapter 2) → campaigns (MAF, burn, calibration) → stability collection →
sensors (chapter 3) → COV model (chapter 4) → inverse networks → maps and their export
(chapter 5) → COM (chapter 6) → control scenarios (chapter 7) → report.

Each stage is a function of a :class:`~enginecal.pipeline.runner.StageContext` returning a
:class:`~enginecal.pipeline.runner.StageOutput`: its files (under ``DIR/<stage>/``), figures
with captions, criteria with targets from the run configuration's ``[criteria]`` table, and
tables for the report. The library does the work; a stage only wires it: the same functions
the ``enginecal`` commands and ``scripts/build_*.py`` call.

Where the engine is the one the bundled data were made for (its spec hash is in every bundled
campaign run) and the configuration allows it (``reuse_bundled``), the campaigns, sensors,
inverse networks and COM are the bundled ones, copied into ``DIR`` so that the folder stands
alone; their stage status is then ``bundled``. Otherwise they are computed.
"""

from __future__ import annotations

import itertools
import re
import shutil
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from enginecal.errors import bad

from .runner import Stage, StageContext, StageOutput

__all__ = ["BUNDLED_CAMPAIGNS", "STAGES", "bundled_engine_matches"]

BUNDLED_CAMPAIGNS = {
    "maf_reference": ("maf_reference", "sensors/data/maf_reference_runs.parquet"),
    "maf_reference2": ("maf_reference", "sensors/data/maf_reference2_runs.parquet"),
    "maf": ("maf", "sensors/data/maf_runs.parquet"),
    "burn": ("burn", "sensors/data/burn_runs.parquet"),
    "calibration": ("calibration", "calibration/data/calibration_runs.parquet"),
}
"""Campaign name → (plan, bundled run table in the package)."""


def _pkg(rel: str) -> Path:
    return Path(str(resources.files("enginecal"))) / rel


def bundled_engine_matches(spec) -> bool:
    """True when every bundled campaign run was made with this spec (same spec hash)."""
    import pyarrow.parquet as pq

    h = spec.spec_hash()
    for _, rel in BUNDLED_CAMPAIGNS.values():
        p = _pkg(rel)
        if not p.is_file():
            return False
        col = pq.read_table(p, columns=["spec_hash"]).column("spec_hash").to_pylist()
        if not col or any(v != h for v in col):
            return False
    return True


def _copy(src: Path, dest: Path) -> Path:
    from enginecal.io import atomic_write

    return atomic_write(dest, lambda tmp: shutil.copyfile(src, tmp))


def _crit(name: str, value: Any, target: str, met: bool | None, unit: str = "") -> dict:
    return {"name": name, "value": value, "target": target, "met": met, "unit": unit}


def _share(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f} %"


# ------------------------------------------------------------------------------ spec
def run_spec(ctx: StageContext) -> StageOutput:
    """Check the engine TOML and keep a copy of it with its summary."""
    from enginecal.engines.loader import DEFAULT_ENGINE_FILE
    from enginecal.io import atomic_write_text

    spec = ctx.spec
    text = (ctx.spec_path.read_text(encoding="utf-8") if ctx.spec_path is not None else
            (resources.files("enginecal.engines") / "data" / DEFAULT_ENGINE_FILE).read_text(
                encoding="utf-8"))
    dest = atomic_write_text(ctx.dir / "engine.toml", text, "out")
    g, v = spec.geometry, spec.valves
    rows = [
        ["Name", spec.name],
        ["Cylinders", f"{g.n_cylinders} in line, firing order "
                      + "-".join(str(c) for c in g.firing_order)],
        ["Displacement", f"{g.displacement_m3 * 1e3:.3f} L"],
        ["Bore × stroke", f"{g.bore_mm:g} × {g.stroke_mm:g} mm"],
        ["Compression ratio", f"{g.compression_ratio:g}"],
        ["Intake cam centreline", "{:g}–{:g} deg ATDC (default {:g})".format(
            *v.intake.centreline_limits_deg, v.intake.default_centreline)],
        ["Exhaust cam centreline", "{:g}–{:g} deg BTDC (default {:g})".format(
            *v.exhaust.centreline_limits_deg, v.exhaust.default_centreline)],
        ["Spec hash", spec.spec_hash()[:16]],
        ["Bundled data", "yes: this is the engine the bundled campaigns were run for"
         if ctx.bundled_engine else "no: every campaign is run for this engine"],
    ]
    return StageOutput(result={"name": spec.name, "spec_hash": spec.spec_hash(),
                               "summary": rows, "bundled_engine": ctx.bundled_engine,
                               "files": {"engine": dest}},
                       tables=[{"title": "Engine", "columns": ["", ""], "rows": rows}])


# ---------------------------------------------------------------------------- engine
def run_engine(ctx: StageContext) -> StageOutput:
    """Chapter 2: the combustion model's figures, the full-load curve, an 84-cycle test cell."""
    from enginecal.calibration.maps import parse_axis
    from enginecal.demo import plot_full_load, plot_imep_per_cycle, run_test_cell_demo
    from enginecal.io import write_table
    from enginecal.sim.engine import Engine, full_load_curve
    from enginecal.sim.plots import chapter2_figures

    cfg = ctx.config.engine
    d = ctx.dir
    figures = list(chapter2_figures(ctx.spec, d))
    speeds = parse_axis(cfg.full_load_rpm, "engine.full_load_rpm")
    eng = Engine(ctx.spec)
    wot = full_load_curve(ctx.spec, speeds, engine=eng)
    keys = ("rpm", "spark_btdc", "bmep_kpa", "torque_nm", "power_kw", "vol_eff",
            "bsfc_g_per_kwh", "residual_fraction")
    cols = {k: np.array([float(p[k]) for p in wot]) for k in keys}
    fl = write_table(d / "full_load.parquet", cols, "out")
    figures.append((plot_full_load(wot, d / "full_load.png",
                                   f"{ctx.spec.name}: full load (WOT, MBT spark)"),
                    "Full load (WOT, MBT spark): brake torque, power and volumetric efficiency"))
    cells = run_test_cell_demo(eng, cycles=cfg.test_cell_cycles)
    figures.append((plot_imep_per_cycle(cells, d / "test_cell_imep.png"),
                    f"Virtual test cell, {cfg.test_cell_cycles} consecutive cycles at 2000 rpm, "
                    "200 kPa BMEP, MBT spark, both CMV positions (cf. §4.2)"))
    cov = {cmv: float(r.summary["cov_imep_pct"]) for cmv, r in cells.items()}
    i = int(np.argmax(cols["torque_nm"]))
    rows = [[f"{r:.0f}", f"{s:.1f}", f"{b:.0f}", f"{t:.1f}", f"{p:.1f}", f"{e:.3f}", f"{f:.0f}"]
            for r, s, b, t, p, e, f in zip(*(cols[k] for k in keys[:7]), strict=True)]
    return StageOutput(
        result={"files": {"full_load": fl}, "peak_torque_nm": float(cols["torque_nm"][i]),
                "peak_torque_rpm": float(cols["rpm"][i]),
                "peak_power_kw": float(cols["power_kw"].max()), "test_cell_cov_imep_pct": cov},
        figures=figures,
        criteria=[_crit("CMV blocked steadier than unblocked at 2000 rpm / 200 kPa (COV_IMEP)",
                        f"{cov['blocked']:.2f} % vs {cov['unblocked']:.2f} %",
                        "blocked < unblocked (§2.4: the CMV raises charge motion)",
                        cov["blocked"] < cov["unblocked"])],
        tables=[{"title": "Full load (WOT, MBT spark)",
                 "columns": ["rpm", "spark [deg BTDC]", "BMEP [kPa]", "torque [N m]",
                             "power [kW]", "vol. eff. [-]", "bsfc [g/kWh]"], "rows": rows}])


# ------------------------------------------------------------------------- campaigns
def _reuse(ctx: StageContext, section: str) -> bool:
    return bool(getattr(ctx.config, section).reuse_bundled and ctx.bundled_engine)


def run_campaigns(ctx: StageContext) -> StageOutput:
    """The steady campaigns (plans maf_reference, maf, burn, calibration) into run tables."""
    from enginecal.doe.results import read_runs

    cfg = ctx.config.campaigns
    d = ctx.dir
    files: dict[str, Path] = {}
    rows = []
    status = "bundled" if _reuse(ctx, "campaigns") else "ran"
    for name, (plan_name, rel) in BUNDLED_CAMPAIGNS.items():
        dest = d / f"{name}_runs.parquet"
        if status == "bundled":
            files[name] = _copy(_pkg(rel), dest)
        else:
            files[name] = _run_campaign(ctx, plan_name, getattr(cfg, name), d, name, dest)
        _, counts = read_runs([files[name]])
        rows.append([name, plan_name, counts["rows"], counts["used"], counts["failed"],
                     counts.get("not_settled", 0), "bundled" if status == "bundled" else "run"])
    counts_all = {r[0]: {"plan": r[1], "rows": r[2], "used": r[3], "failed": r[4],
                         "not_settled": r[5]} for r in rows}
    fig = _plot_samples(files, d / "samples_fig3-9.png")
    return StageOutput(
        result={"files": files, "campaigns": counts_all}, status=status,
        figures=[(fig, "The campaigns' runs: speed against MAP (MAF and burn plans) and against "
                       "BMEP (calibration plan), by CMV position (cf. dissertation Fig. 3-9)")],
        text=("The bundled campaigns of this engine (same spec hash) are reused."
              if status == "bundled" else "Latin-hypercube campaigns on the engine."),
        tables=[{"title": "Campaigns (used: finished and settled within the cycle limit)",
                 "columns": ["campaign", "plan", "rows", "used", "failed", "not settled",
                             "source"], "rows": rows}])


def _plot_samples(files: dict[str, Path], path: Path) -> Path:
    """Fig. 3-9: where the finished runs of each campaign lie."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from enginecal.doe.results import read_runs
    from enginecal.io import save_figure

    fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.2))
    for name, marker in (("maf_reference", "o"), ("maf_reference2", "s"), ("maf", "^"),
                         ("burn", "x")):
        runs, _ = read_runs([files[name]])
        for cmv, colour in (("unblocked", "C0"), ("blocked", "C3")):
            m = np.asarray(runs["cmv"]).astype(str) == cmv
            axes[0].scatter(np.asarray(runs["rpm"])[m], np.asarray(runs["map_kpa"])[m], s=6,
                            marker=marker, color=colour, alpha=0.5, label=f"{name}, {cmv}")
    runs, _ = read_runs([files["calibration"]])
    for cmv, colour in (("unblocked", "C0"), ("blocked", "C3")):
        m = np.asarray(runs["cmv"]).astype(str) == cmv
        axes[1].scatter(np.asarray(runs["rpm"])[m], np.asarray(runs["bmep_kpa"])[m], s=6,
                        color=colour, alpha=0.5, label=f"calibration, {cmv}")
    axes[0].set(xlabel="engine speed [rpm]", ylabel="MAP [kPa]", title="MAF and burn campaigns")
    axes[1].set(xlabel="engine speed [rpm]", ylabel="BMEP [kPa]", title="calibration campaign")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, markerscale=2)
    fig.tight_layout()
    return save_figure(fig, path, dpi=120)


def _run_campaign(ctx: StageContext, plan_name: str, size, d: Path, name: str,
                  dest: Path) -> Path:
    from enginecal.doe.campaign import run_campaign
    from enginecal.doe.plan import load_plan
    from enginecal.doe.store import export_store

    spec = ctx.spec
    kw = {"spec": spec} if plan_name == "calibration" else {}
    table = load_plan(plan_name).sample(size.n, seed=size.seed, **kw)
    tag = f"{name}_{table.plan_hash[:10]}"  # a changed plan gets its own store
    table.to_parquet(d / f"{tag}_plan.parquet")
    store = d / f"{tag}.sqlite"
    run_campaign(table, store, spec, workers=ctx.config.workers,
                 timeout_s=ctx.config.campaigns.timeout_s, retry_failed=True,
                 scheduler=ctx.config.scheduler)
    return export_store(store, dest)


def _settings_tag(section) -> str:
    """A short hash of a settings section: a store per setting, so a changed plan gets its own
    store (the old one would refuse it) and going back resumes the old one."""
    import hashlib
    import json

    text = json.dumps(section.model_dump(mode="json"), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


def run_stability(ctx: StageContext) -> StageOutput:
    """The stability collection (§4.4): 84-cycle test cells over the low-load region."""
    from enginecal.sensors.stability import collect_stability_data, read_stability_table

    cfg = ctx.config.stability
    dest = ctx.dir / "stability_runs.parquet"
    if _reuse(ctx, "stability"):
        _copy(_pkg("sensors/data/stability_runs.parquet"), dest)
        status = "bundled"
    else:
        collect_stability_data(ctx.spec, n_per_cmv=cfg.n_per_cmv, cycles=cfg.cycles,
                               seed=cfg.seed, progress=True, out=dest,
                               store=ctx.dir / f"stability_{_settings_tag(cfg)}.sqlite",
                               workers=ctx.config.workers, scheduler=ctx.config.scheduler)
        status = "ran"
    table = read_stability_table(dest)
    okm = np.asarray(table["ok"]).astype(bool)
    ok = int(okm.sum())
    rows = []
    for cmv in ("unblocked", "blocked"):
        m = okm & (np.asarray(table["cmv"]).astype(str) == cmv)
        cov = np.asarray(table["cov_imep_pct"], float)[m]
        rows.append([cmv, int(m.sum()), _num(float(np.median(cov)) if cov.size else None, 2),
                     _num(float(cov.max()) if cov.size else None, 2)])
    return StageOutput(result={"files": {"table": dest}, "points": len(table), "ok": ok},
                       status=status,
                       text=(f"{len(table)} points at MBT spark, ≤ 3000 rpm and ≤ 400 kPa BMEP, "
                             "each a virtual test cell of consecutive cycles with cycle-to-cycle "
                             "variability (§4.4)."),
                       tables=[{"title": "COV of IMEP measured", "columns": [
                           "CMV", "points", "median COV [%]", "max COV [%]"], "rows": rows}],
                       criteria=[_crit("stability points that ran", f"{ok} of {len(table)}",
                                       "at least 90 %", ok >= 0.9 * len(table))])


# --------------------------------------------------------------------------- sensors
def run_sensors(ctx: StageContext) -> StageOutput:
    """Chapter 3: the virtual MAF sensor (with ambient compensation) and the burn sensor."""
    from enginecal.sensors.burn import BurnDurationSensor, build_burn_sensor, plot_burn_figures
    from enginecal.sensors.maf import (
        MAF_INPUTS,
        MafSensor,
        build_maf_sensor,
        parity_figures,
        plot_maf_figures,
    )
    from enginecal.sensors.runs import read_runs

    cfg = ctx.config.sensors
    d = ctx.dir
    camp = {n: ctx.path_of("campaigns", n) for n in BUNDLED_CAMPAIGNS}
    bundled = ctx.upstream["campaigns"]["status"] == "bundled"
    maf_runs, counts = read_runs([camp["maf_reference"], camp["maf_reference2"], camp["maf"]],
                                 require=[*MAF_INPUTS, "p_amb_kpa", "air_flow_kg_per_h"])
    if bundled:
        maf = MafSensor.load(_copy(_pkg("sensors/data/maf_sensor.json"), d / "maf_sensor.json"))
        burn = BurnDurationSensor.load(_copy(_pkg("sensors/data/burn_sensor.json"),
                                             d / "burn_sensor.json"))
    else:
        maf = build_maf_sensor(maf_runs, displacement_m3=ctx.spec.geometry.displacement_m3,
                               seed=cfg.seed, start=cfg.start, max_hidden=cfg.max_hidden,
                               n_restarts=cfg.n_restarts)
        maf.report["runs"] = counts
        maf.calibrate_temperature(ctx.spec)
        maf.save(d / "maf_sensor.json")
        burn_runs, bcounts = read_runs([camp["burn"], camp["maf_reference"],
                                        camp["maf_reference2"]])
        burn = build_burn_sensor(burn_runs, seed=cfg.seed, start=cfg.start,
                                 max_hidden=cfg.burn_max_hidden, n_restarts=cfg.n_restarts,
                                 states=("residual_fraction",), n_members=cfg.burn_members,
                                 state_members=cfg.burn_state_members,
                                 max_epochs=cfg.burn_epochs)
        burn.report["runs"] = bcounts
        burn.save(d / "burn_sensor.json")
    figs = plot_maf_figures(maf, d, runs=maf_runs)
    figs += parity_figures(maf, maf_runs, d)
    burn_runs, _ = read_runs([camp["burn"]])
    figs += plot_burn_figures(burn, burn_runs, d)
    r, br = maf.report, burn.report
    target = ctx.config.criteria.within_5pct_min
    ref = r["reference_holdout"]["within"]
    amb = r.get("ambient_holdout", {}).get("within")
    bh = br["holdout"]["within"]
    crit = [
        _crit("MAF sensor, reference ambient: held-out runs within ±5 %", _share(ref),
              f"≥ {_share(target)} (§3.5)", ref >= target),
        _crit("MAF sensor, 0.7–1.3 atm: held-out runs within ±5 %", _share(amb),
              f"≥ {_share(target)} (§3.5)", None if amb is None else amb >= target),
        _crit("Burn-duration sensor: held-out runs within ±5 %", _share(bh),
              f"≥ {_share(target)}", bh >= target),
    ]
    return StageOutput(
        result={"files": {"maf_sensor": d / "maf_sensor.json",
                          "burn_sensor": d / "burn_sensor.json"},
                "maf_reference_structure": maf.reference.structure_,
                "maf_temperature_exponent": maf.temperature_exponent,
                "burn_structure": burn.model.structure_},
        figures=[(p, _caption(p)) for p in figs], criteria=crit,
        status="bundled" if bundled else "ran")


def _caption(p: Path) -> str:
    """A caption from a figure's file name (the library names figures after the dissertation's
    numbers, e.g. ``maf_fig3-12_air_flow_vs_speed.png``)."""
    stem = Path(p).stem
    m = re.search(r"fig(\d+-\d+[a-z]?)", stem)
    words = re.sub(r"fig\d+-\d+[a-z]?_?", "", stem).replace("_", " ").strip()
    return f"{words} (cf. dissertation Fig. {m.group(1)})" if m else words


# ------------------------------------------------------------------------------- cov
def run_cov(ctx: StageContext) -> StageOutput:
    """Chapter 4: the COV-of-IMEP regression per CMV position and its diagnostics."""
    from enginecal.sensors.cov import CovEstimator
    from enginecal.sensors.stability import read_stability_table
    from enginecal.sensors.stability_plots import write_stability_figures

    d = ctx.dir
    table = read_stability_table(ctx.path_of("stability", "table"))
    est = CovEstimator(meta={"data": "stability/stability_runs.parquet"},
                       cam_reference=CovEstimator.cam_reference_from_spec(ctx.spec)).fit(table)
    path = est.save(d / "cov_model.json")
    figs = write_stability_figures(est.fit_, d)
    rows, crit = [], []
    for cmv, eq in est.equations_.items():
        c = eq["coefficients"]
        hold = eq.get("holdout") or {}  # none when the points are too few to hold any out
        rows.append([cmv, est.equation_text(cmv), _num(eq.get("adj_r2"), 2),
                     _num(hold.get("rmse_pct_points"), 2)])
        signs = c.get("burn_10_90_deg", 0.0) > 0 and c.get("map_kpa", 0.0) < 0
        crit.append(_crit(f"COV law ({cmv}): rises with burn duration, falls with MAP",
                          f"b_burn {c.get('burn_10_90_deg', 0.0):+.3g}, "
                          f"b_MAP {c.get('map_kpa', 0.0):+.3g}",
                          "b_burn > 0, b_MAP < 0 (eqs. 4-21, 4-22)", bool(signs)))
    return StageOutput(
        result={"files": {"cov_model": path}}, figures=[(p, _caption(p)) for p in figs],
        criteria=crit, tables=[{"title": "COV_IMEP regression (ln COV, backward elimination)",
                                "columns": ["CMV", "equation", "adj. R²",
                                            "held-out RMSE [%-pt]"], "rows": rows}])


# --------------------------------------------------------------------------- inverse
def run_inverse(ctx: StageContext) -> StageOutput:
    """§5.3: fuel-flow, MAP and burn-duration networks of (rpm, BMEP, ICL, ECL, spark, CMV)."""
    from enginecal.calibration.inverse import (
        INVERSE_OUTPUTS,
        calibration_training_table,
        fit_inverse_network,
        parity_figure,
    )
    from enginecal.calibration.problem import Bounds
    from enginecal.doe.results import read_runs
    from enginecal.surrogate.store import load_model

    cfg = ctx.config.inverse
    d = ctx.dir
    bundled = ctx.upstream["campaigns"]["status"] == "bundled"
    models: dict[str, Any] = {}
    if bundled:
        for role in INVERSE_OUTPUTS:
            models[role] = load_model(_copy(_pkg(f"calibration/data/{role}_inverse.json"),
                                            d / f"{role}_inverse.json"))
    else:
        bounds = Bounds.from_spec(ctx.spec)
        runs, _ = read_runs([ctx.path_of("campaigns", "calibration")])
        cal = calibration_training_table(runs, bounds, source="calibration")
        sruns, _ = read_runs([ctx.path_of("campaigns", n)
                              for n in ("maf_reference", "maf_reference2", "burn")])
        sensor = calibration_training_table(sruns, bounds, source="sensor_campaigns")
        for role in INVERSE_OUTPUTS:
            burn = role == "burn"
            cascade = {"state_members": cfg.burn_state_members,
                       "max_epochs": cfg.burn_epochs} if burn else {}
            m = fit_inverse_network([cal, sensor], role, seed=cfg.seed, start=cfg.start,
                                    max_hidden=cfg.burn_max_hidden if burn else cfg.max_hidden,
                                    n_restarts=cfg.n_restarts, n_members=cfg.burn_members,
                                    **cascade)
            m.save(d / f"{role}_inverse.json")
            models[role] = m
    fig = parity_figure(models, d / "parity.png",
                        "Inverse networks on held-out calibration runs")
    from enginecal.calibration import Bounds, CalibrationModels
    from enginecal.calibration.plots import plot_bsfc_surfaces
    from enginecal.sensors.cov import CovEstimator

    cal_models = CalibrationModels.from_spec(
        ctx.spec, fuel=models["fuel"], map=models["map"], burn=models["burn"],
        cov=CovEstimator.load(ctx.path_of("cov", "cov_model")))
    v = ctx.spec.valves
    surfaces = plot_bsfc_surfaces(cal_models, Bounds.from_spec(ctx.spec), d,
                                  cams=(float(v.intake.default_centreline),
                                        float(v.exhaust.default_centreline)))
    target = ctx.config.criteria.within_5pct_min
    crit, rows = [], []
    for role, m in models.items():
        h = m.extra_["report"]["holdout"]
        crit.append(_crit(f"{role} network: held-out calibration runs within ±5 %",
                          _share(h["within"]), f"≥ {_share(target)} (§5.3)",
                          h["within"] >= target))
        rows.append([role, m.structure_, h["n"], _share(h["within"]), f"{h['rel_rmse']:.3f}"])
    return StageOutput(
        result={"files": {r: d / f"{r}_inverse.json" for r in models}},
        figures=[(fig, "Parity of the fuel-flow, MAP and 10–90 % burn networks on held-out "
                       "calibration runs (cf. dissertation Figs. 5-6 to 5-8)"),
                 (surfaces[0], "bsfc of the fuel-flow network over ICL × ECL at 2500 rpm, "
                               "300 kPa, bsfc-best spark, both CMV positions; blank outside the "
                               "networks' domain (cf. dissertation Fig. 5-9, drawn there at "
                               "4000 rpm, where eq. 5-3 allows no blocked CMV)"),
                 (surfaces[1], "bsfc of the fuel-flow network over speed × spark at 300 kPa and "
                               "the default cams (cf. dissertation Fig. 5-10)")],
        criteria=crit, status="bundled" if bundled else "ran",
        tables=[{"title": "Inverse networks", "columns": ["output", "structure",
                                                          "held-out runs", "within ±5 %",
                                                          "rel. RMS"], "rows": rows}])


# ------------------------------------------------------------------------------ maps
MAP_FIGURES = {
    "cmv": "CMV position, blocked where stability needs it (cf. dissertation Fig. 5-12)",
    "icl_atdc": "intake cam centreline ICL [deg ATDC] (cf. dissertation Fig. 5-13)",
    "ecl_btdc": "exhaust cam centreline ECL [deg BTDC] (cf. dissertation Fig. 5-14)",
    "spark_btdc": "spark advance [deg BTDC] (cf. dissertation Fig. 5-15)",
    "bsfc_g_per_kwh": "bsfc [g/kWh] at the set points (cf. dissertation Fig. 5-16 a)",
    "cov_imep_pct": "predicted COV of IMEP [%] (cf. dissertation Fig. 5-11)",
    "bsfc_gain_vs_fixed_cam_pct": "bsfc gain over fixed cams [%] (cf. dissertation Fig. 5-16 b)",
    "smoothing_cost_pct": "bsfc cost of the rate-limit smoothing [%]",
    "cost_of_stability": "bsfc cost of the stability objective [%]",
}


FINDINGS = {
    "divvt_gain_part_load": "finding: di-VVT beats fixed cams most at low–mid speed part load",
    "overlap_part_load": "finding: more valve overlap at part load than at high load",
    "blocked_region_grows": "finding: the blocked-CMV region grows with the stability objective",
    "stability_cost": "finding: stability costs at most about 4 % bsfc",
}
"""The dissertation's chapter-5 findings (:func:`enginecal.calibration.findings.chapter5_findings`)
by name, as the report states them."""


def run_maps(ctx: StageContext) -> StageOutput:
    """Chapter 5: two-step global optimisation per cell, CMV choice with stability, smooth
    maps, findings, and the export to DCM, CDFX and CSV."""
    from enginecal.calibration import Bounds, CalibrationModels, calibrate, export_maps
    from enginecal.calibration.maps import parse_axis, read_maps
    from enginecal.io import read_table
    from enginecal.sensors.cov import CovEstimator
    from enginecal.surrogate.store import load_model

    cfg = ctx.config.maps
    d = ctx.dir
    spec = ctx.spec
    models = CalibrationModels.from_spec(
        spec, fuel=load_model(ctx.path_of("inverse", "fuel")),
        map=load_model(ctx.path_of("inverse", "map")),
        burn=load_model(ctx.path_of("inverse", "burn")),
        cov=CovEstimator.load(ctx.path_of("cov", "cov_model")))
    fl = read_table(ctx.path_of("engine", "full_load"), "full_load",
                    columns=("rpm", "bmep_kpa"))
    res = calibrate(models, parse_axis(cfg.rpm, "maps.rpm"),
                    parse_axis(cfg.bmep_kpa, "maps.bmep_kpa"), bounds=Bounds.from_spec(spec),
                    objective=cfg.objective, w_ratio=cfg.w_ratio,
                    cov_limit_pct=cfg.cov_limit_pct, stability=cfg.stability,
                    full_load=(fl["rpm"], fl["bmep_kpa"]),
                    **({} if cfg.smooth else {"limits": None}),
                    n_candidates=cfg.n_candidates, seed=cfg.seed,
                    fixed_cams=(float(spec.valves.intake.default_centreline),
                                float(spec.valves.exhaust.default_centreline)))
    paths = res.write(d, figures=True)
    summary = res.summary()
    files = {"maps": paths["maps"], "summary": paths["summary"]}
    table = read_maps(paths["maps"])
    for fmt in cfg.export:  # the format's name is its file extension
        files[f"export_{fmt}"] = export_maps(table, fmt, d / f"maps.{fmt}")
    figs = [(Path(p), _map_caption(Path(p))) for k, p in paths.items()
            if k not in ("maps", "summary")]
    crit = [_crit(FINDINGS.get(name, name.replace("_", " ")), f["statement"],
                  "holds (dissertation chapter 5)", f["holds"])
            for name, f in summary.get("findings", {}).items()]
    rows = []
    for obj, s in summary["objectives"].items():
        rows.append([obj, s["cells_with_set_point"], s["blocked_cells"],
                     _num(s["mean_bsfc_g_per_kwh"], 1), _num(s["gain_vs_fixed_cam_pct_mean"], 2),
                     _num(s["smoothing_cost_pct_max"], 2)])
    return StageOutput(
        result={"files": files, "w_ratio": summary.get("w_ratio_g_per_kwh_per_pct"),
                "cells": summary.get("cells"), "seconds": summary.get("seconds_total")},
        figures=figs, criteria=crit,
        text=(f"w2/w1 = {_num(summary.get('w_ratio_g_per_kwh_per_pct'), 2)} (g/kWh)/% "
              f"({summary.get('w_ratio_mode')}); maps exported as "
              + ", ".join(f.upper() for f in cfg.export) + "."),
        tables=[{"title": "Maps", "columns": ["objective", "cells with a set point",
                                              "blocked cells", "mean bsfc [g/kWh]",
                                              "mean gain over fixed cams [%]",
                                              "max smoothing cost [%]"], "rows": rows}])


def _num(v, digits: int) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}"


def _map_caption(p: Path) -> str:
    stem = p.stem.removeprefix("calibration_").removeprefix("map_")
    for col, text in MAP_FIGURES.items():
        if col in stem:
            return f"{text[0].upper()}{text[1:]}: a panel per objective (fuel; fuel + stability)"
    return stem.replace("_", " ")


# ------------------------------------------------------------------------------- com
def run_com(ctx: StageContext) -> StageOutput:
    """Chapter 6: the control-oriented model fitted to the engine and validated on it."""
    from enginecal.control.com import load_com
    from enginecal.control.com_data import (
        collect_com_dataset,
        sensor_campaign_runs,
        with_feedforward_plan,
    )
    from enginecal.control.com_fit import fit_com
    from enginecal.control.com_validate import validate_com
    from enginecal.control.plots import plot_com_validation
    from enginecal.io import read_json, read_table, write_json, write_table

    cfg = ctx.config.com
    d = ctx.dir
    bundled = _reuse(ctx, "com")
    rep = None
    if bundled:
        com = load_com(_copy(_pkg("control/data/com_default.json"), d / "com.json"))
        rep = read_json(_copy(_pkg("control/data/com_validation.json"),
                              d / "com_validation.json"), "com_validation")
    else:
        # the runs are kept per setting: a fit that fails, or a changed criterion, does not
        # run them again
        tag = _settings_tag(cfg.model_copy(update={"validate_com": True}))
        runs_file = d / f"com_runs_{tag}.parquet"
        if runs_file.is_file():
            cols = read_table(runs_file, "com_runs")
        else:
            cols = collect_com_dataset(ctx.spec, n=cfg.n, n_dense=cfg.n_dense,
                                       n_fine=cfg.n_fine, seed=cfg.seed)
            write_table(runs_file, cols, "out")
        rpm = [float(v) for v in cols["rpm"]]
        extra = sensor_campaign_runs(
            (0.95 * min(rpm), 1.05 * max(rpm)),
            paths=[str(ctx.path_of("campaigns", n)) for n in BUNDLED_CAMPAIGNS])
        with_ff = with_feedforward_plan(ctx.spec, cols, ctx.path_of("maps", "maps"),
                                        n=cfg.n_ff, seed=cfg.seed, extra=extra)
        if with_ff is not cols:
            cols = with_ff
            write_table(runs_file, cols, "out")
        com = fit_com(ctx.spec, cols, seed=cfg.seed, extra=extra)
        com.save(d / "com.json")
        if cfg.validate_com:
            rep = validate_com(com, ctx.spec)
            write_json(d / "com_validation.json", rep,
                       format="enginecal.control.com_validation", version=1)
    files = {"com": d / "com.json"}
    figs, crit = [], []
    crit_cfg = ctx.config.criteria
    if rep is not None:
        files["validation"] = d / "com_validation.json"
        figs = [(p, _com_caption(p)) for p in plot_com_validation(rep, d)]
        e = float(rep["max_steady_torque_error_pct"])
        crit.append(_crit("COM steady torque error against the engine (max)", f"{e:.2f} %",
                          f"≤ {crit_cfg.com_steady_torque_error_max_pct:g} %",
                          e <= crit_cfg.com_steady_torque_error_max_pct))
        ratios = [float(r) for r in rep["map_response_time_ratio"]]
        worst = max(abs(r - 1.0) for r in ratios)
        crit.append(_crit("MAP response time, COM / engine (worst)",
                          ", ".join(f"{r:.2f}" for r in ratios),
                          f"within ±{100 * crit_cfg.com_map_response_time_tol:g} %",
                          worst <= crit_cfg.com_map_response_time_tol))
        tau = rep["manifold_time_constant"]
        tau = tau if isinstance(tau, list) else [dict(zip(tau, v, strict=True))
                                                 for v in zip(*tau.values(), strict=True)]
        t = [float(r["tau_map_s"]) for r in sorted(tau, key=lambda r: r["rpm"])]
        crit.append(_crit("manifold time constant shrinks as speed rises (eq. 7-19)",
                          " > ".join(f"{1e3 * x:.0f}" for x in t) + " ms",
                          "strictly decreasing", all(a > b for a, b in itertools.pairwise(t))))
    return StageOutput(result={"files": files}, figures=figs, criteria=crit,
                       status="bundled" if bundled else "ran",
                       text="" if rep is not None else
                       "Validation skipped (com.validate = false).")


def _com_caption(p: Path) -> str:
    s = p.stem
    if "6-6" in s:
        return "Throttle steps at 1500 and 3000 rpm: torque and MAP, engine vs COM (cf. Fig. 6-6)"
    if "6-7" in s:
        return "Cam step: torque and MAP, engine vs COM (cf. Fig. 6-7)"
    if "6-8" in s:
        return "Spark step: torque and MAP, engine vs COM (cf. Fig. 6-8)"
    return "Manifold filling time constant against speed (eq. 7-19)"


# --------------------------------------------------------------------------- control
def run_control_stage(ctx: StageContext) -> StageOutput:
    """Chapter 7: every scenario on every plant under FF and FF + NMPC, with the figures."""
    from enginecal.control.closed_loop import run_control
    from enginecal.control.com import load_com
    from enginecal.control.nmpc import NmpcConfig
    from enginecal.control.plots import plot_closed_loop
    from enginecal.control.scenario import load_scenario
    from enginecal.io import json_safe, write_json

    cfg = ctx.config.control
    d = ctx.dir
    com = load_com(ctx.path_of("com", "com"))
    maps = ctx.path_of("maps", "maps")
    nmpc = NmpcConfig(control_horizon=cfg.control_horizon,
                      prediction_horizon=cfg.prediction_horizon)
    figs, rows, crit, runs_out = [], [], [], {}
    for name in cfg.scenarios:
        sc = load_scenario(name)
        for plant in cfg.plants:
            runs = {}
            for ctl in cfg.controllers:
                runs[ctl] = run_control(sc, plant, ctl, spec=ctx.spec, com=com, maps=maps,
                                        nmpc_config=nmpc)
                m = runs[ctl].metrics
                settle = m.get("settle_cycles_5pct_per_step")
                runs_out.setdefault(name, {}).setdefault(plant, {})[ctl] = {
                    k: m.get(k) for k in ("settle_cycles_5pct_per_step", "overshoot_pct",
                                          "nox_peak_g_per_s", "fallbacks", "torque_rms_nm")}
                rows.append([name, plant, ctl, _settle(settle), _num(m.get("overshoot_pct"), 1),
                             _num(m.get("nox_peak_g_per_s"), 3), m.get("fallbacks")])
            figs.append((plot_closed_loop(d / f"control_{name}_{plant}.png", runs,
                                          f"{name} on the {plant} plant"),
                         f"{name}: FF vs FF + NMPC on the {plant} plant (cf. Figs. 7-7 to 7-11)"))
            if {"ff", "nmpc"} <= set(runs):
                crit += _control_criteria(name, plant, runs)
    res = write_json(d / "control_results.json", json_safe(runs_out),
                     format="enginecal.pipeline.control", version=1)
    return StageOutput(
        result={"files": {"results": res}}, figures=figs, criteria=crit,
        tables=[{"title": "Closed loop", "columns": ["scenario", "plant", "controller",
                                                     "settle cycles (5 %)", "overshoot [%]",
                                                     "NOx peak [g/s]", "fallbacks"],
                 "rows": rows}])


def _settle(s) -> str:
    if s is None:
        return "n/a"
    return ", ".join("not settled" if v is None else str(v) for v in s)


def _control_criteria(name: str, plant: str, runs: dict) -> list[dict]:
    ff, mp = runs["ff"].metrics, runs["nmpc"].metrics
    out = []
    key = "settle_cycles_5pct_per_step"
    sf, sn = ff.get(key) or [], mp.get(key) or []
    if sf and sn:
        big = 10 ** 6
        ok = all((n if n is not None else big) <= (f if f is not None else big)
                 for f, n in zip(sf, sn, strict=False))
        out.append(_crit(f"{name} on {plant}: NMPC settles no later than FF (each step)",
                         f"NMPC {_settle(sn)} vs FF {_settle(sf)} cycles",
                         "NMPC ≤ FF (§7.6)", ok))
    nf, nn = ff.get("nox_peak_g_per_s"), mp.get("nox_peak_g_per_s")
    if nf is not None and nn is not None:
        out.append(_crit(f"{name} on {plant}: NOx peak under NMPC", f"{nn:.3f} vs {nf:.3f} g/s",
                         "NMPC ≤ FF × 1.02 (§7.6)", nn <= 1.02 * nf))
    return out


# ---------------------------------------------------------------------------- report
def run_report(ctx: StageContext) -> StageOutput:
    """The self-contained HTML report ``DIR/report.html`` from every stage's record."""
    from enginecal.report import write_report

    from .report import build_manifest

    manifest = build_manifest(ctx)
    path = write_report(manifest, ctx.out / "report.html")
    n = len(manifest["criteria"])
    met = sum(1 for c in manifest["criteria"] if c["met"] is True)
    return StageOutput(result={"files": {"report": path}, "criteria": n, "met": met,
                               "not_met": sum(1 for c in manifest["criteria"]
                                              if c["met"] is False)})


# ---------------------------------------------------------------------------- stages
SECONDS_PER_RUN = {"maf_reference": 4.0, "maf_reference2": 4.0, "maf": 4.0, "burn": 4.0,
                   "calibration": 12.0}
"""Wall time of one campaign run on one core of a 2-core machine [s] (MBT points of the MAF and
burn plans; the calibration plan's rows run at WOT first, then at their load): only the first
run's ETA, later ones take the stage's own last time."""
SECONDS_PER_CYCLE = 0.15
"""One simulated engine cycle of a stability test cell [s] (same machine)."""
SECONDS_PER_TEST_CELL = 15.0
"""A stability point's MBT search and convergence before its cycles [s] (the bundled
120-point, 84-cycle collection took 27 min on 2 cores: ~27 s per point and core)."""


def _workers(cfg) -> int:
    import os

    return max(1, cfg.workers or os.cpu_count() or 1)


def _eta_campaigns(cfg, bundled: bool) -> float:
    if bundled and cfg.campaigns.reuse_bundled:
        return 1.0
    return sum(getattr(cfg.campaigns, n).n * t for n, t in SECONDS_PER_RUN.items()) / _workers(cfg)


def _eta_stability(cfg, bundled: bool) -> float:
    if bundled and cfg.stability.reuse_bundled:
        return 1.0
    s = cfg.stability
    per_point = SECONDS_PER_TEST_CELL + s.cycles * SECONDS_PER_CYCLE
    return 2 * s.n_per_cmv * per_point / _workers(cfg)


def _eta_com(cfg, bundled: bool) -> float:
    if bundled and cfg.com.reuse_bundled:
        return 2.0
    return (cfg.com.n + cfg.com.n_dense) * 4.0 + 120.0 + (300.0 if cfg.com.validate_com else 0.0)


_ALL_CODE = ("engines", "physics", "sim")
STAGES: tuple[Stage, ...] = (
    Stage("spec", "Engine specification", run_spec, code=("engines",),
          eta_s={"quick": 1, "full": 1}),
    Stage("engine", "Chapter 2 — the engine simulated", run_engine, ("spec",), ("engine",),
          (*_ALL_CODE, "demo.py"), {"quick": 150, "full": 300}),
    Stage("campaigns", "Campaigns on the engine (§3.4, §5.2)", run_campaigns, ("spec",),
          ("campaigns",), (*_ALL_CODE, "doe"),
          _eta_campaigns),
    Stage("stability", "Stability collection (§4.4)", run_stability, ("spec",),
          ("stability",), (*_ALL_CODE, "doe", "sensors/stability.py"), _eta_stability),
    Stage("sensors", "Chapter 3 — virtual sensors", run_sensors, ("campaigns",),
          ("sensors", "criteria"), ("sensors", "surrogate"), {"quick": 30, "full": 30}),
    Stage("cov", "Chapter 4 — combustion stability", run_cov, ("stability",), (),
          ("sensors", "analysis"), {"quick": 15, "full": 15}),
    Stage("inverse", "§5.3 — inverse networks", run_inverse, ("campaigns", "cov"),
          ("inverse", "criteria"),
          ("calibration/inverse.py", "surrogate"), {"quick": 10, "full": 10}),
    Stage("maps", "Chapter 5 — optimal set-point maps", run_maps,
          ("engine", "cov", "inverse"), ("maps",), ("calibration", "surrogate"),
          {"quick": 40, "full": 120}),
    Stage("com", "Chapter 6 — control-oriented model", run_com, ("campaigns", "maps"),
          ("com", "criteria"),
          ("control/com.py", "control/com_fit.py", "control/com_data.py",
           "control/com_validate.py", "control/plots.py", "control/data"), _eta_com),
    Stage("control", "Chapter 7 — transient control", run_control_stage, ("com", "maps"),
          ("control",), ("control", "sim"), {"quick": 90, "full": 600}),
    Stage("report", "Report", run_report, ("spec", "engine", "campaigns", "stability",
                                           "sensors", "cov", "inverse", "maps", "com",
                                           "control"), ("criteria",),
          ("report", "pipeline/report.py"),
          {"quick": 5, "full": 10}),
)
"""Every stage in order; ``enginecal run`` runs them with :func:`~.runner.run_stages`."""


def stage_names() -> list[str]:
    return [s.name for s in STAGES]


def check_names(names, field: str) -> None:
    for n in names:
        if n not in stage_names():
            raise bad(field, repr(n), "one of " + ", ".join(stage_names()))

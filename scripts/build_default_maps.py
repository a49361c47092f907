"""Calibrate the default engine and check the maps on it (issue 12 items 7-8; chapter 5 results).

1. ``enginecal calibrate`` on the bundled engine with its bundled inverse networks and COV model:
   1000-6000 rpm in 250 rpm steps x 50-850 kPa in 50 kPa steps (21 x 17), both objectives
   (fuel; fuel + stability with the auto weight ratio), full load from the engine at WOT and
   MBT spark (default cams), rate-limit smoothing, into ``work/default_maps/`` (maps.parquet,
   calibration.json, figures);
2. ``enginecal maps verify`` at 20 cells of the fuel + stability maps (the engine in target-BMEP
   mode at the set point) with a direct engine search at 3 of them;
3. bundles the maps as ``src/enginecal/calibration/data/maps_default.parquet`` (the feed-forward
   controller's default maps), the figures as ``docs/figures/calibration_*.png`` and the
   summary, the findings and the check as ``docs/calibration_results.json``.

    python scripts/build_default_maps.py [--skip-calibrate] [--skip-verify]

About 2 min for step 1 (1 min the full-load curve) and 10-20 min for step 2 on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WORK = ROOT / "work/default_maps"
DATA = ROOT / "src/enginecal/calibration/data"
FIGURES = ROOT / "docs/figures"


def _cli(*args: str) -> dict:
    cmd = [sys.executable, "-m", "enginecal.cli", *args, "--json"]
    print("$ enginecal " + " ".join(args), flush=True)
    res = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(res.stdout)


def main() -> None:
    from enginecal.io import json_safe, read_json, write_json

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-calibrate", action="store_true")
    ap.add_argument("--skip-verify", action="store_true")
    args = ap.parse_args()
    WORK.mkdir(parents=True, exist_ok=True)
    maps = WORK / "maps.parquet"
    if not args.skip_calibrate:
        summary = _cli("calibrate", "--rpm", "1000:6000:250", "--bmep-kpa", "50:850:50",
                       "--objective", "both", "--full-load", "wot", "--out", str(WORK))
    else:  # the findings again, by the current code, from the maps
        from enginecal.calibration.findings import chapter5_findings
        from enginecal.calibration.maps import read_maps
        from enginecal.engines.spec import load_engine

        summary = read_json(WORK / "calibration.json", "summary")
        v = load_engine().valves
        summary["findings"] = chapter5_findings(read_maps(maps), {
            "overlap_deg": float(v.overlap_deg), "icl_atdc": float(v.intake.default_centreline),
            "ecl_btdc": float(v.exhaust.default_centreline)})
    report: dict = {"calibration": summary}
    out_json = ROOT / "docs/calibration_results.json"
    if not args.skip_verify:
        report["verify"] = _cli("maps", "verify", str(maps), "--cells", "20",
                                "--engine-search", "3")
    elif out_json.exists():
        old = read_json(out_json, "results")
        if "verify" in old:
            report["verify"] = old["verify"]
    shutil.copyfile(maps, DATA / "maps_default.parquet")
    from enginecal.calibration.maps import read_maps
    from enginecal.calibration.plots import write_map_figures

    write_map_figures(read_maps(maps), WORK)  # the figures of the current plotting code
    FIGURES.mkdir(parents=True, exist_ok=True)
    for png in sorted(WORK.glob("*.png")):
        shutil.copyfile(png, FIGURES / f"calibration_{png.name}")
    write_json(out_json, json_safe(report), format="enginecal.calibration.results", version=1)
    for name, f in summary.get("findings", {}).items():
        verdict = {True: "holds", False: "does not hold", None: "undecided"}[f["holds"]]
        print(f"finding {name}: {verdict}: {f['statement']}")
    v = report.get("verify")
    if v:
        print(f"verify: {v['n_cells']} cells, {v['failed']} failed, |bsfc error| mean "
              f"{v['bsfc_error_pct_mean_abs']:.2f} % max {v['bsfc_error_pct_max_abs']:.2f} %, "
              f"max |BMEP error| {v['bmep_error_kpa_max_abs']:.2f} kPa")
        for s in v.get("engine_search", []):
            print(f"  engine search {s['rpm']:.0f} rpm {s['bmep_kpa']:.0f} kPa: maps' point "
                  f"{s.get('reference_gap_pct', float('nan')):+.2f} % from the engine's best")


if __name__ == "__main__":
    main()

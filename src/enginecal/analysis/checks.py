"""Plausibility checks of a pressure analysis: what a new user's measured file often gets wrong.

:func:`plausibility_warnings` looks at the data as read, the per-cycle results and the summary
of :func:`enginecal.analysis.pressure.analyze_cycles` and returns warnings (``code``,
``message``; the message is one line, ``<field>: <value>: <what to do>``):

* ``tdc_offset`` — the gross IMEP is negative and the peak pressure lies far from the assumed
  firing TDC: typically a 0…720 deg record whose firing TDC is at 360 deg, analysed without
  ``--tdc-offset-deg``. The suggested offset is the recorded angle nearest the peak pressure's
  TDC.
* ``spark_sign`` — a spark after TDC (negative advance) while the charge is already 10 % burned
  before that angle: the advance was probably given with the wrong sign (it is positive before
  TDC).
* ``motored`` — cycles without combustion (max p(θ)/p(−θ) below the motored threshold): their
  MFB angles are reported as null. Not reported with a ``tdc_offset`` warning of the first
  kind, which makes every cycle look motored.
* ``stitched`` — a cycle boundary where the pressure or the crank angle jumps far more than at
  the other boundaries: blocks recorded separately and joined.
* ``incomplete`` — cycles with fewer samples than the others, dropped from the statistics.
"""

from __future__ import annotations

import itertools

import numpy as np

from enginecal.analysis.pressure import (
    MOTORED_PRESSURE_RATIO,
    CylinderGeometry,
    analyze_cycle,
)

__all__ = ["plausibility_warnings", "stitched_boundaries"]

STITCH_RELATIVE_JUMP = 0.05
"""A boundary pressure jump above this fraction of the boundary pressure (plus the typical
jump) counts as a discontinuity."""
STITCH_TYPICAL_FACTOR = 3.0
"""... and above this multiple of the median boundary jump."""
SPARK_CHECK_CYCLES = 5
"""Cycles re-analysed without the spark window for the spark-sign check."""


def _split(data: dict) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(cycle, crank_deg, pressure_pa) per cycle, in order of first appearance, rows in file
    order."""
    cyc = np.asarray(data["cycle"])
    th = np.asarray(data["crank_deg"], dtype=float)
    p = np.asarray(data["pressure_pa"], dtype=float)
    order = np.argsort(cyc, kind="stable")
    ids, first, counts = np.unique(cyc, return_index=True, return_counts=True)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    out = []
    for g in np.argsort(first):
        rows = order[starts[g]: starts[g] + counts[g]]
        out.append((int(ids[g]), th[rows], p[rows]))
    return out


def stitched_boundaries(data: dict, dropped: tuple[int, ...] | list[int] = ()) -> list[dict]:
    """Cycle boundaries (consecutive cycles in the file) where the record is not continuous.

    At each boundary the jump of the pressure from the last sample of one cycle to the first
    of the next, and the crank-angle gap (mod 720 deg), are compared with the typical
    boundary: a pressure jump above ``STITCH_TYPICAL_FACTOR`` × the median jump (with three
    or more boundaries; else 10 × the typical sample-to-sample change there) plus
    ``STITCH_RELATIVE_JUMP`` × the boundary pressure, or a crank gap that differs from the
    typical gap by more than half a sample step, is reported.

    Returns
    -------
    list of dict
        ``after_cycle``, ``before_cycle``, ``pressure_jump_kpa``, ``typical_jump_kpa``,
        ``crank_gap_deg``, ``typical_gap_deg``.
    """
    parts = [c for c in _split(data) if c[1].size >= 3]
    if len(parts) < 2:
        return []
    steps = np.concatenate([np.diff(np.sort(t)) for _, t, _ in parts])
    steps = steps[(steps > 0) & (steps < 360.0)]
    step = float(np.median(steps)) if steps.size else 1.0
    jumps, gaps, p_ref, local = [], [], [], []
    for (_, t0, p0), (_, t1, p1) in itertools.pairwise(parts):
        jumps.append(abs(p1[0] - p0[-1]))
        gaps.append(float(np.mod(t1[0] - t0[-1], 720.0)))
        p_ref.append(0.5 * (abs(p1[0]) + abs(p0[-1])))
        local.append(float(np.median(np.abs(np.concatenate([np.diff(p0[-5:]),
                                                             np.diff(p1[:5])])))))
    jumps, gaps = np.array(jumps), np.array(gaps)
    typical_jump = float(np.median(jumps))
    typical_gap = float(np.median(gaps))
    scale = STITCH_RELATIVE_JUMP * float(np.median(p_ref))
    if jumps.size >= 3:
        threshold = STITCH_TYPICAL_FACTOR * typical_jump + scale
    else:
        threshold = 10.0 * float(np.median(local)) + scale
    out = []
    for k in range(jumps.size):
        gap_off = abs(gaps[k] - typical_gap)
        gap_off = min(gap_off, 720.0 - gap_off)
        if jumps[k] > threshold or gap_off > 0.5 * step:
            a, b = parts[k][0], parts[k + 1][0]
            if a in dropped and b in dropped:
                continue
            out.append({"after_cycle": a, "before_cycle": b,
                        "pressure_jump_kpa": jumps[k] / 1e3,
                        "typical_jump_kpa": typical_jump / 1e3,
                        "crank_gap_deg": float(gaps[k]), "typical_gap_deg": typical_gap})
    return out


def _median(values) -> float:
    a = np.asarray([v for v in values if v is not None], dtype=float)
    a = a[np.isfinite(a)]
    return float(np.median(a)) if a.size else float("nan")


def plausibility_warnings(
    data: dict,
    per_cycle: list[dict],
    summary: dict,
    geometry: CylinderGeometry,
    *,
    tdc_offset_deg: float = 0.0,
    spark_btdc: float | None = None,
    analysis_kw: dict | None = None,
) -> list[dict]:
    """Warnings about implausible input (see the module docstring).

    Parameters
    ----------
    data : dict
        The long form as read (``cycle``, ``crank_deg`` [deg, as recorded], ``pressure_pa``).
    per_cycle, summary
        The results of ``analyze_cycles`` on ``data``.
    geometry : CylinderGeometry
        The geometry used.
    tdc_offset_deg : float
        The TDC offset used [deg].
    spark_btdc : float, optional
        The spark advance given [deg BTDC].
    analysis_kw : dict, optional
        The other ``analyze_cycle`` options used (for re-analysis without the spark window).

    Returns
    -------
    list of dict
        ``{"code": ..., "message": ...}`` in a fixed order.
    """
    warnings: list[dict] = []
    th = np.asarray(data["crank_deg"], dtype=float)
    n_cycles = len(per_cycle)

    # 1. TDC offset: negative gross IMEP with the peak pressure far from firing TDC
    gross = summary.get("imep_gross_mean_kpa", float("nan"))
    peak_deg = _median(r.get("peak_pressure_deg") for r in per_cycle)
    tdc_wrong = bool(np.isfinite(gross) and gross < 0.0 and np.isfinite(peak_deg)
                     and abs(peak_deg) > 90.0)
    if tdc_wrong:
        recorded = "0..720" if th.min() >= 0.0 and th.max() > 360.0 else "-360..360"
        suggest = float(np.mod(tdc_offset_deg + (360.0 if abs(peak_deg) > 270.0
                                                  else peak_deg), 720.0))
        warnings.append({"code": "tdc_offset", "message": (
            f"tdc_offset_deg: {tdc_offset_deg:g}: gross IMEP is negative "
            f"({gross:.4g} kPa) and the peak pressure lies {peak_deg:.0f} deg from the assumed "
            f"firing TDC in this {recorded} deg record: firing TDC is probably at "
            f"{suggest:g} deg recorded; try --tdc-offset-deg {suggest:g}")})
    elif np.isfinite(gross) and gross < 0.0 and summary.get("motored_cycles", 0) < n_cycles:
        warnings.append({"code": "tdc_offset", "message": (
            f"tdc_offset_deg: {tdc_offset_deg:g}: gross IMEP is negative ({gross:.4g} kPa) "
            "for fired cycles: check the crank-angle convention (--tdc-offset-deg) and the "
            "pegging")})

    # 2. spark advance of the wrong sign
    fired = [r for r in per_cycle if r.get("combustion") == "fired"]
    if spark_btdc is not None and spark_btdc < 0.0 and fired:
        kw = dict(analysis_kw or {})
        kw.pop("spark_deg", None)
        parts = {c: (t, p) for c, t, p in _split(data)}
        m10 = []
        for r in fired[:SPARK_CHECK_CYCLES]:
            t, p = parts[int(r["cycle"])]
            m10.append(analyze_cycle(t, p, geometry, tdc_offset_deg=tdc_offset_deg,
                                     **kw)["mfb10_deg"])
        m10_deg = _median(m10)
        if np.isfinite(m10_deg) and m10_deg < -spark_btdc:
            warnings.append({"code": "spark_sign", "message": (
                f"spark_btdc: {spark_btdc:g}: a spark {-spark_btdc:g} deg after TDC, but 10 % "
                f"of the charge has burned by {m10_deg:.1f} deg ATDC: the spark advance is "
                f"positive before TDC; did you mean --spark-btdc {-spark_btdc:g}?")})

    # 3. motored cycles
    motored = [r["cycle"] for r in per_cycle if r.get("combustion") == "motored"]
    if motored and not tdc_wrong:  # with TDC 360 deg off every cycle looks motored
        which = "all cycles are" if len(motored) == n_cycles else (
            f"{len(motored)} of {n_cycles} cycles are")
        listed = ", ".join(str(c) for c in motored[:8]) + (", …" if len(motored) > 8 else "")
        warnings.append({"code": "motored", "message": (
            f"combustion: motored: {which} motored (no combustion: max p(θ)/p(−θ) below "
            f"{MOTORED_PRESSURE_RATIO:g}; cycle {listed}): their MFB angles and burn "
            "durations are null")})

    # 4. stitched blocks
    dropped = list(summary.get("dropped_cycles", []))
    stitches = stitched_boundaries(data, dropped)
    if stitches:
        s = stitches[0]
        more = f" (and {len(stitches) - 1} more boundaries)" if len(stitches) > 1 else ""
        warnings.append({"code": "stitched", "message": (
            f"cycle: boundary {s['after_cycle']}→{s['before_cycle']}: the record is not "
            f"continuous there (pressure jumps {s['pressure_jump_kpa']:.3g} kPa, typical "
            f"{s['typical_jump_kpa']:.3g} kPa; crank angle gap {s['crank_gap_deg']:.3g} deg, "
            f"typical {s['typical_gap_deg']:.3g} deg){more}: cycles stitched across a block "
            "boundary? Analyse the blocks separately"), "boundaries": stitches})

    # 5. incomplete cycles
    if dropped:
        counts = {c: t.size for c, t, _ in _split(data)}
        full = int(np.median(list(counts.values())))
        listed = ", ".join(f"{c} ({counts.get(c, 0)} of {full} samples)" for c in dropped[:5])
        warnings.append({"code": "incomplete", "message": (
            f"cycle: {len(dropped)} incomplete cycle{'s' if len(dropped) > 1 else ''} "
            f"dropped: {listed}{', …' if len(dropped) > 5 else ''}; statistics over "
            f"{n_cycles} cycles")})
    return warnings

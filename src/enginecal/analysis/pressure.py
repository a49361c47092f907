"""Cylinder-pressure analysis: IMEP, PMEP, apparent heat release, MFB, pegging, COV.

Pure numpy functions (docs/physics.md §8.2 and §11; docs/design.md §4 and §6.2). SI inside
(Pa, m³, J), crank angle θ in degrees with θ = 0 at firing TDC; public output keys carry their unit.

Conventions used here (stated because the literature varies):

* Crank angle: traces in 0…720 (detected when min θ ≥ 0 and max θ > 360) or −360…+360 are
  wrapped into [−360, 360) after subtracting ``tdc_offset_deg`` (the crank angle at which the
  true firing TDC appears in the recorded data), so θ_analysis = θ_recorded − tdc_offset_deg.
  The grid must be uniform with a step of at most 1 deg (0.1–1 deg intended).
* IMEP gross: ∫ p dV over −180…+180 (trapezoid on the samples, end points interpolated).
  IMEP net: ∮ p dV over the full 720 deg, only when the trace spans the whole cycle (the closing
  segment from the last sample back to the first + 720 deg is included); otherwise NaN.
  PMEP = IMEP gross − IMEP net (> 0 means pumping loss).
* Combustion window: from ``spark_deg`` (crank angle ATDC, negative before TDC) when given,
  else from −40 deg, to +100 deg (an EVO-ish end).
* Pegging (``peg``): ``"map"`` sets the mean pressure over −185…−175 deg (BDC of intake) to
  ``map_pa``; ``"polytropic"`` fits p = C V^−n − Δ over −100…−60 deg with n =
  ``peg_polytropic_n`` (default: ``polytropic_n``) and adds Δ.
* Rassweiler–Withrow MFB: Δp_c,i = p_{i+1} − p_i (V_i/V_{i+1})^k with k = ``polytropic_n``,
  scaled by V_i/V_TDC, cumulated from the window start and normalised by its maximum in the
  window.
* Heat-release MFB: apparent net heat release dQ/dθ = γ/(γ−1) p dV/dθ + 1/(γ−1) V dp/dθ
  (dp/dθ by central differences), cumulated by the trapezoid rule from the window start and
  normalised between its minimum (before the maximum) and its maximum in the window.
* MFB angles: first crossing, linear interpolation between samples.
* burn_0_10_deg: MFB10 − spark when ``spark_deg`` is given, else MFB10 − MFB1 (RW).
  burn_10_90_deg: MFB90 − MFB10 (RW).
* (dp/dθ)max: maximum of the central-difference dp/dθ over the combustion window.
* Motored cycles: the pressure ratio PR(θ) = p(θ) / p(−θ) (expansion over the mirrored
  compression sample, after pegging) is evaluated for θ in 5…90 deg; its maximum is
  ``pressure_ratio_max``. A cycle with PR_max < ``motored_pressure_ratio`` (1.1) has no
  combustion (``combustion = "motored"``): its MFB angles and burn durations are NaN, since a
  normalised heat release of a cycle without combustion would give meaningless angles.
  ``combustion`` is ``"unknown"`` when the trace does not cover −90…90 deg.
* Incomplete cycles (``analyze_cycles``): a cycle with fewer samples than the median cycle of the
  data set (e.g. the last one cut short by the end of the recording) is dropped from the
  statistics and counted (``incomplete_cycles``, ``dropped_cycles``).
* COV of IMEP (``analyze_cycles``): sample std (ddof=1) / mean · 100 of IMEP net when every
  cycle has it, otherwise of IMEP gross (``cov_imep_basis`` says which); LNV = min/mean of the
  same IMEP.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from enginecal.analysis.io import read_pressure_table  # noqa: F401 (public alias here)
from enginecal.errors import bad
from enginecal.physics.kinematics import cylinder_volume_array_m3

WINDOW_START_DEFAULT_DEG = -40.0
WINDOW_END_DEG = 100.0
MFB_LEVELS = (1, 5, 10, 50, 90)
MOTORED_PRESSURE_RATIO = 1.1
"""Below this maximum of p(θ)/p(−θ) over 5…90 deg a cycle counts as motored (no combustion)."""
PRESSURE_RATIO_WINDOW_DEG = (5.0, 90.0)
_TOL_DEG = 1e-6


@dataclass(frozen=True)
class CylinderGeometry:
    """Slider-crank geometry of one cylinder: bore, stroke, rod length [m], compression ratio."""

    bore_m: float
    stroke_m: float
    conrod_m: float
    compression_ratio: float

    @classmethod
    def from_spec(cls, spec) -> CylinderGeometry:
        """Build from an EngineSpec (``spec.geometry``) or directly from its geometry block."""
        g = getattr(spec, "geometry", spec)
        return cls(
            bore_m=float(g.bore_m),
            stroke_m=float(g.stroke_m),
            conrod_m=float(g.conrod_m),
            compression_ratio=float(g.compression_ratio),
        )

    @property
    def displacement_m3(self) -> float:
        """Swept volume V_d = π B² S / 4 [m³]."""
        return 0.25 * np.pi * self.bore_m**2 * self.stroke_m

    @property
    def clearance_volume_m3(self) -> float:
        """V_c = V_d / (r_c − 1) [m³] (volume at TDC)."""
        return self.displacement_m3 / (self.compression_ratio - 1.0)

    def volume_m3(self, theta_deg) -> np.ndarray:
        """Cylinder volume V(θ) [m³] for crank angle(s) θ [deg from firing TDC].

        Results for 1-D grids are memoised by their exact bytes (the cycles of a data set share
        one crank-angle grid), which makes multi-cycle analysis about twice as fast.
        """
        th = np.asarray(theta_deg, dtype=float)
        key = (self, th.shape, th.tobytes()) if th.ndim == 1 and th.size > 16 else None
        if key is not None:
            hit = _VOLUME_CACHE.get(key)
            if hit is not None:
                return hit
        v = cylinder_volume_array_m3(
            np.radians(th), self.bore_m, self.stroke_m, self.conrod_m, self.compression_ratio
        )
        if key is not None:
            if len(_VOLUME_CACHE) >= 64:
                _VOLUME_CACHE.clear()
            v.setflags(write=False)
            _VOLUME_CACHE[key] = v
        return v

    def dvdtheta_m3_per_deg(self, theta_deg) -> np.ndarray:
        """Analytic dV/dθ [m³/deg] (docs/physics.md §1.1, per degree)."""
        t = np.radians(np.asarray(theta_deg, dtype=float))
        a = 0.5 * self.stroke_m
        area = 0.25 * np.pi * self.bore_m**2
        s = np.sin(t)
        root = np.sqrt(np.maximum(self.conrod_m**2 - (a * s) ** 2, 1e-300))
        return area * a * s * (1.0 + a * np.cos(t) / root) * (np.pi / 180.0)


_VOLUME_CACHE: dict = {}


def _prepare(theta_deg, p_pa, tdc_offset_deg: float):
    """Validate, shift by the TDC offset, wrap into [−360, 360), sort; return θ, p, step, full."""
    theta = np.asarray(theta_deg, dtype=float).ravel()
    p = np.asarray(p_pa, dtype=float).ravel()
    if theta.size != p.size:
        raise bad("crank_deg", f"{theta.size} samples", f"same length as pressure ({p.size})")
    if theta.size < 3:
        raise bad("crank_deg", f"{theta.size} samples", "at least 3 samples per cycle")
    if not np.all(np.isfinite(theta)):
        raise bad("crank_deg", "non-finite value", "finite crank angles only")
    if not np.all(np.isfinite(p)):
        raise bad("pressure_pa", "non-finite value", "finite pressures only")
    if not np.isfinite(tdc_offset_deg):
        raise bad("tdc_offset_deg", tdc_offset_deg, "a finite angle in deg")
    lo, hi = theta.min(), theta.max()
    if lo < -360.0 - _TOL_DEG or hi > 720.0 + _TOL_DEG:
        raise bad("crank_deg", f"range {lo:g}..{hi:g}", "within 0..720 or -360..360 deg")
    th = theta - float(tdc_offset_deg)
    th = np.mod(th + 360.0, 720.0) - 360.0
    th[th >= 360.0 - 1e-9] -= 720.0  # guard against round-off at the wrap point
    order = np.argsort(th, kind="stable")
    th, p = th[order], p[order]
    keep = np.concatenate([[True], np.diff(th) > 1e-9])
    th, p = th[keep], p[keep]
    d = np.diff(th)
    step = float(np.median(d))
    if step > 1.0 + 1e-6 or not np.allclose(d, step, rtol=0.0, atol=max(1e-6, 1e-4 * step)):
        raise bad("crank_deg", f"step {step:g} deg", "a uniform grid with step <= 1 deg")
    full = th.size * step >= 720.0 - 1e-3 * step
    return th, p, step, bool(full)


def _pdv_j(theta, p, geometry: CylinderGeometry, lo: float, hi: float) -> float:
    """∫ p dV [J] between crank angles lo and hi (trapezoid); NaN if not covered."""
    if theta[0] > lo + _TOL_DEG or theta[-1] < hi - _TOL_DEG:
        return float("nan")
    inner = (theta > lo + _TOL_DEG) & (theta < hi - _TOL_DEG)
    th = np.concatenate([[lo], theta[inner], [hi]])
    ps = np.interp(th, theta, p)
    v = geometry.volume_m3(th)
    return float(np.sum(0.5 * (ps[1:] + ps[:-1]) * np.diff(v)))


def _closed_pdv_j(theta, p, geometry: CylinderGeometry) -> float:
    """∮ p dV [J] over a full periodic cycle (includes the closing segment)."""
    th = np.concatenate([theta, [theta[0] + 720.0]])
    ps = np.concatenate([p, [p[0]]])
    v = geometry.volume_m3(th)
    return float(np.sum(0.5 * (ps[1:] + ps[:-1]) * np.diff(v)))


def pressure_ratio_max(theta, p) -> float:
    """max of p(θ)/p(−θ) over θ in 5…90 deg [-] (NaN when −90…90 is not covered or p ≤ 0).

    ``theta`` [deg] sorted, θ = 0 at firing TDC; ``p`` [Pa] pegged. About 1 (slightly less,
    heat loss) for a motored cycle, well above for a fired one.
    """
    lo, hi = PRESSURE_RATIO_WINDOW_DEG
    if theta.size < 3 or theta[0] > -hi + _TOL_DEG or theta[-1] < hi - _TOL_DEG:
        return float("nan")
    sel = (theta >= lo - _TOL_DEG) & (theta <= hi + _TOL_DEG)
    if not np.any(sel):
        return float("nan")
    pe = p[sel]
    pc = np.interp(-theta[sel], theta, p)
    if np.any(pc <= 0.0):
        return float("nan")
    return float(np.max(pe / pc))


def _peg_offset_pa(theta, p, geometry, peg, map_pa, polytropic_n) -> float:
    """Pressure offset [Pa] to add to the trace for the chosen pegging method."""
    if peg is None:
        return 0.0
    if peg == "map":
        if map_pa is None or not np.isfinite(map_pa) or map_pa <= 0.0:
            raise bad("map_pa", map_pa, "a positive pressure in Pa when peg='map'")
        sel = np.abs(theta + 180.0) <= 5.0 + _TOL_DEG
        if not np.any(sel):
            raise bad("crank_deg", "no samples within -185..-175", "needed for peg='map'")
        return float(map_pa - np.mean(p[sel]))
    if peg == "polytropic":
        sel = (theta >= -100.0 - _TOL_DEG) & (theta <= -60.0 + _TOL_DEG)
        if np.count_nonzero(sel) < 3:
            raise bad("crank_deg", "fewer than 3 samples in -100..-60", "needed for polytropic")
        # p_meas = C V^-n − Δ: least squares line in x = V^-n; offset to add = Δ = −intercept.
        x = geometry.volume_m3(theta[sel]) ** (-polytropic_n)
        y = p[sel]
        xm, ym = x.mean(), y.mean()
        slope = np.sum((x - xm) * (y - ym)) / np.sum((x - xm) ** 2)
        return float(-(ym - slope * xm))
    raise bad("peg", repr(peg), "None, 'map' or 'polytropic'")


def _crossing_deg(theta, f, level: float, i0: int, i1: int) -> float:
    """First crank angle in theta[i0..i1] where f reaches level (linear interpolation)."""
    seg = f[i0 : i1 + 1]
    hits = np.nonzero(seg >= level)[0]
    if hits.size == 0:
        return float("nan")
    j = i0 + int(hits[0])
    if j == i0:
        return float(theta[j])
    f0, f1 = f[j - 1], f[j]
    frac = (level - f0) / (f1 - f0) if f1 != f0 else 0.0
    return float(theta[j - 1] + frac * (theta[j] - theta[j - 1]))


def analyze_cycle(
    theta_deg,
    p_pa,
    geometry: CylinderGeometry,
    *,
    gamma: float = 1.32,
    tdc_offset_deg: float = 0.0,
    peg: str | None = None,
    map_pa: float | None = None,
    polytropic_n: float = 1.32,
    spark_deg: float | None = None,
    peg_polytropic_n: float | None = None,
    motored_pressure_ratio: float | None = MOTORED_PRESSURE_RATIO,
) -> dict:
    """Analyse ONE cycle of cylinder pressure p [Pa] on a uniform crank-angle grid θ [deg].

    Returns a dict with scalar results (``imep_gross_kpa``, ``imep_net_kpa``, ``pmep_kpa``,
    ``mfb{1,5,10,50,90}_deg`` (Rassweiler–Withrow), ``mfb{...}_hr_deg`` (heat release),
    ``burn_0_10_deg``, ``burn_10_90_deg``, ``burn_10_90_hr_deg``, ``peak_pressure_bar``,
    ``peak_pressure_deg``, ``dpdtheta_max_bar_per_deg``, ``peg_offset_kpa`` (added to the trace),
    ``heat_release_total_j``, ``pressure_ratio_max``, ``combustion`` — ``"fired"``,
    ``"motored"`` or ``"unknown"``, ``samples``) and the window arrays ``window_theta_deg``,
    ``heat_release_rate_j_per_deg``, ``heat_release_cum_j``, ``mfb_rw``, ``mfb_hr``.

    ``gamma`` is the ratio of specific heats of the heat release, ``polytropic_n`` the
    Rassweiler–Withrow index and ``peg_polytropic_n`` the index of the polytropic pegging
    (default: ``polytropic_n``). ``motored_pressure_ratio`` (None: no check) is the
    threshold of the motored-cycle test. Conventions: see the module docstring.
    """
    if not (gamma > 1.0):
        raise bad("gamma", gamma, "a ratio of specific heats > 1")
    if not (polytropic_n > 1.0):
        raise bad("polytropic_n", polytropic_n, "a polytropic index > 1")
    peg_n = polytropic_n if peg_polytropic_n is None else peg_polytropic_n
    if not (peg_n > 1.0):
        raise bad("peg_polytropic_n", peg_n, "a polytropic index > 1")
    theta, p, step, full = _prepare(theta_deg, p_pa, tdc_offset_deg)
    offset = _peg_offset_pa(theta, p, geometry, peg, map_pa, peg_n)
    p = p + offset

    vd = geometry.displacement_m3
    w_gross = _pdv_j(theta, p, geometry, -180.0, 180.0)
    w_net = _closed_pdv_j(theta, p, geometry) if full else float("nan")
    out: dict = {
        "imep_gross_kpa": w_gross / vd / 1e3,
        "imep_net_kpa": w_net / vd / 1e3,
        "pmep_kpa": (w_gross - w_net) / vd / 1e3,
        "peg_offset_kpa": offset / 1e3,
    }
    ipk = int(np.argmax(p))
    out["peak_pressure_bar"] = float(p[ipk] / 1e5)
    out["peak_pressure_deg"] = float(theta[ipk])
    out["samples"] = int(theta.size)
    pr = pressure_ratio_max(theta, p)
    out["pressure_ratio_max"] = pr
    if not np.isfinite(pr):
        out["combustion"] = "unknown"
    elif motored_pressure_ratio is not None and pr < motored_pressure_ratio:
        out["combustion"] = "motored"
    else:
        out["combustion"] = "fired"

    # Combustion window.
    if spark_deg is not None and not (-180.0 <= spark_deg < WINDOW_END_DEG):
        raise bad("spark_deg", spark_deg, "a crank angle ATDC in -180..100 deg")
    w_lo = float(spark_deg) if spark_deg is not None else WINDOW_START_DEFAULT_DEG
    sel = (theta >= w_lo - _TOL_DEG) & (theta <= WINDOW_END_DEG + _TOL_DEG)
    nan = float("nan")
    idx = np.nonzero(sel)[0]
    covered = (
        idx.size >= 3
        and theta[idx[0]] <= w_lo + step
        and theta[idx[-1]] >= WINDOW_END_DEG - step
        and np.all(np.diff(idx) == 1)
    )
    if not covered:
        for lv in MFB_LEVELS:
            out[f"mfb{lv}_deg"] = nan
            out[f"mfb{lv}_hr_deg"] = nan
        out.update(
            burn_0_10_deg=nan,
            burn_10_90_deg=nan,
            burn_10_90_hr_deg=nan,
            dpdtheta_max_bar_per_deg=nan,
            heat_release_total_j=nan,
            window_theta_deg=np.empty(0),
            heat_release_rate_j_per_deg=np.empty(0),
            heat_release_cum_j=np.empty(0),
            mfb_rw=np.empty(0),
            mfb_hr=np.empty(0),
        )
        return out

    dpdth = np.gradient(p, step)  # Pa/deg, central differences
    tw, pw, dpw = theta[idx], p[idx], dpdth[idx]
    vw = geometry.volume_m3(tw)
    dvw = geometry.dvdtheta_m3_per_deg(tw)
    out["dpdtheta_max_bar_per_deg"] = float(np.max(dpw) / 1e5)

    # Apparent net heat release.
    dq = gamma / (gamma - 1.0) * pw * dvw + vw * dpw / (gamma - 1.0)
    q = np.concatenate([[0.0], np.cumsum(0.5 * (dq[1:] + dq[:-1]) * np.diff(tw))])
    imax = int(np.argmax(q))
    imin = int(np.argmin(q[: imax + 1]))
    span = q[imax] - q[imin]
    mfb_hr = (q - q[imin]) / span if span > 0 else np.full_like(q, nan)

    # Rassweiler–Withrow.
    dpc = pw[1:] - pw[:-1] * (vw[:-1] / vw[1:]) ** polytropic_n
    dps = dpc * vw[:-1] / geometry.clearance_volume_m3
    cum = np.concatenate([[0.0], np.cumsum(dps)])
    cmax = cum.max()
    mfb_rw = cum / cmax if cmax > 0 else np.full_like(cum, nan)
    irw = int(np.argmax(cum))

    n = tw.size - 1
    for lv in MFB_LEVELS:
        out[f"mfb{lv}_deg"] = _crossing_deg(tw, mfb_rw, lv / 100.0, 0, irw if cmax > 0 else n)
        out[f"mfb{lv}_hr_deg"] = _crossing_deg(tw, mfb_hr, lv / 100.0, imin, imax)
    start = float(spark_deg) if spark_deg is not None else out["mfb1_deg"]
    out["burn_0_10_deg"] = out["mfb10_deg"] - start
    out["burn_10_90_deg"] = out["mfb90_deg"] - out["mfb10_deg"]
    out["burn_10_90_hr_deg"] = out["mfb90_hr_deg"] - out["mfb10_hr_deg"]
    out["heat_release_total_j"] = float(span)
    out["window_theta_deg"] = tw
    out["heat_release_rate_j_per_deg"] = dq
    out["heat_release_cum_j"] = q
    out["mfb_rw"] = mfb_rw
    out["mfb_hr"] = mfb_hr
    if out["combustion"] == "motored":  # no combustion: MFB angles would be meaningless
        for lv in MFB_LEVELS:
            out[f"mfb{lv}_deg"] = nan
            out[f"mfb{lv}_hr_deg"] = nan
        out.update(burn_0_10_deg=nan, burn_10_90_deg=nan, burn_10_90_hr_deg=nan)
    return out


def _std(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.std(x, ddof=1)) if x.size >= 2 else float("nan")


def _mean(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.mean(x)) if x.size else float("nan")


def analyze_cycles(cycle, crank_deg, pressure_pa, geometry: CylinderGeometry, *,
                   drop_incomplete: bool = True, **kw):
    """Analyse long-form data (columns cycle, crank_deg, pressure_pa); kw go to analyze_cycle.

    Returns (per_cycle, summary): per_cycle is a list of ``analyze_cycle`` dicts (with a
    ``cycle`` key) in order of first appearance; summary has ``cycles``, ``imep_net_mean_kpa``,
    ``imep_gross_mean_kpa``, ``imep_mean_kpa`` and ``cov_imep_pct`` / ``lnv_imep`` of the basis
    named in ``cov_imep_basis`` (net when all cycles have it, else gross; sample std, ddof=1),
    ``pmep_mean_kpa``, ``mfb{10,50,90}_mean_deg`` / ``_std_deg``, ``burn_10_90_mean_deg`` /
    ``_std_deg``, ``peak_pressure_mean_bar`` / ``_std_bar``, ``peak_pressure_std_deg``,
    ``motored_cycles`` (cycles without combustion), ``incomplete_cycles`` and
    ``dropped_cycles`` (with ``drop_incomplete``, cycles with fewer samples than the median
    cycle are left out of ``per_cycle`` and of every statistic; their numbers are listed).

    Parameters
    ----------
    cycle : array_like of int
        Cycle number of each sample.
    crank_deg : array_like of float
        Crank angle of each sample [deg, 0 = firing TDC, −360..360], uniform within a cycle
        (docs/conventions.md; a 0..720 record takes ``tdc_offset_deg``).
    pressure_pa : array_like of float
        Cylinder pressure of each sample [Pa].
    geometry : CylinderGeometry
        Bore, stroke, rod length [m] and compression ratio [-] (``CylinderGeometry.from_spec``
        for an engine spec).
    drop_incomplete : bool
        Leave out cycles with fewer samples than the median cycle (default True).
    **kw
        Passed to :func:`analyze_cycle`: ``gamma`` (heat-release γ, > 1), ``polytropic_n``
        (Rassweiler–Withrow index, > 1), ``tdc_offset_deg`` [deg], ``peg`` and ``map_pa``
        [Pa], ``spark_deg`` [deg, negative before TDC], ``peg_polytropic_n``,
        ``motored_pressure_ratio``.

    Returns
    -------
    per_cycle : list of dict
        :func:`analyze_cycle` results (IMEP [kPa], burn angles [deg], peak pressure [bar],
        ...) with a ``cycle`` key.
    summary : dict
        The keys above: means in the per-cycle units, ``cov_imep_pct`` [%], ``lnv_imep`` [-].

    Checked in tests/analysis/test_pressure.py against analytic cases (docs/physics.md §11):
    the IMEP of an ideal cycle, the MFB of a Wiebe burn recovered, COV and LNV of known
    cycles, pegging and TDC offsets recovered.

    Examples
    --------
    A motored polytropic trace p V^1.3 = const: no work, peak pressure p₀ r_c^1.3.

    >>> import numpy as np
    >>> import enginecal as ec
    >>> from enginecal.analysis.pressure import CylinderGeometry
    >>> geo = CylinderGeometry(bore_m=0.0875, stroke_m=0.101, conrod_m=0.1575,
    ...                        compression_ratio=9.4)
    >>> th = np.arange(-360.0, 360.0, 1.0)
    >>> p = 1e5 * (geo.volume_m3(th).max() / geo.volume_m3(th)) ** 1.3
    >>> per_cycle, s = ec.analyze_cycles(np.repeat([1, 2], th.size), np.tile(th, 2),
    ...                                  np.tile(p, 2), geo)
    >>> s["cycles"], s["motored_cycles"], abs(s["imep_net_mean_kpa"]) < 1e-6
    (2, 2, True)
    >>> round(s["peak_pressure_mean_bar"], 1), round(9.4 ** 1.3, 1)
    (18.4, 18.4)
    """
    cyc = np.asarray(cycle).ravel()
    th = np.asarray(crank_deg, dtype=float).ravel()
    p = np.asarray(pressure_pa, dtype=float).ravel()
    if not (cyc.size == th.size == p.size):
        raise bad("cycle", f"{cyc.size}/{th.size}/{p.size} rows", "equal-length columns")
    if cyc.size == 0:
        raise bad("cycle", "no rows", "at least one cycle")
    # one stable sort splits the rows into cycles (masks per cycle would be quadratic)
    order = np.argsort(cyc, kind="stable")
    ids, first, counts = np.unique(cyc, return_index=True, return_counts=True)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    typical = float(np.median(counts))
    per_cycle, dropped = [], []
    for g in np.argsort(first):  # cycles in order of first appearance
        cid = ids[g]
        if drop_incomplete and counts[g] < typical:
            dropped.append(cid.item() if hasattr(cid, "item") else cid)
            continue
        rows = order[starts[g]: starts[g] + counts[g]]
        r = analyze_cycle(th[rows], p[rows], geometry, **kw)
        r["cycle"] = cid.item() if hasattr(cid, "item") else cid
        per_cycle.append(r)

    def col(key):
        return np.array([r[key] for r in per_cycle], dtype=float)

    net, gross = col("imep_net_kpa"), col("imep_gross_kpa")
    basis = "net" if np.all(np.isfinite(net)) else "gross"
    imep = net if basis == "net" else gross
    mean_imep = _mean(imep)
    s = {
        "cycles": len(per_cycle),
        "imep_net_mean_kpa": _mean(net) if basis == "net" else float("nan"),
        "imep_gross_mean_kpa": _mean(gross),
        "imep_mean_kpa": mean_imep,
        "cov_imep_basis": basis,
        "cov_imep_pct": _std(imep) / mean_imep * 100.0 if mean_imep else float("nan"),
        "lnv_imep": float(np.nanmin(imep) / mean_imep) if mean_imep else float("nan"),
        "pmep_mean_kpa": _mean(col("pmep_kpa")),
    }
    for lv in (10, 50, 90):
        x = col(f"mfb{lv}_deg")
        s[f"mfb{lv}_mean_deg"], s[f"mfb{lv}_std_deg"] = _mean(x), _std(x)
    x = col("burn_10_90_deg")
    s["burn_10_90_mean_deg"], s["burn_10_90_std_deg"] = _mean(x), _std(x)
    x = col("peak_pressure_bar")
    s["peak_pressure_mean_bar"], s["peak_pressure_std_bar"] = _mean(x), _std(x)
    s["peak_pressure_std_deg"] = _std(col("peak_pressure_deg"))
    s["motored_cycles"] = sum(1 for r in per_cycle if r["combustion"] == "motored")
    s["incomplete_cycles"] = len(dropped)
    s["dropped_cycles"] = dropped
    return per_cycle, s

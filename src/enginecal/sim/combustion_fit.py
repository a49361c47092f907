"""Calibration of the combustion constants C_M, C_β (and the plug offset) to measured MFB.

The dissertation's procedure (§2.4–2.5, Fig. 2-6): with the CMV unblocked C_M = 1 and C_β is
swept upward from unity until the simulated mass-fraction-burned curve matches the measured one;
with the CMV blocked C_β is kept and C_M is swept upward from unity (Fig. 2-16 compares the
result at 2000 rpm, BMEP 2 bar, for both CMV positions).

* :class:`CombustionFitProblem` – one measured operating point: the known IVC state, speed,
  spark, CMV position and the measured MFB curve, or a cylinder-pressure trace converted to MFB
  by the apparent heat release (:func:`enginecal.analysis.pressure.analyze_cycle`, ``mfb_hr``).
* :func:`fit_combustion` – bounded least squares (scipy ``least_squares``, trf, finite
  differences) of simulated − measured MFB at the measured angles within MFB 2–98 %.
* :func:`sequential_calibration` – the grid sweeps of Fig. 2-6; :func:`plot_calibration` draws
  the Fig. 2-16 comparison.

Comparison basis: for an MFB-curve input the simulated burned mass fraction m_b/m is compared
directly; for a pressure-trace input the simulated pressure goes through the same heat-release
analysis as the measurement, so heat loss and the constant-γ assumption of the analysis bias
both sides alike and do not bias the fitted constants.

Changing C_β changes the IVC turbulence (the induction K–k cascade), so the IVC state is rebuilt
with :meth:`IVCState.from_induction` at every C_β. The plug offset (along y, mm, relative to the
spec's plug) needs new flame tables (~1 s); cylinders are cached on a 0.1 mm grid and the MFB
curve is interpolated linearly between the two neighbouring grid offsets, which keeps the
objective continuous for the finite-difference Jacobian.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from enginecal.analysis.io import numeric_column
from enginecal.analysis.pressure import CylinderGeometry, analyze_cycle
from enginecal.engines.spec import EngineSpec
from enginecal.errors import bad
from enginecal.io import atomic_write, read_table
from enginecal.sim.cylinder import ClosedCylinder, IVCState, crossing_angle

FIT_PARAMETERS = ("c_m", "c_beta")
PLUG_PARAMETER = "plug_y_mm"
DEFAULT_BOUNDS = {"c_m": (0.5, 5.0), "c_beta": (0.5, 10.0), PLUG_PARAMETER: (-5.0, 5.0)}
DEFAULT_DIFF_STEP = {"c_m": 1e-3, "c_beta": 1e-3, PLUG_PARAMETER: 5e-2}
MFB_FIT_RANGE = (0.02, 0.98)
MFB_TOLERANCE = 0.05  # measured MFB may stray this far outside 0..1 (noise)
PLUG_GRID_MM = 0.1
C_M_GRID = (1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0)
C_BETA_GRID = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0)
_CACHE_SIZE = 48


# --------------------------------------------------------------------------- problem
@dataclass(eq=False)
class CombustionFitProblem:
    """A measured operating point to calibrate against.

    Give either ``mfb`` (measured burned mass fraction 0..1 at ``theta_deg``) or ``p_pa``
    (cylinder pressure [Pa] at ``theta_deg``, uniform grid ≤ 1 deg, converted by heat release).
    ``theta_deg`` is crank angle [deg ATDC firing]. ``c_m`` / ``c_beta`` are the values used for
    the constants that are not fitted (None = the spec's for this CMV position).
    """

    spec: EngineSpec
    rpm: float
    spark_btdc: float
    cmv: str
    p_ivc_pa: float
    t_ivc_k: float
    residual_fraction: float
    theta_deg: np.ndarray
    mfb: np.ndarray | None = None
    p_pa: np.ndarray | None = None
    phi: float = 1.0
    icl_atdc: float | None = None
    ecl_btdc: float | None = None
    c_m: float | None = None
    c_beta: float | None = None
    label: str = ""
    _measured: tuple[np.ndarray, np.ndarray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.cmv not in ("unblocked", "blocked"):
            raise bad("cmv", repr(self.cmv), "'unblocked' or 'blocked'")
        for name in ("rpm", "p_ivc_pa", "t_ivc_k"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise bad(name, v, "a finite number > 0")
        if not (isinstance(self.spark_btdc, int | float) and math.isfinite(self.spark_btdc)):
            raise bad("spark_btdc", self.spark_btdc, "a finite spark advance [deg BTDC]")
        if (self.mfb is None) == (self.p_pa is None):
            raise bad("mfb", "both or neither of mfb/p_pa", "exactly one of mfb or p_pa")
        theta = np.asarray(self.theta_deg, dtype=float).ravel()
        if not np.all(np.isfinite(theta)):
            raise bad("theta_deg", "non-finite value", "finite crank angles [deg ATDC]")
        self.theta_deg = theta
        if self.mfb is not None:
            x = np.asarray(self.mfb, dtype=float).ravel()
            if x.size != theta.size:
                raise bad("mfb", f"{x.size} samples", f"same length as theta_deg ({theta.size})")
            if theta.size < 5:
                raise bad("theta_deg", f"{theta.size} samples", "at least 5 samples")
            if not np.all(np.diff(theta) > 0):
                raise bad("theta_deg", "not increasing", "strictly increasing crank angles")
            if not np.all(np.isfinite(x)):
                raise bad("mfb", "non-finite value", "finite mass fractions")
            lo, hi = float(x.min()), float(x.max())
            if lo < -MFB_TOLERANCE or hi > 1.0 + MFB_TOLERANCE:
                raise bad("mfb", f"range {lo:g}..{hi:g}",
                           f"values within 0..1 (±{MFB_TOLERANCE:g} noise), not percent")
            self.mfb = x
            self._measured = (theta, x)
        else:
            p = np.asarray(self.p_pa, dtype=float).ravel()
            if p.size != theta.size:
                raise bad("p_pa", f"{p.size} samples", f"same length as theta_deg ({theta.size})")
            self.p_pa = p
            tw, xw = _heat_release_mfb(theta, p, self.spec, self.spark_btdc)
            if tw.size < 5:
                raise bad("p_pa", "no combustion window",
                           "a trace covering spark to 100 deg ATDC with a heat release")
            self._measured = (tw, xw)
        ok = (self._measured[1] >= MFB_FIT_RANGE[0]) & (self._measured[1] <= MFB_FIT_RANGE[1])
        if np.count_nonzero(ok) < 3:
            raise bad("mfb", f"{np.count_nonzero(ok)} samples within 2..98 %",
                       "at least 3 samples between MFB 0.02 and 0.98")

    @property
    def source(self) -> str:
        """'mfb' (measured MFB curve) or 'pressure' (heat-release MFB of a pressure trace)."""
        return "mfb" if self.mfb is not None else "pressure"

    @property
    def measured(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured (θ [deg], MFB [-]) in the comparison basis."""
        return self._measured

    def ivc(self, c_beta: float | None) -> IVCState:
        """IVC state of this operating point with the induction cascade at ``c_beta``."""
        return IVCState.from_induction(
            self.spec, self.rpm, self.p_ivc_pa, self.t_ivc_k, self.residual_fraction,
            phi=self.phi, icl_atdc=self.icl_atdc, c_beta=c_beta,
        )


def _heat_release_mfb(theta, p, spec, spark_btdc) -> tuple[np.ndarray, np.ndarray]:
    r = analyze_cycle(theta, p, CylinderGeometry.from_spec(spec), spark_deg=-float(spark_btdc),
                      motored_pressure_ratio=None)
    tw, xw = np.asarray(r["window_theta_deg"]), np.asarray(r["mfb_hr"])
    good = np.isfinite(xw)
    return tw[good], xw[good]


# --------------------------------------------------------------------------- cylinders
_CYLINDERS: OrderedDict[tuple[str, float], ClosedCylinder] = OrderedDict()


def _cylinder(spec: EngineSpec, offset_mm: float) -> ClosedCylinder:
    """Cached cylinder with the plug moved by ``offset_mm`` (on the 0.1 mm grid) along y."""
    off = round(round(offset_mm / PLUG_GRID_MM) * PLUG_GRID_MM, 6)
    key = (spec.model_dump_json(), off)
    cyl = _CYLINDERS.get(key)
    if cyl is None:
        s = spec if off == 0.0 else spec.updated(
            {"chamber.spark_plug_y_mm": spec.chamber.spark_plug_y_mm + off}
        )
        cyl = ClosedCylinder(s)
        _CYLINDERS[key] = cyl
        while len(_CYLINDERS) > _CACHE_SIZE:
            _CYLINDERS.popitem(last=False)
    else:
        _CYLINDERS.move_to_end(key)
    return cyl


class _Model:
    """Simulated MFB of one problem as a function of (C_M, C_β, plug offset)."""

    def __init__(self, problem: CombustionFitProblem) -> None:
        self.problem = problem
        self.runs = 0
        self._ivc: dict[float, IVCState] = {}
        c = problem.spec.combustion
        self.c_m0 = problem.c_m if problem.c_m is not None else (
            c.c_m_blocked if problem.cmv == "blocked" else c.c_m_unblocked
        )
        self.c_beta0 = problem.c_beta if problem.c_beta is not None else c.c_beta

    def _run(self, cyl: ClosedCylinder, c_m: float, c_beta: float):
        key = round(float(c_beta), 12)
        ivc = self._ivc.get(key)
        if ivc is None:
            ivc = self._ivc[key] = self.problem.ivc(c_beta)
        pr = self.problem
        self.runs += 1
        return cyl.run(ivc, pr.rpm, pr.spark_btdc, cmv=pr.cmv, ecl_btdc=pr.ecl_btdc,
                       c_m=c_m, c_beta=c_beta)

    def _curve_at(self, offset_mm: float, c_m: float, c_beta: float):
        res = self._run(_cylinder(self.problem.spec, offset_mm), c_m, c_beta)
        tr = res.traces
        if self.problem.source == "pressure":
            return _heat_release_mfb(tr["theta_deg"], tr["p_pa"], self.problem.spec,
                                     self.problem.spark_btdc)
        return np.asarray(tr["theta_deg"]), np.asarray(tr["mfb"])

    def curve(self, c_m=None, c_beta=None, offset_mm=0.0):
        """Simulated (θ, MFB) in the problem's comparison basis; returns (θ, MFB, MFB at θ_meas)."""
        c_m = self.c_m0 if c_m is None else float(c_m)
        c_beta = self.c_beta0 if c_beta is None else float(c_beta)
        theta_meas = self.problem.measured[0]
        lo = math.floor(offset_mm / PLUG_GRID_MM + 1e-9) * PLUG_GRID_MM
        w = (offset_mm - lo) / PLUG_GRID_MM
        th, x = self._curve_at(lo, c_m, c_beta)
        at = np.interp(theta_meas, th, x)
        if w > 1e-9:
            th2, x2 = self._curve_at(lo + PLUG_GRID_MM, c_m, c_beta)
            x = (1.0 - w) * x + w * np.interp(th, th2, x2)
            at = (1.0 - w) * at + w * np.interp(theta_meas, th2, x2)
        return th, x, at


# --------------------------------------------------------------------------- fit
@dataclass
class PointFit:
    """Fit quality at one measured operating point (simulated − measured)."""

    label: str
    cmv: str
    c_m: float
    c_beta: float
    rms_mfb: float
    mfb10_error_deg: float
    mfb50_error_deg: float
    mfb90_error_deg: float
    theta_deg: np.ndarray
    mfb: np.ndarray
    theta_meas_deg: np.ndarray
    mfb_meas: np.ndarray


@dataclass
class FitResult:
    """Result of :func:`fit_combustion`.

    ``values``: fitted C_M, C_β (the fixed one at its problem value) and, with a plug fit,
    ``plug_y_mm`` [mm, relative to the spec's plug]; ``rms_mfb``: RMS of simulated − measured
    MFB at the measured angles within MFB 2–98 % over all points; ``n_evaluations``: cycle
    simulations run (finite-difference ones included); ``points``: per measured point the MFB
    angle errors and the simulated / measured curves. The properties ``mfb{10,50,90}_error_deg``
    [deg] give the largest-magnitude error over the points (the error itself for one point),
    ``theta_deg`` / ``mfb`` the first point's simulated curve.
    """

    values: dict[str, float]
    fitted: tuple[str, ...]
    rms_mfb: float
    n_evaluations: int
    points: list[PointFit]
    success: bool = True
    message: str = ""

    def _worst(self, name: str) -> float:
        errs = [getattr(p, name) for p in self.points]
        return max(errs, key=lambda e: abs(e) if math.isfinite(e) else math.inf)

    @property
    def mfb10_error_deg(self) -> float:
        return self._worst("mfb10_error_deg")

    @property
    def mfb50_error_deg(self) -> float:
        return self._worst("mfb50_error_deg")

    @property
    def mfb90_error_deg(self) -> float:
        return self._worst("mfb90_error_deg")

    @property
    def theta_deg(self) -> np.ndarray:
        return self.points[0].theta_deg

    @property
    def mfb(self) -> np.ndarray:
        return self.points[0].mfb


def _crossings(theta, x) -> dict[int, float]:
    xm = np.maximum.accumulate(np.nan_to_num(x, nan=0.0))
    return {lv: crossing_angle(theta, xm, lv / 100.0) for lv in (10, 50, 90)}


def _evaluate(model: _Model, c_m, c_beta, offset_mm=0.0):
    th, x, at = model.curve(c_m, c_beta, offset_mm)
    _, xm = model.problem.measured
    sel = (xm >= MFB_FIT_RANGE[0]) & (xm <= MFB_FIT_RANGE[1])
    return th, x, at[sel] - xm[sel]


def _point(model: _Model, c_m, c_beta, offset_mm=0.0) -> tuple[PointFit, np.ndarray]:
    th, x, r = _evaluate(model, c_m, c_beta, offset_mm)
    tm, xm = model.problem.measured
    cs, cm = _crossings(th, x), _crossings(tm, xm)
    pt = PointFit(
        label=model.problem.label, cmv=model.problem.cmv,
        c_m=model.c_m0 if c_m is None else float(c_m),
        c_beta=model.c_beta0 if c_beta is None else float(c_beta),
        rms_mfb=float(np.sqrt(np.mean(r**2))),
        mfb10_error_deg=cs[10] - cm[10], mfb50_error_deg=cs[50] - cm[50],
        mfb90_error_deg=cs[90] - cm[90], theta_deg=th, mfb=x, theta_meas_deg=tm, mfb_meas=xm,
    )
    return pt, r


def _as_problems(problem) -> list[CombustionFitProblem]:
    probs = [problem] if isinstance(problem, CombustionFitProblem) else list(problem)
    if not probs:
        raise bad("problem", "[]", "a CombustionFitProblem or a non-empty list of them")
    for p in probs:
        if not isinstance(p, CombustionFitProblem):
            raise bad("problem", type(p).__name__, "a CombustionFitProblem or a list of them")
    return probs


def fit_combustion(
    problem: CombustionFitProblem | Sequence[CombustionFitProblem],
    fit: Sequence[str] = FIT_PARAMETERS,
    x0: Sequence[float] | Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    plug_offset: bool = False,
) -> FitResult:
    """Least-squares fit of C_M and/or C_β (and the plug's y offset) to measured MFB.

    ``problem``: one measured point or several (same engine) fitted jointly with a shared C_β
    and plug offset. A fitted C_M applies to the blocked-CMV points (to all points when none is
    blocked); unblocked points keep their fixed C_M (problem.c_m, else the spec's, = 1).

    Identifiability: after spark the model sees C_β only through the turbulence at spark u'₀,
    and C_M only as the factor on it (u' = C_M u'₀ (ρ_u/ρ_u0)^(1/3), eq. 2-12), so one MFB curve
    fixes only the product C_M·u'₀(C_β). Fitting both therefore needs an unblocked point (C_M
    fixed: pins C_β) and a blocked point (then pins C_M) — the dissertation's Fig. 2-6 logic.

    ``fit``: names from ``("c_m", "c_beta")``; ``plug_offset=True`` adds ``plug_y_mm``.
    ``x0``: start values in that order (or a mapping by name; default 1.0 for C_M, C_β and 0 mm).
    ``bounds``: per-name (lo, hi), defaults :data:`DEFAULT_BOUNDS`.
    """
    probs = _as_problems(problem)
    names = [fit] if isinstance(fit, str) else list(fit)
    if not names and not plug_offset:
        raise bad("fit", "()", "one or more of c_m, c_beta (or plug_offset=True)")
    for n in names:
        if n not in FIT_PARAMETERS:
            raise bad("fit", repr(n), "one or more of c_m, c_beta")
    if len(set(names)) != len(names):
        raise bad("fit", tuple(names), "each parameter at most once")
    any_blocked = any(p.cmv == "blocked" for p in probs)
    if "c_m" in names and "c_beta" in names and not (
        any_blocked and any(p.cmv == "unblocked" for p in probs)
    ):
        cmvs = "/".join(sorted({p.cmv for p in probs}))
        raise bad("fit", f"c_m and c_beta on {cmvs} points only",
                   "an unblocked and a blocked CMV point (one curve fixes only C_M·u'0(C_β))")
    if plug_offset:
        names.append(PLUG_PARAMETER)
    defaults = {"c_m": 1.0, "c_beta": 1.0, PLUG_PARAMETER: 0.0}
    if x0 is None:
        start = [defaults[n] for n in names]
    elif isinstance(x0, Mapping):
        for k in x0:
            if k not in names:
                raise bad("x0", repr(k), f"a fitted parameter: {', '.join(names)}")
        start = [float(x0.get(n, defaults[n])) for n in names]
    else:
        start = [float(v) for v in x0]
        if len(start) != len(names):
            raise bad("x0", f"{len(start)} values", f"{len(names)} ({', '.join(names)})")
    bnd = dict(DEFAULT_BOUNDS)
    for k, v in (bounds or {}).items():
        if k not in names:
            raise bad("bounds", repr(k), f"a fitted parameter: {', '.join(names)}")
        lo, hi = (float(b) for b in v)
        if not lo < hi:
            raise bad("bounds", f"{k} ({lo:g}, {hi:g})", "lo < hi")
        bnd[k] = (lo, hi)
    lo = np.array([bnd[n][0] for n in names])
    hi = np.array([bnd[n][1] for n in names])
    x_start = np.array(start)
    for n, v, a, b in zip(names, x_start, lo, hi, strict=True):
        if not (math.isfinite(v) and a <= v <= b):
            raise bad("x0", f"{n}={v:g}", f"within the bounds {a:g}..{b:g}")

    models = [_Model(p) for p in probs]

    def args(x, m: _Model):
        v = dict(zip(names, x, strict=True))
        c_m = v.get("c_m") if (m.problem.cmv == "blocked" or not any_blocked) else None
        return c_m, v.get("c_beta"), v.get(PLUG_PARAMETER, 0.0)

    def resid(x):
        return np.concatenate([_evaluate(m, *args(x, m))[2] for m in models])

    sol = least_squares(
        resid, x_start, bounds=(lo, hi), method="trf", x_scale="jac",
        diff_step=np.array([DEFAULT_DIFF_STEP[n] for n in names]),
        xtol=1e-6, ftol=1e-8, gtol=1e-8, max_nfev=200,
    )
    pts, res = zip(*(_point(m, *args(sol.x, m)) for m in models), strict=True)
    values = {"c_m": models[-1].c_m0 if not any_blocked else next(
        m.c_m0 for m in models if m.problem.cmv == "blocked"), "c_beta": models[0].c_beta0}
    values.update({n: float(v) for n, v in zip(names, sol.x, strict=True)})
    return FitResult(
        values=values, fitted=tuple(names),
        rms_mfb=float(np.sqrt(np.mean(np.concatenate(res) ** 2))),
        n_evaluations=sum(m.runs for m in models), points=list(pts),
        success=bool(sol.success), message=str(sol.message),
    )


# --------------------------------------------------------------------------- Fig. 2-6
def _sweep(model: _Model, name: str, grid, fixed: dict[str, float], spark_btdc: float):
    rows = []
    for v in grid:
        values = dict(fixed, **{name: float(v)})
        th, x, r = _evaluate(model, values["c_m"], values["c_beta"])
        c = _crossings(th, x)
        rows.append({
            name: float(v),
            "rms_mfb": float(np.sqrt(np.mean(r**2))),
            "burn_0_10_deg": c[10] + spark_btdc,
            "burn_10_90_deg": c[90] - c[10],
        })
    return rows


def _check_grid(name, grid) -> tuple[float, ...]:
    g = tuple(float(v) for v in grid)
    if not g or not all(math.isfinite(v) and v > 0 for v in g):
        raise bad(name, grid, "a non-empty sequence of finite values > 0")
    return g


def sequential_calibration(
    problem_unblocked: CombustionFitProblem,
    problem_blocked: CombustionFitProblem,
    c_m_grid: Sequence[float] = C_M_GRID,
    c_beta_grid: Sequence[float] = C_BETA_GRID,
) -> dict:
    """The sequential procedure of Fig. 2-6.

    1. C_M = 1, sweep C_β over ``c_beta_grid`` against the unblocked-CMV measurement; keep the
       C_β with the smallest RMS MFB error.
    2. With that C_β, sweep C_M over ``c_m_grid`` against the blocked-CMV measurement.

    Returns a dict: ``c_beta``, ``c_m`` (chosen), ``c_beta_table`` / ``c_m_table`` (rows:
    parameter value, ``rms_mfb``, ``burn_0_10_deg``, ``burn_10_90_deg`` of the simulation),
    ``measured`` (burn durations of both measurements) and ``curves`` (per CMV position:
    measured and simulated θ/MFB at the chosen values) for :func:`plot_calibration`.
    """
    for name, p, cmv in (("problem_unblocked", problem_unblocked, "unblocked"),
                         ("problem_blocked", problem_blocked, "blocked")):
        if not isinstance(p, CombustionFitProblem):
            raise bad(name, type(p).__name__, "a CombustionFitProblem")
        if p.cmv != cmv:
            raise bad(f"{name}.cmv", repr(p.cmv), f"'{cmv}'")
    cm_grid = _check_grid("c_m_grid", c_m_grid)
    cb_grid = _check_grid("c_beta_grid", c_beta_grid)

    mu, mb = _Model(problem_unblocked), _Model(problem_blocked)
    cb_rows = _sweep(mu, "c_beta", cb_grid, {"c_m": 1.0}, problem_unblocked.spark_btdc)
    c_beta = min(cb_rows, key=lambda r: r["rms_mfb"])["c_beta"]
    cm_rows = _sweep(mb, "c_m", cm_grid, {"c_beta": c_beta}, problem_blocked.spark_btdc)
    c_m = min(cm_rows, key=lambda r: r["rms_mfb"])["c_m"]

    curves, measured = {}, {}
    for key, model, cm_k in (("unblocked", mu, 1.0), ("blocked", mb, c_m)):
        fr, _ = _point(model, cm_k, c_beta)
        curves[key] = {
            "theta_meas_deg": fr.theta_meas_deg, "mfb_meas": fr.mfb_meas,
            "theta_sim_deg": fr.theta_deg, "mfb_sim": fr.mfb, "rms_mfb": fr.rms_mfb,
            "label": model.problem.label, "rpm": model.problem.rpm,
        }
        c = _crossings(fr.theta_meas_deg, fr.mfb_meas)
        measured[key] = {"burn_0_10_deg": c[10] + model.problem.spark_btdc,
                         "burn_10_90_deg": c[90] - c[10]}
    return {
        "c_beta": c_beta, "c_m": c_m, "c_beta_table": cb_rows, "c_m_table": cm_rows,
        "measured": measured, "curves": curves,
    }


def plot_calibration(result: Mapping, path) -> None:
    """Measured vs simulated MFB for both CMV positions (like Fig. 2-16), written to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if "curves" not in result:
        raise bad("result", "no 'curves'", "the dict returned by sequential_calibration")
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    colours = {"unblocked": "tab:blue", "blocked": "tab:red"}
    for key in ("unblocked", "blocked"):
        c = result["curves"].get(key)
        if c is None:
            continue
        tm, xm = np.asarray(c["theta_meas_deg"]), np.asarray(c["mfb_meas"])
        win = (tm >= -40.0) & (tm <= 60.0)
        tm, xm = (tm[win], xm[win]) if np.any(win) else (tm, xm)
        step = max(1, tm.size // 60)
        ax.plot(tm[::step], xm[::step], "o", ms=3.5, mfc="none", color=colours[key],
                label=f"measured, CMV {key}")
        ax.plot(c["theta_sim_deg"], c["mfb_sim"], "-", color=colours[key],
                label=f"simulated, CMV {key} (rms {c['rms_mfb']:.3f})")
    ax.set_xlim(-40.0, 60.0)
    ax.set_ylim(-0.02, 1.05)
    ax.set_xlabel("crank angle [deg ATDC]")
    ax.set_ylabel("mass fraction burned [-]")
    ax.set_title(f"C_β = {result['c_beta']:g}, C_M = {result['c_m']:g} (blocked CMV)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110), field="figure")
    finally:
        plt.close(fig)


def read_mfb_file(path, field: str = "mfb") -> dict[str, np.ndarray]:
    """Read a measured MFB curve or one cycle of pressure from CSV or Parquet.

    Columns: ``crank_deg`` [deg ATDC firing] and either ``mfb`` (0..1) or ``pressure_kpa`` /
    ``pressure_bar`` / ``pressure_pa`` (one cycle; a ``cycle`` column, if present, must hold
    one cycle number). Read through :func:`enginecal.io.read_table`.

    Returns
    -------
    dict
        ``{"theta_deg": ..., "mfb": ...}`` or ``{"theta_deg": ..., "p_pa": ...}``.

    Raises
    ------
    EnginecalError
        One line ``<field>: <value>: <allowed>`` for a missing, empty, unreadable or truncated
        file, a missing column, text or non-finite numbers.
    """
    cols = read_table(path, field, allowed=("csv", "parquet"))
    allowed = "columns crank_deg and mfb (or pressure_kpa / pressure_bar / pressure_pa)"
    if "crank_deg" not in cols:
        raise bad("crank_deg", "missing column", allowed)
    theta = numeric_column(cols["crank_deg"], "crank_deg")
    if theta.size == 0:
        raise bad(field, str(path), "no data rows: a header and at least 5 rows are needed")
    if "cycle" in cols:
        ids = np.unique(numeric_column(cols["cycle"], "cycle"))
        if ids.size > 1:
            raise bad("cycle", f"{ids.size} cycles", "one cycle per file (filter the file)")
    for name, scale, key in (("mfb", 1.0, "mfb"), ("pressure_kpa", 1e3, "p_pa"),
                             ("pressure_bar", 1e5, "p_pa"), ("pressure_pa", 1.0, "p_pa")):
        if name in cols:
            values = numeric_column(cols[name], name)
            bad_rows = ~np.isfinite(values)
            if np.any(bad_rows):
                raise bad(name, f"{values[np.argmax(bad_rows)]:g} in row "
                          f"{int(np.argmax(bad_rows)) + 1}", "finite numbers only")
            if not np.all(np.isfinite(theta)):
                raise bad("crank_deg", f"{theta[np.argmax(~np.isfinite(theta))]:g}",
                          "finite crank angles only")
            return {"theta_deg": theta, key: values * scale}
    raise bad(field, "missing column", allowed)

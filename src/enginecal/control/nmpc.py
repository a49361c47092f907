"""The NMPC of the dissertation's §7.4–7.5 on the COM, and our real-time solver for it.

The optimal-control problem (OCP)
---------------------------------
One problem per engine cycle (sampling time δ = 120/N s, 7-16/7-17). The decision variables are
the four continuous commands ``v_m = [throttle_deg_cmd, icl_atdc_cmd, ecl_btdc_cmd,
spark_btdc]`` at the ``Tc`` control moves m = 0 … Tc−1 (control horizon, default 2); over the
prediction horizon ``Tp`` (default 3) the input of cycle k is ``u_k = v_min(k, Tc−1)`` (held
after Tc, 7-15c). The CMV command, the load torque and the dynamometer speed are given
parameters over the horizon. From the measured state x̂_0 the COM predicts
x̂_{k+1}, ŷ_k = COM(x̂_k, u_k) (7-15a; :mod:`enginecal.control.com`, the cycle map with the
same parameter vector as the plant), and the cost (7-14 with the stage cost 7-21 in the
set-point-normalised coordinates of 7-20) is

    J(v) = Σ_{k<Tp} [ q_T ((T_k − T^S_k)/s_T,k)² + q_x ((x_res,k − x^S_res,k)/s_x,k)²
                     + Σ_j r_j ((u_k,j − u^S_k,j)/σ_j)² ]
           + Σ_{m<Tc} Σ_j s_j ((v_m,j − v_{m−1,j})/σ_j)²,            v_{−1} = u_prev,

with T^S the torque demand, x^S_res the residual-fraction reference (its map value), u^S the
feed-forward reference inputs, u_prev the input applied in the previous cycle, the torque
and residual normalised by their set-points (7-20: s_T = max(|T^S|, ``torque_scale_min_nm``),
s_x = max(x^S_res, ``residual_scale_min``)) and the inputs by their spans σ (``input_scale``).
Constraints (7-15b): lo ≤ v_m ≤ hi (``lower``/``upper``) and |v_m − v_{m−1}| ≤ Δ with
Δ = ``rate_limit_per_s`` · δ(N_0) (rate per cycle at the current speed; v_{−1} = u_prev,
which is first clipped into [lo, hi]). State bounds (7-15d) are not imposed: the COM's own
actuator and manifold limits keep the states physical. The weights (q_T, q_x, r, s) come from
``NmpcConfig.accel`` or ``NmpcConfig.decel`` by the sign of the torque-demand change (§7.5.1).

Our solver
----------
Gauss–Newton SQP in the scaled variables v/σ, compiled with numba (``cache=True``):

* the residual vector r(v) (J = ‖r‖²) has 2·Tp nonlinear rows (torque, residual) and linear
  rows for the input deviations and moves; the Hessian model is 2 (JᵣᵀJᵣ + S) (S a
  structured SR1 secant model of the residual curvature), the gradient 2 Jᵣᵀr exact; the
  linear rows of Jᵣ and their part of JᵣᵀJᵣ are formed once per run, only the 2·Tp
  nonlinear rows per iteration;
* the Jacobian of the predicted torque and residual with respect to v is exact to rounding:
  vector forward-mode differentiation through the COM's one cycle-map definition
  (:func:`enginecal.control.com._cycle_map`), instantiated a third time from the same code
  objects on dual numbers — a numba value type defined here holding a value and
  :data:`DUAL_LANES` (8) tangents in one SIMD vector, every operation computing the value as
  the real form does (so the values of a forward-mode rollout are the real rollout's, bit for
  bit) and all tangents at once (exp, log, sqrt, tanh: one real transcendental each;
  ``fmin``/``fmax``/``fabs`` and the comparisons by the value, the branch taken at the real
  point); one pass over the horizon seeded with all 4·Tc decision variables (⌈4·Tc/8⌉
  passes) gives values and Jacobian for about 1.4× the cost of a real rollout (Tc 2, Tp 3:
  ~9 µs against 71 µs for the complex-step form it replaced); checked against CasADi's
  algorithmic Jacobian to 1e-9 in tests/control/test_nmpc.py;
* each step solves the dense strictly convex QP (4·Tc variables, bounds and rate
  constraints) with a dual active-set method (Goldfarb–Idnani: start at the unconstrained
  minimum, add the most violated constraint, drop a constraint whose multiplier would turn
  negative; the SQP hands it the Cholesky factor it already has and a reused workspace); the
  step is accepted by an Armijo backtracking on J (all constraints are linear, so every
  iterate is feasible), each trial point evaluated by the forward-mode rollout, so an
  accepted step comes with the Jacobian of the next iteration;
* warm start from the shifted last solution (projected onto the constraints of the new
  problem), an iteration cap and a wall-clock budget (a monotonic clock read from inside the
  compiled code); the status says converged / max-iter / failed / over-budget, and the caller
  sends the feed-forward command when it is not usable;
* one solve is one compiled call (:func:`_solve_problem`: the problem's arrays, the start
  candidates, the SQP and the saddle's second run, workspaces allocated once); the Python
  side of :meth:`NmpcSolver.solve` only passes the problem's arrays and wraps the result
  (about 6 µs).

Only torque and residual fraction enter the cost: the solver's parameter vector points the
bsfc and NOx networks of the COM at a one-neuron dummy block (:func:`nmpc_parameters`), which
leaves torque and residual fraction bit-identical and saves two of the five network passes
per cycle. The same vector is used by the CasADi/IPOPT reference
(:mod:`enginecal.control.nmpc_reference`), checked against it on sampled problems.
Design notes and measured figures: docs/nmpc.md.
"""

from __future__ import annotations

import math
import operator
import types
from dataclasses import dataclass

import numpy as np
from llvmlite import ir
from numba import njit
from numba import types as nbtypes
from numba.core import cgutils
from numba.core.typeconv import Conversion
from numba.core.typing.templates import AbstractTemplate, infer_global, signature
from numba.extending import (
    intrinsic,
    lower_builtin,
    lower_cast,
    make_attribute_wrapper,
    models,
    overload,
    register_model,
)
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from enginecal.control import com as _com
from enginecal.errors import bad

__all__ = [
    "DECISIONS",
    "STATUS_NAMES",
    "NmpcConfig",
    "NmpcProblem",
    "NmpcResult",
    "NmpcSolver",
    "NmpcWeights",
    "nmpc_parameters",
    "qp_dual_active_set",
]

DECISIONS = ("throttle_deg_cmd", "icl_atdc_cmd", "ecl_btdc_cmd", "spark_btdc")
"""The decision inputs per control move, in this order (the first four COM inputs)."""
N_D = len(DECISIONS)

STATUS_CONVERGED, STATUS_MAX_ITER, STATUS_FAILED, STATUS_OVER_BUDGET = 0, 1, 2, 3
STATUS_NAMES = ("converged", "max-iter", "failed", "over-budget")
"""Solver status by code: converged and max-iter are usable (feasible, cost not above the
start); failed and over-budget send the feed-forward command."""

# columns of the per-stage parameter table ``ref`` (Tp rows)
(R_TQ, R_XRES, R_U0, R_U1, R_U2, R_U3, R_CMV, R_TLOAD, R_NDYNO, R_STQ, R_SXRES) = range(11)
N_REF = 11
# options vector
(O_MAX_ITER, O_BUDGET_NS, O_TOL_REL, O_TOL_ABS, O_STEP_TOL, O_QP_MAX_ITER,
 O_SECANT, O_TOL_REDUCTION) = range(8)
N_OPT = 8
# info vector returned by the compiled solver
(I_STATUS, I_ITER, I_COST, I_COST0, I_NS, I_QP_ITER, I_LS_CUTS) = range(7)
N_INFO = 7


# ============================================================== configuration
_CFG = ConfigDict(extra="forbid", frozen=True)
Quad = tuple[float, float, float, float]


def _first_error(exc: ValidationError, source: str):
    err = exc.errors()[0]
    loc = ".".join(str(x) for x in err["loc"])
    msg = err["msg"].removeprefix("Value error, ")
    value = err.get("input")
    if isinstance(value, dict):
        value = "(table)"
    return bad(f"{source}.{loc}" if loc else source, value, msg)


class NmpcWeights(BaseModel):
    """One weight set of the normalised cost (7-21): each term is (error / scale)², see the
    module docstring. All weights ≥ 0; per actuator ``input`` + ``move`` > 0, which keeps
    the Gauss–Newton Hessian positive definite."""

    model_config = _CFG
    torque: float = Field(1.0, ge=0.0, description="q_T on ((T − T^S)/s_T)² per cycle")
    residual: float = Field(0.1, ge=0.0,
                            description="q_x on ((x_res − x^S_res)/s_x)² per cycle")
    input: Quad = Field((0.01, 0.01, 0.01, 0.01),
                        description="r_j on ((u_j − u^S_j)/σ_j)² per cycle, throttle, ICL, "
                        "ECL, spark")
    move: Quad = Field((0.01, 0.01, 0.01, 0.01),
                       description="s_j on ((v_m,j − v_m−1,j)/σ_j)² per control move")

    @model_validator(mode="after")
    def _positive(self):
        for j, (a, b) in enumerate(zip(self.input, self.move, strict=True)):
            if a < 0.0 or b < 0.0 or a + b <= 0.0 or not math.isfinite(a + b):
                raise ValueError(f"input/move weights of {DECISIONS[j]}: {a:g}/{b:g}: both "
                                 "finite and >= 0, and not both 0")
        return self

    def vector(self) -> np.ndarray:
        """[q_T, q_x, r_0..r_3, s_0..s_3] (the compiled solver's layout)."""
        return np.array([self.torque, self.residual, *self.input, *self.move], dtype=float)


class NmpcConfig(BaseModel):
    """Settings of the NMPC problem and of our solver; invalid values raise one line
    ``nmpc.<field>: value: allowed`` (:class:`enginecal.errors.EnginecalError`).

    Defaults and their reasons:

    * ``control_horizon`` 2, ``prediction_horizon`` 3 cycles: §7.4.3 — two moves are the
      shortest dead-beat-like sequence with model error, three cycles the 5 % settling time
      of a first-order manifold whose time constant is about one cycle (7-18, 7-19);
    * ``lower``/``upper``: throttle 0–80° (dissertation §7.6 and the engine's
      ``[actuators]`` throttle range), ICL 95–135° ATDC and ECL 91–131° BTDC (± 20° about
      the default centrelines: the phaser authority, and the range the COM networks were
      fitted on), spark 0–50° BTDC (§6.8 bounds, the COM's fitted range);
    * ``rate_limit_per_s``: throttle 1000°/s (the ETC slew of ``[actuators]``), cams 150°/s
      (the phaser slew: commanding faster only winds up the lag), spark 300°/s (12° per cycle
      at 3000 rpm: a smooth spark path, no single-cycle jumps across the knock margin);
    * ``input_scale``: the spans of the bounds (σ of 7-20 for inputs; normalising by the
      set-point value, as for torque, would weigh 1° of cam 5× less than 1° of spark);
    * ``torque_scale_min_nm`` 10 N m, ``residual_scale_min`` 0.02: floors of the set-point
      normalisation, so a demand near 0 N m (a tip-out) does not blow the weight up;
    * ``accel``: torque 1, residual 0.1, inputs 0.01, moves 0.01 — torque tracking first (a 5 %
      torque error costs as much as a 13° throttle or 6° cam deviation from the feed-forward; a
      residual weight of 0.2–0.3, which holds the residual nearer its map value on a tip-in and
      so the NOx, left the COM-mismatch plant's 3000 rpm step up unsettled or at 10 cycles for
      the tip-in); ``decel``: residual 0.5 — at falling MAP the residual fraction rises and
      combustion stability is the limit (§7.5.1: separate Q, R for both directions), inputs and
      moves 0.003 (was 0.01): on a step down the map's cams of the lower cell sit 15° of ICL
      away, and at 0.01 a cam excursion toward the low-air end (26° from the feed-forward's ICL)
      cost as much as a 6.5 % torque error, so the solver kept the cams near the feed-forward
      and missed the ±5 % band in cycle 2 of the COM's 1500 rpm 90→50 N m step by 0.25 N m
      (52.75 N m; with 0.003: inside in cycle 2);
    * ``spark_advance_max_deg`` 0°: the spark command may not exceed the feed-forward (map)
      spark by more than this — the maps' spark is at or before MBT, so spark is the fast
      torque-*reduction* actuator (retard); without the bound the solver cut torque by
      over-advancing past MBT (the other side of the torque's maximum in spark), which raised
      the NOx peak of the 1500 rpm torque step fourfold over the feed-forward's (0.153
      against 0.039 g/s; with the bound 0.044 g/s; 2° of margin gave 0.053); None: only
      ``upper``;
    * ``spark_retard_max_deg`` 15°: nor fall below it by more than this — the torque reserve
      of spark retard, as ECUs bound it for combustion stability and exhaust temperature: on
      the engine a 25° retard at 1500 rpm and 50 N m (blocked CMV, 26–35 % residual) gave
      partial burns and a torque 40 % below the COM's prediction (the COM, trained on
      settled runs, does not know them); None: only ``lower``. 15° (was 10°): on a step
      down the torque of the first two cycles is the old MAP's (the manifold empties in
      about three cycles even with the plate at the COM's fitted minimum), so spark is the
      only actuator that cuts it in time; with 10° the COM's 3000 rpm 110→60 N m step
      could not reach the band in cycle 2 with any command (at best 66.7 N m against
      63.0), with 15° 58.1 N m; measured (COM, NMPC, with the decel weights above):
      settle 1500 [2, 4] → [2, 2], 3000 [3, 3] → [3, 2], tip-in [3, 5] (either), and the
      tip-out's NOx peak 0.382 → 0.319 g/s against the feed-forward's 0.394 (10° could not
      leave the over-advanced side of the MBT saddle at the tip-out's high MAP); on the
      engine ("hifi") settle 3000 [3, 4] → [3, 2], tip-out NOx peak 0.392 → 0.327 g/s,
      the residual fraction ≤ 0.30 (1500 rpm) and ≤ 0.20 (3000 rpm), far from the
      partial-burn case — but the undershoot after the 3000 rpm step down grows 13 → 20 %
      of the step (the engine's MAP falls faster than the COM's at the closed plate);
    * ``secant`` on: the structured SR1 model of the residual curvature (Gauss–Newton alone
      crawls where the torque error is large and the spark near MBT);
    * ``max_iter`` 12 (8 until the 15° spark reserve), ``time_budget_s`` 2 ms: the worst
      case stays below 2 ms per cycle (a cycle is 20 ms at 6000 rpm), the issue's bound; with
      the wider spark band two of the benchmark's 200 cold problems stopped at 8 iterations
      20 % and 1.4 % above IPOPT's cost; at 12 every one is within 1 %; ``tol_rel`` 1e-8 on
      the QP's predicted decrease relative to J, ``step_tol`` 1e-6 on the scaled step.
    """

    model_config = _CFG
    control_horizon: int = Field(2, ge=1, le=6, description="Tc: control moves [cycles]")
    prediction_horizon: int = Field(3, ge=1, le=12, description="Tp: predicted cycles")
    lower: Quad = Field((0.0, 95.0, 91.0, 0.0), description="command lower bounds [deg]")
    upper: Quad = Field((80.0, 135.0, 131.0, 50.0), description="command upper bounds [deg]")
    rate_limit_per_s: Quad = Field((1000.0, 150.0, 150.0, 300.0),
                                   description="command rate bounds [deg/s]")
    input_scale: Quad | None = Field(None, description="σ_j [deg]; None: upper − lower")
    torque_scale_min_nm: float = Field(10.0, gt=0.0, description="floor of s_T [N m]")
    residual_scale_min: float = Field(0.02, gt=0.0, le=1.0, description="floor of s_x [-]")
    accel: NmpcWeights = Field(default_factory=NmpcWeights)
    decel: NmpcWeights = Field(default_factory=lambda: NmpcWeights(
        residual=0.5, input=(0.003,) * 4, move=(0.003,) * 4))
    max_iter: int = Field(12, ge=1, le=100, description="SQP iteration cap per run (a solve "
                          "makes at most two runs: the second from the retarded spark)")
    time_budget_s: float = Field(2e-3, gt=0.0, le=1.0, description="wall-clock budget [s]")
    tol_rel: float = Field(1e-8, gt=0.0, lt=1.0,
                           description="converged when the QP's predicted decrease ≤ "
                           "tol_rel·J + tol_abs")
    tol_reduction: float = Field(1e-7, ge=0.0, lt=1.0,
                                 description="converged when a full step lowers J by ≤ "
                                 "tol_reduction·J + tol_abs (no further Jacobian)")
    tol_abs: float = Field(1e-12, ge=0.0, description="absolute part of the decrease tests")
    step_tol: float = Field(1e-6, gt=0.0, description="converged when max |Δv/σ| ≤ this")
    qp_max_iter: int = Field(100, ge=1, le=10000, description="active-set changes per QP")
    spark_advance_max_deg: float | None = Field(
        0.0, ge=0.0, le=50.0, description="spark command ≤ feed-forward spark + this [deg]")
    spark_retard_max_deg: float | None = Field(
        15.0, ge=0.0, le=50.0, description="spark command ≥ feed-forward spark − this [deg]")
    secant: bool = Field(True, description="add the structured secant (SR1) model of the "
                         "residual curvature to the Gauss–Newton Hessian")

    def __init__(self, **data):
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise _first_error(exc, "nmpc") from None

    @model_validator(mode="after")
    def _consistent(self):
        if self.prediction_horizon < self.control_horizon:
            raise ValueError(f"prediction_horizon: {self.prediction_horizon}: at least "
                             f"control_horizon ({self.control_horizon})")
        for j, name in enumerate(DECISIONS):
            lo, hi, rate = self.lower[j], self.upper[j], self.rate_limit_per_s[j]
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"lower/upper of {name}: {lo:g}/{hi:g}: finite, lower < upper")
            if not (math.isfinite(rate) and rate > 0.0):
                raise ValueError(f"rate_limit_per_s of {name}: {rate:g}: finite and > 0")
            if self.input_scale is not None and not (
                    math.isfinite(self.input_scale[j]) and self.input_scale[j] > 0.0):
                raise ValueError(f"input_scale of {name}: {self.input_scale[j]:g}: > 0")
        return self

    @property
    def n_decisions(self) -> int:
        """4·Tc decision variables."""
        return N_D * self.control_horizon

    def scales(self) -> np.ndarray:
        """σ_j [deg] (``input_scale``, default the spans upper − lower)."""
        if self.input_scale is not None:
            return np.array(self.input_scale, dtype=float)
        return np.array(self.upper, dtype=float) - np.array(self.lower, dtype=float)

    def options(self) -> np.ndarray:
        """The compiled solver's option vector."""
        o = np.zeros(N_OPT)
        o[O_MAX_ITER] = self.max_iter
        o[O_BUDGET_NS] = self.time_budget_s * 1e9
        o[O_TOL_REL] = self.tol_rel
        o[O_TOL_ABS] = self.tol_abs
        o[O_STEP_TOL] = self.step_tol
        o[O_QP_MAX_ITER] = self.qp_max_iter
        o[O_SECANT] = 1.0 if self.secant else 0.0
        o[O_TOL_REDUCTION] = self.tol_reduction
        return o


# ============================================================== one problem instance
def _horizon(name, value, tp, width=None):
    a = np.asarray(value, dtype=float)
    want = (tp,) if width is None else (tp, width)
    if width is not None and a.shape == (width,):
        a = np.broadcast_to(a, want)
    elif a.ndim == 0:
        a = np.broadcast_to(a, want)
    if a.shape != want:
        shape = "a number or" if width is None else f"{width} values or"
        raise bad(name, f"shape {a.shape}", f"{shape} an array of shape {want}")
    if not np.all(np.isfinite(a)):
        raise bad(name, "non-finite", "finite values")
    return np.array(a, dtype=float)


@dataclass(frozen=True)
class NmpcProblem:
    """The data of one OCP (one engine cycle); build it with :meth:`build`.

    Attributes (arrays over the prediction horizon have Tp rows): ``x0`` the measured COM
    state (:data:`enginecal.control.com.STATES`); ``u_prev`` the four commands applied in the
    previous cycle [deg]; ``torque_demand_nm`` T^S [N m]; ``residual_ref`` x^S_res [-];
    ``u_ref`` (Tp, 4) feed-forward reference commands [deg]; ``cmv_cmd`` [0..1];
    ``load_torque_nm`` [N m]; ``dyno_rpm`` [rev/min]; ``accelerating`` picks the weight set.
    """

    x0: np.ndarray
    u_prev: np.ndarray
    torque_demand_nm: np.ndarray
    residual_ref: np.ndarray
    u_ref: np.ndarray
    cmv_cmd: np.ndarray
    load_torque_nm: np.ndarray
    dyno_rpm: np.ndarray
    accelerating: bool = True

    @classmethod
    def build(cls, config: NmpcConfig, x0, u_prev, torque_demand_nm, residual_ref, u_ref,
              cmv_cmd=0.0, load_torque_nm=0.0, dyno_rpm=None, demand_change_nm=None,
              accelerating: bool | None = None) -> NmpcProblem:
        """One problem with horizon data broadcast to Tp cycles.

        ``torque_demand_nm``, ``residual_ref``, ``cmv_cmd``, ``load_torque_nm``,
        ``dyno_rpm`` (default: the speed of ``x0``): a number or Tp values; ``u_ref``: 4
        values or (Tp, 4). The weight set is ``accel`` when ``accelerating`` is true; when
        it is None, by the sign of ``demand_change_nm`` (this cycle's torque demand minus
        the previous cycle's [N m]; ≥ 0 or None: accel). Errors are one line
        (:class:`enginecal.errors.EnginecalError`).
        """
        tp = config.prediction_horizon
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (_com.N_X,) or not np.all(np.isfinite(x0)):
            raise bad("x0", f"shape {x0.shape}", f"{_com.N_X} finite state values "
                      f"{_com.STATES}")
        if not 300.0 <= x0[5] <= 9000.0:
            raise bad("x0.rpm", f"{x0[5]:g}", "300 to 9000 rev/min")
        if not 1e3 <= x0[0] <= 2e5:
            raise bad("x0.map_pa", f"{x0[0]:g}", "1e3 to 2e5 Pa")
        u_prev = np.asarray(u_prev, dtype=float)
        if u_prev.shape != (N_D,) or not np.all(np.isfinite(u_prev)):
            raise bad("u_prev", f"shape {u_prev.shape}", f"4 finite commands {DECISIONS}")
        if dyno_rpm is None:
            dyno_rpm = x0[5]
        if accelerating is None:
            accelerating = demand_change_nm is None or float(demand_change_nm) >= 0.0
        return cls(x0=x0.copy(), u_prev=u_prev.copy(),
                   torque_demand_nm=_horizon("torque_demand_nm", torque_demand_nm, tp),
                   residual_ref=_horizon("residual_ref", residual_ref, tp),
                   u_ref=_horizon("u_ref", u_ref, tp, N_D),
                   cmv_cmd=_horizon("cmv_cmd", cmv_cmd, tp),
                   load_torque_nm=_horizon("load_torque_nm", load_torque_nm, tp),
                   dyno_rpm=_horizon("dyno_rpm", dyno_rpm, tp),
                   accelerating=bool(accelerating))

    def weights(self, config: NmpcConfig) -> NmpcWeights:
        """The weight set of this problem (accel or decel)."""
        return config.accel if self.accelerating else config.decel

    def arrays(self, config: NmpcConfig):
        """The compiled solver's inputs: (x0, u_prev clipped, ref (Tp, 11), w (10),
        sigma (4), lim (3, 4) = lower, upper, Δ per cycle), by the compiled set-up the
        solver runs (:func:`_setup`): ref holds the demand, references, CMV, load and speed
        per cycle with the scales s_T, s_x; lim the bounds with the spark band about the
        feed-forward spark and the rate bounds per cycle at the speed of x0."""
        tp = config.prediction_horizon
        if self.torque_demand_nm.shape != (tp,) or self.u_ref.shape != (tp, N_D):
            raise bad("problem", f"horizon {self.torque_demand_nm.shape[0]}",
                      f"built for prediction_horizon {tp}")
        cfg_lim, cfg_w, cfg_s, sig = _config_arrays(config)
        ref = np.zeros((tp, N_REF))
        w = np.zeros(10)
        lim = np.zeros((3, N_D))
        u_prev = np.zeros(N_D)
        _setup(self.x0, self.u_prev, self.torque_demand_nm, self.residual_ref, self.u_ref,
               self.cmv_cmd, self.load_torque_nm, self.dyno_rpm, self.accelerating, tp,
               cfg_lim, cfg_w, cfg_s, ref, w, lim, u_prev)
        return (self.x0, u_prev, ref, w, sig, lim)


@dataclass(frozen=True)
class NmpcResult:
    """One solve: ``u`` the commands to apply now (the first move) [deg]; ``moves`` (Tc, 4);
    ``status`` (:data:`STATUS_NAMES`); ``cost`` J at ``moves`` and ``cost_start`` J at the
    start point; ``iterations`` SQP iterations, ``qp_iterations`` active-set changes and
    ``line_search_cuts`` step halvings, each in all (both runs where the saddle's second run
    was made), ``solve_time_s`` wall time of the compiled solve (set-up included, the Python
    call around it not) [s]; ``torque_nm``, ``residual`` the predicted outputs over Tp,
    ``states`` (Tp + 1, 6); ``start`` (Tc, 4) the projected start point the SQP began from.
    The arrays of one result share one buffer (fresh per solve)."""

    u: np.ndarray
    moves: np.ndarray
    status: str
    cost: float
    cost_start: float
    iterations: int
    qp_iterations: int
    line_search_cuts: int
    solve_time_s: float
    torque_nm: np.ndarray
    residual: np.ndarray
    states: np.ndarray
    start: np.ndarray

    @property
    def usable(self) -> bool:
        """Converged or stopped at the iteration cap (feasible, no worse than the start)."""
        return self.status in ("converged", "max-iter")


# ============================================================== the forward-mode form
# A numba value type for vector forward-mode differentiation: a dual number carries its value
# and DUAL_LANES tangents (an LLVM <8 x double>, one AVX-512 register or two AVX2 ones). Every
# operation computes the value exactly as the real form does (the same IEEE operation, so a
# rollout on duals reproduces the real one bit for bit) and propagates all tangents at once;
# exp, log, sqrt and tanh cost one real transcendental each, shared by all lanes. Comparisons
# and fmin/fmax/fabs act on the value (the derivative of the branch taken at the real point,
# the convention of the complex-step form this replaced).
DUAL_LANES = 8
"""Tangent lanes of the forward-mode form: one pass over the horizon differentiates up to this
many decision variables (Tc 2: all 8 in one pass; more moves take ⌈4·Tc/8⌉ passes)."""
_DBL = ir.DoubleType()
_I32 = ir.IntType(32)
_I64 = ir.IntType(64)
_VEC = ir.VectorType(_DBL, DUAL_LANES)
_LLDUAL = ir.LiteralStructType([_DBL, _VEC])
_ZERO_VEC = ir.Constant(_VEC, [0.0] * DUAL_LANES)
_F2 = nbtypes.Array(nbtypes.float64, 2, "C")


class _DualType(nbtypes.Type):
    """numba type of a dual number (value, DUAL_LANES tangents); reals convert to it with zero
    tangents, so a variable that is real on one path and dual on another unifies to dual."""

    def __init__(self):
        super().__init__(name=f"nmpc_dual{DUAL_LANES}")

    def unify(self, typingctx, other):
        if other == self or _is_num(other):
            return self
        return None

    def can_convert_from(self, typingctx, other):
        if _is_num(other):
            return Conversion.safe
        return None


def _is_num(t):
    return isinstance(t, (nbtypes.Float, nbtypes.Integer, nbtypes.Boolean))


def _is_real(t):
    return isinstance(t, (nbtypes.Float, nbtypes.Integer))


_dual = _DualType()


@register_model(_DualType)
class _DualModel(models.PrimitiveModel):
    def __init__(self, dmm, fe_type):
        super().__init__(dmm, fe_type, _LLDUAL)


def _mk(builder, v, d):
    s = builder.insert_value(ir.Constant(_LLDUAL, ir.Undefined), v, 0)
    return builder.insert_value(s, d, 1)


def _val(builder, a):
    return builder.extract_value(a, 0)


def _tan(builder, a):
    return builder.extract_value(a, 1)


def _splat(builder, x):
    t = builder.insert_element(ir.Constant(_VEC, ir.Undefined), x, ir.Constant(_I32, 0))
    return builder.shuffle_vector(t, ir.Constant(_VEC, ir.Undefined),
                                  ir.Constant(ir.VectorType(_I32, DUAL_LANES),
                                              [0] * DUAL_LANES))


@lower_cast(nbtypes.Float, _dual)
@lower_cast(nbtypes.Integer, _dual)
@lower_cast(nbtypes.Boolean, _dual)
def _real_to_dual(context, builder, fromty, toty, val):
    return _mk(builder, context.cast(builder, val, fromty, nbtypes.float64), _ZERO_VEC)


class _DualBinop(AbstractTemplate):
    def generic(self, args, kws):
        if len(args) != 2 or kws:
            return None
        a, b = args
        if a == _dual and b == _dual:
            return signature(_dual, _dual, _dual)
        if a == _dual and _is_num(b):
            return signature(_dual, _dual, nbtypes.float64)
        if _is_num(a) and b == _dual:
            return signature(_dual, nbtypes.float64, _dual)
        return None


class _DualCompare(AbstractTemplate):
    def generic(self, args, kws):
        if len(args) != 2 or kws:
            return None
        a, b = args
        if (a == _dual and (b == _dual or _is_num(b))) or (_is_num(a) and b == _dual):
            return signature(nbtypes.boolean, _dual, _dual)
        return None


class _DualNeg(AbstractTemplate):
    key = operator.neg

    def generic(self, args, kws):
        if len(args) == 1 and not kws and args[0] == _dual:
            return signature(_dual, _dual)
        return None


for _op in (operator.add, operator.sub, operator.mul, operator.truediv):
    infer_global(_op)(type(f"_DualBinop_{_op.__name__}", (_DualBinop,), {"key": _op}))
for _op in (operator.lt, operator.le, operator.gt, operator.ge):
    infer_global(_op)(type(f"_DualCompare_{_op.__name__}", (_DualCompare,), {"key": _op}))
infer_global(operator.neg)(_DualNeg)


@lower_builtin(operator.add, _dual, _dual)
def _add_dd(context, builder, sig, args):
    a, b = args
    return _mk(builder, builder.fadd(_val(builder, a), _val(builder, b)),
               builder.fadd(_tan(builder, a), _tan(builder, b)))


@lower_builtin(operator.add, _dual, nbtypes.float64)
def _add_dr(context, builder, sig, args):
    a, b = args
    return _mk(builder, builder.fadd(_val(builder, a), b), _tan(builder, a))


@lower_builtin(operator.add, nbtypes.float64, _dual)
def _add_rd(context, builder, sig, args):
    a, b = args
    return _mk(builder, builder.fadd(a, _val(builder, b)), _tan(builder, b))


@lower_builtin(operator.sub, _dual, _dual)
def _sub_dd(context, builder, sig, args):
    a, b = args
    return _mk(builder, builder.fsub(_val(builder, a), _val(builder, b)),
               builder.fsub(_tan(builder, a), _tan(builder, b)))


@lower_builtin(operator.sub, _dual, nbtypes.float64)
def _sub_dr(context, builder, sig, args):
    a, b = args
    return _mk(builder, builder.fsub(_val(builder, a), b), _tan(builder, a))


@lower_builtin(operator.sub, nbtypes.float64, _dual)
def _sub_rd(context, builder, sig, args):
    a, b = args
    return _mk(builder, builder.fsub(a, _val(builder, b)), builder.fneg(_tan(builder, b)))


@lower_builtin(operator.neg, _dual)
def _neg_d(context, builder, sig, args):
    (a,) = args
    return _mk(builder, builder.fneg(_val(builder, a)), builder.fneg(_tan(builder, a)))


@lower_builtin(operator.mul, _dual, _dual)
def _mul_dd(context, builder, sig, args):
    a, b = args
    av, bv = _val(builder, a), _val(builder, b)
    d = builder.fadd(builder.fmul(_tan(builder, a), _splat(builder, bv)),
                     builder.fmul(_splat(builder, av), _tan(builder, b)))
    return _mk(builder, builder.fmul(av, bv), d)


@lower_builtin(operator.mul, _dual, nbtypes.float64)
def _mul_dr(context, builder, sig, args):
    a, b = args
    return _mk(builder, builder.fmul(_val(builder, a), b),
               builder.fmul(_tan(builder, a), _splat(builder, b)))


@lower_builtin(operator.mul, nbtypes.float64, _dual)
def _mul_rd(context, builder, sig, args):
    a, b = args
    return _mk(builder, builder.fmul(a, _val(builder, b)),
               builder.fmul(_splat(builder, a), _tan(builder, b)))


@lower_builtin(operator.truediv, _dual, _dual)
def _div_dd(context, builder, sig, args):
    a, b = args
    av, bv = _val(builder, a), _val(builder, b)
    q = builder.fdiv(av, bv)
    inv = builder.fdiv(ir.Constant(_DBL, 1.0), bv)
    d = builder.fmul(builder.fsub(_tan(builder, a),
                                  builder.fmul(_splat(builder, q), _tan(builder, b))),
                     _splat(builder, inv))
    return _mk(builder, q, d)


@lower_builtin(operator.truediv, _dual, nbtypes.float64)
def _div_dr(context, builder, sig, args):
    a, b = args
    inv = builder.fdiv(ir.Constant(_DBL, 1.0), b)
    return _mk(builder, builder.fdiv(_val(builder, a), b),
               builder.fmul(_tan(builder, a), _splat(builder, inv)))


@lower_builtin(operator.truediv, nbtypes.float64, _dual)
def _div_rd(context, builder, sig, args):
    a, b = args
    bv = _val(builder, b)
    q = builder.fdiv(a, bv)
    f = builder.fdiv(builder.fneg(q), bv)  # d(a/b) = −(a/b)/b · db
    return _mk(builder, q, builder.fmul(_splat(builder, f), _tan(builder, b)))


def _lower_compare(op, code):
    @lower_builtin(op, _dual, _dual)
    def impl(context, builder, sig, args):
        a, b = args
        return builder.fcmp_ordered(code, _val(builder, a), _val(builder, b))
    return impl


for _op, _code in ((operator.lt, "<"), (operator.le, "<="), (operator.gt, ">"),
                   (operator.ge, ">=")):
    _lower_compare(_op, _code)


@intrinsic
def _dual_value(typingctx, a):
    if a != _dual:
        return None

    def codegen(context, builder, signature_, args):
        return _val(builder, args[0])
    return signature(nbtypes.float64, _dual), codegen


@intrinsic
def _dual_chain(typingctx, a, f, fp):
    """The dual (f, fp · tangents of a): f(a) for a scalar f with derivative fp at a."""
    if a != _dual:
        return None

    def codegen(context, builder, signature_, args):
        a_, f_, fp_ = args
        return _mk(builder, f_, builder.fmul(_splat(builder, fp_), _tan(builder, a_)))
    return signature(_dual, _dual, nbtypes.float64, nbtypes.float64), codegen


@intrinsic
def _to_dual(typingctx, a):
    if not (a == _dual or _is_num(a)):
        return None

    def codegen(context, builder, signature_, args):
        return context.cast(builder, args[0], signature_.args[0], _dual)
    return signature(_dual, a), codegen


# Names for the compiled code only: numba's @overload below gives each its implementation for
# duals and for reals (the dual-number arithmetic of the forward-mode Jacobians). Their Python
# bodies are never run; calling one outside numba is an error on purpose.
def _value(a):
    """The value of a dual, or a real itself (compiled only)."""
    raise NotImplementedError


def _dexp(z):
    raise NotImplementedError


def _dlog(z):
    raise NotImplementedError


def _dsqrt(z):
    raise NotImplementedError


def _dtanh(z):
    raise NotImplementedError


def _dfmax(a, b):
    raise NotImplementedError


def _dfmin(a, b):
    raise NotImplementedError


def _dfabs(a):
    raise NotImplementedError


@overload(_value)
def _ov_value(a):
    if a == _dual:
        return lambda a: _dual_value(a)
    if _is_real(a):
        return lambda a: float(a)
    return None


@overload(_dexp)
def _ov_exp(z):
    if z == _dual:
        def impl(z):
            e = math.exp(_dual_value(z))
            return _dual_chain(z, e, e)
        return impl
    if _is_real(z):
        return lambda z: math.exp(z)
    return None


@overload(_dlog)
def _ov_log(z):
    if z == _dual:
        def impl(z):
            a = _dual_value(z)
            return _dual_chain(z, math.log(a), 1.0 / a)
        return impl
    if _is_real(z):
        return lambda z: math.log(z)
    return None


@overload(_dsqrt)
def _ov_sqrt(z):
    if z == _dual:
        def impl(z):
            r = math.sqrt(_dual_value(z))
            return _dual_chain(z, r, 0.5 / r)
        return impl
    if _is_real(z):
        return lambda z: math.sqrt(z)
    return None


@overload(_dtanh)
def _ov_tanh(z):
    # the COM's tanh (com._tanh_by_exp): value 1 − 2/(e^{2s} + 1) as the real form computes
    # it, bit for bit, derivative 1 − t²
    if z == _dual:
        def impl(z):
            t = 1.0 - 2.0 / (math.exp(2.0 * _dual_value(z)) + 1.0)
            return _dual_chain(z, t, 1.0 - t * t)
        return impl
    if _is_real(z):
        return lambda z: 1.0 - 2.0 / (math.exp(2.0 * z) + 1.0)
    return None


@overload(_dfmax)
def _ov_fmax(a, b):
    if a == _dual or b == _dual:
        def impl(a, b):
            if _value(a) >= _value(b):
                return _to_dual(a)
            return _to_dual(b)
        return impl
    if _is_real(a) and _is_real(b):
        return lambda a, b: max(a, b)
    return None


@overload(_dfmin)
def _ov_fmin(a, b):
    if a == _dual or b == _dual:
        def impl(a, b):
            if _value(a) <= _value(b):
                return _to_dual(a)
            return _to_dual(b)
        return impl
    if _is_real(a) and _is_real(b):
        return lambda a, b: min(a, b)
    return None


@overload(_dfabs)
def _ov_fabs(a):
    if a == _dual:
        def impl(a):
            if _dual_value(a) >= 0.0:
                return a
            return -a
        return impl
    if _is_real(a):
        return lambda a: abs(a)
    return None


class _DualArrayType(nbtypes.Type):
    """A vector of duals stored in the rows of a C-contiguous float array (n, 1 + lanes):
    value in column 0, tangents after it. Only integer get/set item (what the cycle map
    does with its state, input, output and scratch vectors)."""

    def __init__(self):
        super().__init__(name=f"nmpc_dual{DUAL_LANES}_array")


_dual_array = _DualArrayType()


@register_model(_DualArrayType)
class _DualArrayModel(models.StructModel):
    def __init__(self, dmm, fe_type):
        super().__init__(dmm, fe_type, [("arr", _F2)])


make_attribute_wrapper(_DualArrayType, "arr", "arr")


@intrinsic
def _as_duals(typingctx, arr):
    """View a float array (n, 1 + DUAL_LANES) as n duals (no copy)."""
    if arr != _F2:
        return None

    def codegen(context, builder, signature_, args):
        st = cgutils.create_struct_proxy(_dual_array)(context, builder)
        st.arr = args[0]
        context.nrt.incref(builder, _F2, args[0])
        return st._getvalue()
    return signature(_dual_array, _F2), codegen


def _row_ptr(context, builder, arr, i, ity):
    ary = context.make_array(_F2)(context, builder, arr)
    base = builder.bitcast(ary.data, _DBL.as_pointer())
    i = context.cast(builder, i, ity, nbtypes.intp)
    return builder.gep(base, [builder.mul(i, ir.Constant(_I64, DUAL_LANES + 1))])


@intrinsic
def _dual_load(typingctx, arr, i):
    def codegen(context, builder, signature_, args):
        p0 = _row_ptr(context, builder, args[0], args[1], signature_.args[1])
        pv = builder.bitcast(builder.gep(p0, [ir.Constant(_I64, 1)]), _VEC.as_pointer())
        return _mk(builder, builder.load(p0, align=8), builder.load(pv, align=8))
    return signature(_dual, _F2, i), codegen


@intrinsic
def _dual_store(typingctx, arr, i, val):
    def codegen(context, builder, signature_, args):
        p0 = _row_ptr(context, builder, args[0], args[1], signature_.args[1])
        builder.store(_val(builder, args[2]), p0, align=8)
        pv = builder.bitcast(builder.gep(p0, [ir.Constant(_I64, 1)]), _VEC.as_pointer())
        builder.store(_tan(builder, args[2]), pv, align=8)
        return context.get_dummy_value()
    return signature(nbtypes.none, _F2, i, _dual), codegen


@overload(operator.getitem)
def _ov_getitem(d, i):
    if isinstance(d, _DualArrayType) and isinstance(i, nbtypes.Integer):
        return lambda d, i: _dual_load(d.arr, i)
    return None


@overload(operator.setitem)
def _ov_setitem(d, i, val):
    if isinstance(d, _DualArrayType) and isinstance(i, nbtypes.Integer) and (
            val == _dual or _is_num(val)):
        def impl(d, i, val):
            _dual_store(d.arr, i, _to_dual(val))
        return impl
    return None


def _dual_forms():
    """The COM's definition (:data:`enginecal.control.com._DEFINITION`) compiled a third
    time, from the same code objects, for dual-number arguments."""
    consts = {k: v for k, v in vars(_com).items()
              if k.startswith("P_") or k in ("LOAD_DYNO", "SDIRK_GAMMA", "PR_LIN")}
    g = {"math": math, "sqrt": _dsqrt, "exp": _dexp, "log": _dlog,
         "fmin": _dfmin, "fmax": _dfmax, "fabs": _dfabs, "tanh": _dtanh, **consts}
    # numba keeps the cache of these under com.py (their code objects'), by qualname: the
    # qualname names this module, so that a copy of it loaded under another name (a
    # benchmark's baseline) has its own cache index — an index entry holds this module's
    # types, and one written by a copy cannot be read here
    tag = __name__.replace(".", "_")
    compiled = {}
    for f in _com._DEFINITION:
        if f is _com._tanh_by_exp:
            continue  # the networks' tanh is _dtanh (the same function, value bit for bit)
        fn = types.FunctionType(f.__code__, g, f.__name__, f.__defaults__)
        fn.__module__ = _com.__name__
        fn.__qualname__ = f"_{tag}_dual{f.__name__}"
        compiled[f.__name__] = njit(cache=True, error_model="numpy")(fn)
        g[f.__name__] = compiled[f.__name__]
    return compiled


_DUAL = _dual_forms()
_cycle_d = _DUAL["_cycle_map"]
_cycle_r = _com._NUMBA["_cycle_map"]


@intrinsic
def _monotonic_ns(typingctx):
    """CLOCK_MONOTONIC in ns from compiled code (libc ``clock_gettime``, resolved by name,
    so the caller stays cacheable)."""
    sig = nbtypes.int64()

    def codegen(context, builder, signature, args):
        i32, i64 = ir.IntType(32), ir.IntType(64)
        ts_t = ir.LiteralStructType([i64, i64])
        fnty = ir.FunctionType(i32, [i32, ts_t.as_pointer()])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "clock_gettime")
        ts = cgutils.alloca_once(builder, ts_t)
        builder.call(fn, [ir.Constant(i32, 1), ts])
        sec = builder.load(cgutils.gep_inbounds(builder, ts, 0, 0))
        nsec = builder.load(cgutils.gep_inbounds(builder, ts, 0, 1))
        return builder.add(builder.mul(sec, ir.Constant(i64, 1_000_000_000)), nsec)

    return sig, codegen


@njit(cache=True)
def _now_ns():
    return _monotonic_ns()




# ============================================================== compiled problem pieces
# layout of the per-configuration arrays (NmpcSolver keeps them; NmpcProblem.arrays builds
# them per call): cfg_lim (3, 4) = lower, upper, rate [deg/s]; cfg_w (2, 10) = accel, decel
# weight vectors; cfg_s below (NaN: no spark band on that side)
(S_TQ_MIN, S_XRES_MIN, S_SPARK_ADV, S_SPARK_RET, S_RETARD, S_SADDLE_COST) = range(6)
N_CFG_S = 6
# output vector of the compiled solve: info (N_INFO), then u (4), moves, start (4·Tc each),
# states ((Tp + 1)·6), torque, residual (Tp each)
O_INFO = 0
O_U = N_INFO
MODE_COLD, MODE_WARM, MODE_INITIAL = 0, 1, 2


def _out_size(tc: int, tp: int) -> int:
    return N_INFO + N_D + 2 * N_D * tc + (tp + 1) * _com.N_X + 2 * tp


@njit(cache=True, error_model="numpy")
def _setup(x0, u_prev, tq, xres, uref, cmv, tload, ndyno, accel, tp, cfg_lim, cfg_w, cfg_s,
           ref, w, lim, uprev):
    """The compiled solver's inputs of one problem (:meth:`NmpcProblem.arrays`): ref (Tp, 11),
    w (10), lim (3, 4) = lower, upper (the spark within its band about the feed-forward's),
    Δ per cycle at the speed of x0, and u_prev clipped into [lower, upper]."""
    for k in range(tp):
        ref[k, R_TQ] = tq[k]
        ref[k, R_XRES] = xres[k]
        for j in range(4):
            ref[k, R_U0 + j] = uref[k, j]
        ref[k, R_CMV] = cmv[k]
        ref[k, R_TLOAD] = tload[k]
        ref[k, R_NDYNO] = ndyno[k]
        ref[k, R_STQ] = max(abs(tq[k]), cfg_s[S_TQ_MIN])
        ref[k, R_SXRES] = max(xres[k], cfg_s[S_XRES_MIN])
    row = 0 if accel else 1
    for i in range(10):
        w[i] = cfg_w[row, i]
    for j in range(4):
        lim[0, j] = cfg_lim[0, j]
        lim[1, j] = cfg_lim[1, j]
    if not math.isnan(cfg_s[S_SPARK_ADV]):  # spark retards from the map, never past MBT
        s_max = uref[0, 3]
        for k in range(1, tp):
            s_max = min(s_max, uref[k, 3])
        s_max += cfg_s[S_SPARK_ADV]
        lim[1, 3] = max(min(lim[1, 3], s_max), lim[0, 3] + 1e-6)
    if not math.isnan(cfg_s[S_SPARK_RET]):
        s_min = uref[0, 3]
        for k in range(1, tp):
            s_min = max(s_min, uref[k, 3])
        s_min -= cfg_s[S_SPARK_RET]
        lim[0, 3] = min(max(lim[0, 3], s_min), lim[1, 3] - 1e-6)
    for j in range(4):
        lim[2, j] = cfg_lim[2, j] * 120.0 / x0[5]
        uprev[j] = min(max(u_prev[j], lim[0, j]), lim[1, j])


@njit(cache=True, error_model="numpy")
def _candidates(uref, tc, last, use_last, retard, spark_lo, rows):
    """Start candidates into the rows of ``rows`` (:meth:`NmpcSolver.start_candidates`);
    returns their number."""
    c = 0
    if use_last:
        for m in range(tc):
            src = min(m + 1, tc - 1)
            for j in range(4):
                rows[c, 4 * m + j] = last[4 * src + j]
        c += 1
    for m in range(tc):
        for j in range(4):
            rows[c, 4 * m + j] = uref[m, j]
            rows[c + 1, 4 * m + j] = uref[m, j]
        rows[c + 1, 4 * m + 3] = max(uref[m, 3] - retard, spark_lo)
    return c + 2


@njit(cache=True, error_model="numpy")
def _stage_input(v, k, tc, ref, u):
    """COM input of prediction cycle k: move min(k, Tc−1), then CMV, load, dyno speed."""
    m = min(k, tc - 1)
    for j in range(4):
        u[j] = v[m * 4 + j]
    u[4] = ref[k, 6]
    u[5] = ref[k, 7]
    u[6] = ref[k, 8]


@njit(cache=True, error_model="numpy")
def _rollout(p, x0, v, tc, tp, ref, xs, yt, yx, u, y, act, mean, work):
    """Predicted states xs (Tp+1, 6), torque yt and residual fraction yx over Tp cycles."""
    for i in range(6):
        xs[0, i] = x0[i]
    for k in range(tp):
        _stage_input(v, k, tc, ref, u)
        _cycle_r(p, xs[k], u, xs[k + 1], y, act, mean, work)
        yt[k] = y[0]
        yx[k] = y[2]


@njit(cache=True, error_model="numpy")
def _dual_buffers():
    """Scratch of the forward-mode cycle map: state, next state, input, output, actuators,
    means, network work (rows of 1 + DUAL_LANES)."""
    w = DUAL_LANES + 1
    return (np.zeros((6, w)), np.zeros((6, w)), np.zeros((7, w)), np.zeros((_com.N_Y, w)),
            np.zeros((4, w)), np.zeros((5, w)), np.zeros((_com.WORK_SIZE, w)))


@njit(cache=True, error_model="numpy")
def _dual_rollout(p, x0, v, tc, tp, ref, xs, yt, yx, gt, gx, db):
    """The rollout of :func:`_rollout` (the same values, bit for bit) and its Jacobian:
    gt, gx (Tp, 4·Tc) = d torque_k/dv, d x_res,k/dv [per deg], exact to rounding, by
    forward-mode duals seeded with the decision variables (DUAL_LANES per pass)."""
    dx, dxn, du, dy, dact, dmean, dwork = db
    n = 4 * tc
    for i0 in range(0, n, DUAL_LANES):
        for q in range(6):
            dx[q, 0] = x0[q]
            for lane in range(DUAL_LANES):
                dx[q, 1 + lane] = 0.0
        for k in range(tp):
            mk = min(k, tc - 1)
            for j in range(7):
                for lane in range(DUAL_LANES):
                    du[j, 1 + lane] = 0.0
            for j in range(4):
                du[j, 0] = v[mk * 4 + j]
                lane = mk * 4 + j - i0
                if 0 <= lane < DUAL_LANES:
                    du[j, 1 + lane] = 1.0
            du[4, 0] = ref[k, 6]
            du[5, 0] = ref[k, 7]
            du[6, 0] = ref[k, 8]
            _cycle_d(p, _as_duals(dx), _as_duals(du), _as_duals(dxn), _as_duals(dy),
                     _as_duals(dact), _as_duals(dmean), _as_duals(dwork))
            for lane in range(min(DUAL_LANES, n - i0)):
                gt[k, i0 + lane] = dy[0, 1 + lane]
                gx[k, i0 + lane] = dy[2, 1 + lane]
            for q in range(6):
                for lane in range(DUAL_LANES + 1):
                    dx[q, lane] = dxn[q, lane]
            if i0 == 0:
                for q in range(6):
                    xs[k + 1, q] = dxn[q, 0]
                yt[k] = dy[0, 0]
                yx[k] = dy[2, 0]
    for q in range(6):
        xs[0, q] = x0[q]


@njit(cache=True, error_model="numpy")
def _residuals(v, yt, yx, tc, tp, uprev, ref, w, sig, r):
    """The residual vector r (J = Σ r²): torque (Tp), residual (Tp), input deviations
    (Tp·4), moves (Tc·4). Returns J."""
    sq_t = math.sqrt(w[0])
    sq_x = math.sqrt(w[1])
    for k in range(tp):
        r[k] = sq_t * (yt[k] - ref[k, 0]) / ref[k, 9]
        r[tp + k] = sq_x * (yx[k] - ref[k, 1]) / ref[k, 10]
    o = 2 * tp
    for k in range(tp):
        m = min(k, tc - 1)
        for j in range(4):
            r[o + 4 * k + j] = math.sqrt(w[2 + j]) * (v[4 * m + j] - ref[k, 2 + j]) / sig[j]
    o += 4 * tp
    for m in range(tc):
        for j in range(4):
            prev = uprev[j] if m == 0 else v[4 * (m - 1) + j]
            r[o + 4 * m + j] = math.sqrt(w[6 + j]) * (v[4 * m + j] - prev) / sig[j]
    s = 0.0
    for i in range(r.size):
        s += r[i] * r[i]
    return s


@njit(cache=True, error_model="numpy")
def _residual_jacobian_linear(tc, tp, w, jr, hc):
    """The constant rows of the residual Jacobian (input deviations and moves, rows 2·Tp
    on; the torque and residual rows zeroed) with respect to z = v/σ, and their Gram matrix
    hc = Σ_rows jᵀj (the constant part of the Gauss–Newton Hessian)."""
    n = 4 * tc
    jr[:, :] = 0.0
    o = 2 * tp
    for k in range(tp):
        m = min(k, tc - 1)
        for j in range(4):
            jr[o + 4 * k + j, 4 * m + j] = math.sqrt(w[2 + j])
    o += 4 * tp
    for m in range(tc):
        for j in range(4):
            jr[o + 4 * m + j, 4 * m + j] = math.sqrt(w[6 + j])
            if m > 0:
                jr[o + 4 * m + j, 4 * (m - 1) + j] = -math.sqrt(w[6 + j])
    nr = jr.shape[0]
    for a in range(n):
        for c in range(a + 1):
            s = 0.0
            for k in range(2 * tp, nr):
                s += jr[k, a] * jr[k, c]
            hc[a, c] = s
            hc[c, a] = s


@njit(cache=True, error_model="numpy")
def _residual_jacobian(gt, gx, tc, tp, w, ref, sig, jr):
    """The torque and residual rows (0 … 2·Tp−1) of the residual Jacobian with respect to
    z = v/σ (the other rows are constant: :func:`_residual_jacobian_linear`)."""
    n = 4 * tc
    sq_t = math.sqrt(w[0])
    sq_x = math.sqrt(w[1])
    for k in range(tp):
        for i in range(n):
            s = sig[i % 4]
            jr[k, i] = sq_t * gt[k, i] / ref[k, 9] * s
            jr[tp + k, i] = sq_x * gx[k, i] / ref[k, 10] * s


@njit(cache=True, error_model="numpy")
def _constraints(v, tc, uprev, lim, sig, cmat, b):
    """Linear constraints of the step dz (scaled) as C dz ≥ b: bounds of every move (the
    first move's intersected with its rate window about u_prev) and the rate bounds between
    consecutive moves. Returns their number."""
    n = 4 * tc
    cmat[:, :] = 0.0
    nc = 0
    for i in range(n):
        m = i // 4
        j = i % 4
        lo = lim[0, j]
        hi = lim[1, j]
        if m == 0:
            lo = max(lo, uprev[j] - lim[2, j])
            hi = min(hi, uprev[j] + lim[2, j])
        cmat[nc, i] = 1.0
        b[nc] = (lo - v[i]) / sig[j]
        cmat[nc + 1, i] = -1.0
        b[nc + 1] = (v[i] - hi) / sig[j]
        nc += 2
    for m in range(1, tc):
        for j in range(4):
            i = 4 * m + j
            dv = v[i] - v[i - 4]
            cmat[nc, i] = 1.0
            cmat[nc, i - 4] = -1.0
            b[nc] = (-lim[2, j] - dv) / sig[j]
            cmat[nc + 1, i] = -1.0
            cmat[nc + 1, i - 4] = 1.0
            b[nc + 1] = (dv - lim[2, j]) / sig[j]
            nc += 2
    return nc


@njit(cache=True, error_model="numpy")
def _project(v, tc, uprev, lim):
    """Make a start point feasible: each move clipped to the bounds and to the rate window
    about the move before it (u_prev for the first)."""
    for m in range(tc):
        for j in range(4):
            prev = uprev[j] if m == 0 else v[4 * (m - 1) + j]
            lo = max(lim[0, j], prev - lim[2, j])
            hi = min(lim[1, j], prev + lim[2, j])
            v[4 * m + j] = min(max(v[4 * m + j], lo), hi)


# ============================================================== dense QP (dual active set)
@njit(cache=True, error_model="numpy")
def _cholesky(a, ell, n):
    """Lower Cholesky factor of a[:n, :n] into ell; False when not positive definite."""
    for i in range(n):
        for j in range(i + 1):
            s = a[i, j]
            for k in range(j):
                s -= ell[i, k] * ell[j, k]
            if i == j:
                if s <= 0.0:
                    return False
                ell[i, i] = math.sqrt(s)
            else:
                ell[i, j] = s / ell[j, j]
        for j in range(i + 1, n):
            ell[i, j] = 0.0
    return True


@njit(cache=True, error_model="numpy")
def _fwd(ell, b, x, n):
    """Solve ell x = b (lower triangular)."""
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= ell[i, k] * x[k]
        x[i] = s / ell[i, i]


@njit(cache=True, error_model="numpy")
def _bwd(ell, b, x, n):
    """Solve ellᵀ x = b."""
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= ell[k, i] * x[k]
        x[i] = s / ell[i, i]


@njit(cache=True, error_model="numpy")
def _qp_workspace(n, nc_max):
    return (np.zeros(n, dtype=np.int64), np.zeros(n), np.zeros(nc_max, dtype=np.bool_),
            np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n)), np.zeros(n), np.zeros(n),
            np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n))


@njit(cache=True, error_model="numpy")
def _qp_factored(ell, g, cmat, b, nc, x, max_iter, qw):
    """:func:`qp_dual_active_set` given the Cholesky factor ell of H and a workspace
    (:func:`_qp_workspace`, reused between calls: nothing is allocated)."""
    active, lam, is_active, mm, gram, gl, w, col, rhs, r, z, resid, tmp, neg = qw
    n = g.size
    for i in range(n):
        neg[i] = -g[i]
        lam[i] = 0.0
    for i in range(nc):
        is_active[i] = False
    _fwd(ell, neg, tmp, n)
    _bwd(ell, tmp, x, n)
    q = 0
    changes = 0
    scale_b = 1.0
    for i in range(nc):
        scale_b = max(scale_b, abs(b[i]))
    tol = 1e-12 * scale_b
    while True:
        p = -1
        smin = -tol
        for i in range(nc):
            if is_active[i]:
                continue
            s = -b[i]
            for k in range(n):
                s += cmat[i, k] * x[k]
            if s < smin:
                smin = s
                p = i
        if p < 0:
            return 0, changes
        lam_p = 0.0
        while True:
            changes += 1
            if changes > max_iter:
                return 2, changes
            # directions for constraint p given the active set
            for k in range(n):
                col[k] = cmat[p, k]
            _fwd(ell, col, w, n)
            for a in range(q):
                for k in range(n):
                    col[k] = cmat[active[a], k]
                _fwd(ell, col, tmp, n)
                for k in range(n):
                    mm[k, a] = tmp[k]
            for a in range(q):
                s = 0.0
                for k in range(n):
                    s += mm[k, a] * w[k]
                rhs[a] = s
                for c in range(a + 1):
                    s = 0.0
                    for k in range(n):
                        s += mm[k, a] * mm[k, c]
                    gram[a, c] = s
                    gram[c, a] = s
            if q > 0:
                if not _cholesky(gram, gl, q):
                    return 1, changes
                _fwd(gl, rhs, tmp, q)
                _bwd(gl, tmp, r, q)
            ww = 0.0
            for k in range(n):
                s = w[k]
                for a in range(q):
                    s -= mm[k, a] * r[a]
                resid[k] = s
                ww += w[k] * w[k]
            _bwd(ell, resid, z, n)
            zn = 0.0
            for k in range(n):
                zn += resid[k] * resid[k]  # = zᵀ n_p
            # dual step length: the first active multiplier to reach zero
            t1 = np.inf
            kdrop = -1
            for a in range(q):
                if r[a] > 1e-14:
                    ratio = lam[a] / r[a]
                    if ratio < t1:
                        t1 = ratio
                        kdrop = a
            if zn <= 1e-14 * ww:  # n_p in the span of the active normals
                if kdrop < 0:
                    return 1, changes
                t = t1
            else:
                s = -b[p]
                for k in range(n):
                    s += cmat[p, k] * x[k]
                t2 = -s / zn
                t = min(t1, t2)
                for k in range(n):
                    x[k] += t * z[k]
                if t2 <= t1:
                    for a in range(q):
                        lam[a] -= t * r[a]
                    lam[q] = lam_p + t
                    active[q] = p
                    is_active[p] = True
                    q += 1
                    break
            for a in range(q):
                lam[a] -= t * r[a]
            lam_p += t
            # drop constraint kdrop
            is_active[active[kdrop]] = False
            for a in range(kdrop, q - 1):
                active[a] = active[a + 1]
                lam[a] = lam[a + 1]
            q -= 1


@njit(cache=True, error_model="numpy")
def qp_dual_active_set(h, g, cmat, b, nc, x, max_iter):
    """min ½ xᵀHx + gᵀx subject to C x ≥ b (rows 0..nc−1), H positive definite.

    Goldfarb–Idnani dual active-set method: start at the unconstrained minimum −H⁻¹g, add the
    most violated constraint, moving primal and dual along the directions z = (H⁻¹ −
    H⁻¹N(NᵀH⁻¹N)⁻¹NᵀH⁻¹) n_p and r = (NᵀH⁻¹N)⁻¹NᵀH⁻¹ n_p (computed afresh from the
    Cholesky factor of H for the active normals N: at most 4·Tc of them), dropping a
    constraint whose multiplier reaches zero. The active normals stay linearly independent.

    Returns (status, changes): status 0 optimal, 1 infeasible, 2 the cap ``max_iter`` of
    active-set changes reached (x is then the last dual iterate), 3 H not positive definite.
    Checked against a brute-force KKT enumeration in tests/control/test_nmpc.py. (The SQP
    calls :func:`_qp_factored` with the factor it has and a reused workspace.)
    """
    n = g.size
    ell = np.zeros((n, n))
    if not _cholesky(h, ell, n):
        return 3, 0
    return _qp_factored(ell, g, cmat, b, nc, x, max_iter, _qp_workspace(n, max(nc, 1)))


# ============================================================== the SQP
@njit(cache=True, error_model="numpy")
def _secant_update(smat, jr, jr_prev, r, step, ysec, ws, n, n_nonlin):
    """Structured secant update of S ≈ Σ r_i ∇²r_i (the curvature Gauss–Newton drops): with
    the last step s and y# = (J⁺ − J)ᵀ r⁺ (only the first ``n_nonlin`` rows of J change),
    S is first sized by min(1, |sᵀy#|/|sᵀSs|) (NL2SOL) and then updated by SR1 so that
    S s = y#; skipped when SR1's denominator is tiny. Exact for quadratic residual
    curvature along the steps taken."""
    ss = 0.0
    for a in range(n):
        s = 0.0
        for k in range(n_nonlin):
            s += (jr[k, a] - jr_prev[k, a]) * r[k]
        ysec[a] = s
        ss += step[a] * step[a]
    if ss <= 0.0:
        return
    sy = 0.0
    sss = 0.0
    for a in range(n):
        s = 0.0
        for c in range(n):
            s += smat[a, c] * step[c]
        ws[a] = s
        sy += step[a] * ysec[a]
        sss += step[a] * s
    if abs(sss) > 0.0:
        tau = min(1.0, abs(sy) / abs(sss))
        for a in range(n):
            ws[a] *= tau
            for c in range(n):
                smat[a, c] *= tau
    den = 0.0
    nrm_d = 0.0
    for a in range(n):
        ws[a] = ysec[a] - ws[a]
        den += ws[a] * step[a]
        nrm_d += ws[a] * ws[a]
    if abs(den) <= 1e-8 * math.sqrt(nrm_d * ss) or den == 0.0:
        return
    for a in range(n):
        for c in range(n):
            smat[a, c] += ws[a] * ws[c] / den


# _workspace and _sqp are inlined into their one caller (_solve_problem) at numba's level:
# one LLVM optimisation of the forward-mode cycle map fewer when compiling (an empty cache
# compiled in 22 s instead of 35 s on the loaded 2-core machine), the same run time
@njit(cache=True, error_model="numpy", inline="always")
def _workspace(tc, tp):
    """Scratch of one solve (both SQP runs), allocated once per solve."""
    n = 4 * tc
    nr = 2 * tp + 4 * tp + 4 * tc
    nc_max = 2 * n + 8 * (tc - 1)
    sqp = (np.zeros(nr), np.zeros((nr, n)), np.zeros((nr, n)), np.zeros((n, n)),
           np.zeros((tp, n)), np.zeros((tp, n)), np.zeros((tp, n)), np.zeros((tp, n)),
           np.zeros((n, n)), np.zeros(n), np.zeros((nc_max, n)), np.zeros(nc_max),
           np.zeros(n), np.zeros(n), np.zeros((tp + 1, 6)), np.zeros(tp), np.zeros(tp),
           np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros((n, n)))
    return sqp, _dual_buffers(), _qp_workspace(n, nc_max)


@njit(cache=True, error_model="numpy", inline="always")
def _sqp(p, x0, uprev, starts, first, n_starts, tc, tp, ref, w, sig, lim, opt, t_start, wk,
         v, v_start, xs, yt, yx, info):
    """One Gauss–Newton SQP run from the best of the start candidates ``starts[first:n_starts]``
    (rows, each projected onto the constraints; the one of lowest J is taken, into v_start):
    the moves into v, predicted states/outputs into xs, yt, yx, and info = [status,
    iterations, J, J at start, wall ns since ``t_start``, QP changes, step cuts].

    Each trial point of the line search is evaluated by the forward-mode rollout, so the
    Jacobian of an accepted step is there without another pass over the horizon."""
    sq, db, qw = wk
    (r, jr, jr_prev, hc, gt, gx, gt_t, gx_t, hz, gz, cmat, b, dz, vt, xs_t, yt_t, yx_t, smat,
     step, ysec, ws, ell) = sq
    secant = opt[O_SECANT] > 0.0
    n = 4 * tc
    n_nl = 2 * tp
    max_iter = int(opt[O_MAX_ITER])
    budget = opt[O_BUDGET_NS]
    cost = np.inf
    for c in range(first, n_starts):
        for i in range(n):
            vt[i] = starts[c, i]
        _project(vt, tc, uprev, lim)
        _dual_rollout(p, x0, vt, tc, tp, ref, xs_t, yt_t, yx_t, gt_t, gx_t, db)
        c_try = _residuals(vt, yt_t, yx_t, tc, tp, uprev, ref, w, sig, r)
        if c_try < cost or c == first:
            cost = c_try
            for i in range(n):
                v[i] = vt[i]
            for k in range(tp):
                yt[k] = yt_t[k]
                yx[k] = yx_t[k]
                for i in range(n):
                    gt[k, i] = gt_t[k, i]
                    gx[k, i] = gx_t[k, i]
            for k in range(tp + 1):
                for q in range(6):
                    xs[k, q] = xs_t[k, q]
    for i in range(n):
        v_start[i] = v[i]
    cost = _residuals(v, yt, yx, tc, tp, uprev, ref, w, sig, r)
    info[I_COST0] = cost
    _residual_jacobian_linear(tc, tp, w, jr, hc)
    smat[:, :] = 0.0
    have_prev = False
    status = STATUS_MAX_ITER
    it = 0
    qp_total = 0
    cuts = 0
    longest = 0.0
    while it < max_iter:
        t_it = _now_ns()
        if t_it - t_start + longest > budget:
            status = STATUS_OVER_BUDGET
            break
        if not math.isfinite(cost):
            status = STATUS_FAILED
            break
        _residual_jacobian(gt, gx, tc, tp, w, ref, sig, jr)
        if have_prev and secant:
            _secant_update(smat, jr, jr_prev, r, step, ysec, ws, n, n_nl)
        # gradient 2 Jᵀr and Hessian model 2 (JᵀJ + S), the constant rows' JᵀJ precomputed
        for a in range(n):
            s = 0.0
            for k in range(jr.shape[0]):
                s += jr[k, a] * r[k]
            gz[a] = 2.0 * s
            for c in range(a + 1):
                s = hc[a, c]
                for k in range(n_nl):
                    s += jr[k, a] * jr[k, c]
                hz[a, c] = 2.0 * (s + smat[a, c])
                hz[c, a] = hz[a, c]
            hz[a, a] += 1e-12
        pd = _cholesky(hz, ell, n)
        if secant and not pd:
            # the secant curvature made the model indefinite: Gauss–Newton for this step
            for a in range(n):
                for c in range(n):
                    hz[a, c] -= 2.0 * smat[a, c]
                    smat[a, c] = 0.0
            pd = _cholesky(hz, ell, n)
        if pd:
            nc = _constraints(v, tc, uprev, lim, sig, cmat, b)
            qs, qn = _qp_factored(ell, gz, cmat, b, nc, dz, int(opt[O_QP_MAX_ITER]), qw)
        else:
            qs, qn = 3, 0
        qp_total += qn
        it += 1
        if qs == 1 or qs == 3:
            status = STATUS_FAILED
            break
        slope = 0.0
        quad = 0.0
        dmax = 0.0
        for a in range(n):
            slope += gz[a] * dz[a]
            s = 0.0
            for c in range(n):
                s += hz[a, c] * dz[c]
            quad += dz[a] * s
            dmax = max(dmax, abs(dz[a]))
        pred = -(slope + 0.5 * quad)
        if pred <= opt[O_TOL_REL] * cost + opt[O_TOL_ABS] or dmax <= opt[O_STEP_TOL]:
            status = STATUS_CONVERGED
            break
        if slope >= 0.0:  # no descent direction (a QP capped before optimality)
            status = STATUS_FAILED
            break
        alpha = 1.0
        accepted = False
        c_try = cost
        for _ls in range(12):
            for a in range(n):
                j = a % 4
                vt[a] = min(max(v[a] + alpha * dz[a] * sig[j], lim[0, j]), lim[1, j])
            _dual_rollout(p, x0, vt, tc, tp, ref, xs_t, yt_t, yx_t, gt_t, gx_t, db)
            c_try = _residuals(vt, yt_t, yx_t, tc, tp, uprev, ref, w, sig, r)
            if math.isfinite(c_try) and c_try <= cost + 1e-4 * alpha * slope:
                accepted = True
                break
            alpha *= 0.5
            cuts += 1
        if not accepted:
            # restore r at v; a kink of the COM (rate limit, choking) can stop the descent
            _residuals(v, yt, yx, tc, tp, uprev, ref, w, sig, r)
            if pred <= 1e3 * (opt[O_TOL_REL] * cost + opt[O_TOL_ABS]):
                status = STATUS_CONVERGED
            else:
                status = STATUS_FAILED
            break
        for a in range(n):
            step[a] = (vt[a] - v[a]) / sig[a % 4]
            v[a] = vt[a]
            for k in range(n_nl):
                jr_prev[k, a] = jr[k, a]
        have_prev = True
        for k in range(tp):
            yt[k] = yt_t[k]
            yx[k] = yx_t[k]
            for a in range(n):
                gt[k, a] = gt_t[k, a]
                gx[k, a] = gx_t[k, a]
            for q in range(6):
                xs[k + 1, q] = xs_t[k + 1, q]
        reduction = cost - c_try
        cost = c_try
        longest = max(longest, float(_now_ns() - t_it))
        if alpha * dmax <= opt[O_STEP_TOL] or (
                alpha == 1.0 and reduction <= opt[O_TOL_REDUCTION] * cost + opt[O_TOL_ABS]):
            status = STATUS_CONVERGED
            break
        if it == max_iter:
            status = STATUS_MAX_ITER
    elapsed = float(_now_ns() - t_start)
    if status == STATUS_MAX_ITER and elapsed > budget:
        status = STATUS_OVER_BUDGET
    info[I_STATUS] = status
    info[I_ITER] = it
    info[I_COST] = cost
    info[I_NS] = elapsed
    info[I_QP_ITER] = qp_total
    info[I_LS_CUTS] = cuts
    return status


@njit(cache=True, error_model="numpy")
def _spark_saddle(v, yt, ref, lim, tc, tp):
    """True when a move's spark is at its upper bound while the predicted torque reaches the
    demand somewhere in the horizon (within 0.5 N m): a cycle where torque may have to be cut,
    so the retarded side of the MBT saddle is worth a second solve. Measured on 60 sampled
    problems with the spark cap: misses above 1 % of IPOPT's cost 4 → 0 (probing only when the
    mean predicted torque exceeded the demand left 2)."""
    at_cap = False
    for m in range(tc):
        if v[4 * m + 3] >= lim[1, 3] - 0.5:
            at_cap = True
    y_max = yt[0]
    d_min = ref[0, R_TQ]
    for k in range(1, tp):
        y_max = max(y_max, yt[k])
        d_min = min(d_min, ref[k, R_TQ])
    return at_cap and y_max > d_min - 0.5


@njit(cache=True, error_model="numpy")
def _solve_problem(p, x0, u_prev, tq, xres, uref, cmv, tload, ndyno, accel, tc, tp, cfg_lim,
                   cfg_w, cfg_s, sig, opt, initial, mode, last, out):
    """One solve of :meth:`NmpcSolver.solve` in one compiled call: the problem's arrays
    (:func:`_setup`), the start candidates (``mode`` cold / warm from ``last`` / the single
    start ``initial``), the SQP, and the second run from the retarded spark where the first
    ended at the MBT saddle (:func:`_spark_saddle`; not with ``initial``). Writes ``out``
    (layout at :data:`O_INFO`) and, when the result is usable, its moves into ``last``.
    The wall time in info counts from this function's entry; the time budget bounds both
    runs together."""
    t0 = _now_ns()
    n = 4 * tc
    ref = np.empty((tp, N_REF))
    w = np.empty(10)
    lim = np.empty((3, 4))
    uprev = np.empty(4)
    _setup(x0, u_prev, tq, xres, uref, cmv, tload, ndyno, accel, tp, cfg_lim, cfg_w, cfg_s,
           ref, w, lim, uprev)
    starts = np.empty((3, n))
    if mode == MODE_INITIAL:
        for i in range(n):
            starts[0, i] = initial[i]
        n_starts = 1
    else:
        n_starts = _candidates(uref, tc, last, mode == MODE_WARM, cfg_s[S_RETARD],
                               cfg_lim[0, 3], starts)
    wk = _workspace(tc, tp)
    v = np.empty(n)
    v_start = np.empty(n)
    xs = np.empty((tp + 1, 6))
    yt = np.empty(tp)
    yx = np.empty(tp)
    info = np.zeros(N_INFO)
    # the first run's result while the second runs
    v1 = np.empty(n)
    vs1 = np.empty(n)
    xs1 = np.empty((tp + 1, 6))
    yt1 = np.empty(tp)
    yx1 = np.empty(tp)
    info1 = np.zeros(N_INFO)
    first = 0
    for run in range(2):  # one call site of _sqp: one compiled copy of it
        if run == 1:
            if mode == MODE_INITIAL or info[I_STATUS] > STATUS_MAX_ITER or \
                    info[I_COST] <= cfg_s[S_SADDLE_COST] or \
                    not _spark_saddle(v, yt, ref, lim, tc, tp):
                break
            # the solution sits at the spark cap while the torque must fall: the SQP stopped
            # at the MBT saddle (see NmpcSolver.start_candidates); run again from the
            # retarded start (the last candidate) within what is left of the budget, keep
            # the lower cost
            v1[:] = v
            vs1[:] = v_start
            xs1[:, :] = xs
            yt1[:] = yt
            yx1[:] = yx
            info1[:] = info
            first = n_starts - 1
        _sqp(p, x0, uprev, starts, first, n_starts, tc, tp, ref, w, sig, lim, opt, t0, wk, v,
             v_start, xs, yt, yx, info)
        if run == 1:
            for i in (I_ITER, I_QP_ITER, I_LS_CUTS):  # the work of both runs
                info[i] += info1[i]
                info1[i] = info[i]
            if info[I_STATUS] <= STATUS_MAX_ITER and info[I_COST] < info1[I_COST]:
                info[I_COST0] = info1[I_COST0]
            else:
                v[:] = v1
                v_start[:] = vs1
                xs[:, :] = xs1
                yt[:] = yt1
                yx[:] = yx1
                info[:] = info1
    info[I_NS] = float(_now_ns() - t0)
    # outputs
    for i in range(N_INFO):
        out[O_INFO + i] = info[i]
    o = O_U
    for j in range(4):
        out[o + j] = v[j]
    o += 4
    for i in range(n):
        out[o + i] = v[i]
        out[o + n + i] = v_start[i]
    o += 2 * n
    for k in range(tp + 1):
        for q in range(6):
            out[o + 6 * k + q] = xs[k, q]
    o += 6 * (tp + 1)
    for k in range(tp):
        out[o + k] = yt[k]
        out[o + tp + k] = yx[k]
    if info[I_STATUS] <= STATUS_MAX_ITER:
        for i in range(n):
            last[i] = v[i]


@njit(cache=True, error_model="numpy")
def _cost_at(p, x0, uprev, v, tc, tp, ref, w, sig, xs, yt, yx):
    """J at the moves v (no projection) and the prediction behind it."""
    u = np.zeros(7)
    y = np.zeros(_com.N_Y)
    act = np.zeros(4)
    mean = np.zeros(5)
    work = np.zeros(_com.WORK_SIZE)
    r = np.zeros(2 * tp + 4 * tp + 4 * tc)
    _rollout(p, x0, v, tc, tp, ref, xs, yt, yx, u, y, act, mean, work)
    return _residuals(v, yt, yx, tc, tp, uprev, ref, w, sig, r)


@njit(cache=True, error_model="numpy")
def _jacobian_at(p, x0, v, tc, tp, ref, gt, gx, xs, yt, yx):
    _dual_rollout(p, x0, v, tc, tp, ref, xs, yt, yx, gt, gx, _dual_buffers())


# ============================================================== the public solver
def nmpc_parameters(com, load=None, sections=None) -> np.ndarray:
    """The COM parameter vector of a load (:meth:`ControlOrientedModel.parameters`) with
    the bsfc and NOx networks pointed at a one-neuron dummy block: torque and residual
    fraction unchanged bit for bit, two network passes per cycle saved (the NMPC cost needs
    neither; its predicted bsfc reads 1 g/kWh and NOx 1·fuel/δ)."""
    p = np.asarray(com.parameters(load, sections), dtype=float)
    dummy = np.concatenate(([6.0, 1.0, 1.0], np.zeros(6), np.ones(6), [0.0, 1.0],
                            np.zeros(6 + 1 + 1 + 1 + 1 + 1)))
    out = np.concatenate([p, dummy])
    out[_com.P_NET_BSFC] = p.size
    out[_com.P_NET_NOX] = p.size
    return out


SADDLE_PROBE_MIN_COST = 1e-3
"""The second run (from the retarded spark) is tried only above this cost J (about a 2 %
torque error over the horizon): near a set point the first run's solution is kept."""
COM_SOURCE_SHA256 = "944e326d1678c692d1adcec9f90795cb319eb844d4436a82861431d8c8cc95c3"
"""SHA-256 of control/com.py this module was last checked against. The compiled solver
inlines the COM's cycle map from com.py's code objects, but numba's ``cache=True`` keys the
cache of these functions on this file only: after an edit of com.py alone the cached solver
would keep the old cycle map. tests/control/test_nmpc.py fails until this hash is updated,
and updating it (an edit of this file) invalidates the stale cache."""
RETARD_START_DEG = 15.0
"""Spark retard [deg] of the third start candidate (:meth:`NmpcSolver.start_candidates`)."""


def _config_arrays(config: NmpcConfig):
    """The per-configuration inputs of the compiled solver: cfg_lim (3, 4) = lower, upper,
    rate [deg/s]; cfg_w (2, 10) = the accel and decel weight vectors; cfg_s (N_CFG_S) = the
    scale floors, the spark band (NaN: none), the retard of the third start candidate, the
    saddle probe's cost threshold; sigma (4)."""
    cfg_lim = np.array([config.lower, config.upper, config.rate_limit_per_s], dtype=float)
    cfg_w = np.array([config.accel.vector(), config.decel.vector()])
    cfg_s = np.full(N_CFG_S, np.nan)
    cfg_s[S_TQ_MIN] = config.torque_scale_min_nm
    cfg_s[S_XRES_MIN] = config.residual_scale_min
    if config.spark_advance_max_deg is not None:
        cfg_s[S_SPARK_ADV] = config.spark_advance_max_deg
    if config.spark_retard_max_deg is not None:
        cfg_s[S_SPARK_RET] = config.spark_retard_max_deg
    cfg_s[S_RETARD] = RETARD_START_DEG
    cfg_s[S_SADDLE_COST] = SADDLE_PROBE_MIN_COST
    return cfg_lim, cfg_w, cfg_s, config.scales()


class NmpcSolver:
    """Our real-time solver of the NMPC problem (module docstring) on a COM and a load.

    Parameters
    ----------
    com : ControlOrientedModel
        The prediction model (e.g. :func:`enginecal.control.com.load_com`).
    config : NmpcConfig, optional
        Horizons, bounds, weights, solver limits (defaults documented there).
    load, sections :
        The load of the prediction model (:meth:`ControlOrientedModel.parameters`; default
        the dynamometer).

    :meth:`solve` keeps its last moves and starts the next solve from them shifted by one
    cycle (``warm_start=True``); :meth:`reset` forgets them. One solve is one compiled call
    (problem set-up, start candidates, SQP, the saddle's second run): the Python side only
    passes the problem's arrays and wraps the result. Solutions are checked against
    CasADi + IPOPT on the same problems (:class:`enginecal.control.nmpc_reference.
    IpoptReference`) in tests/control/test_nmpc.py and benchmarks/bench_nmpc.py.

    Examples
    --------
    >>> import enginecal as ec
    >>> from enginecal.control.nmpc import NmpcConfig, NmpcProblem, NmpcSolver
    >>> com = ec.load_com()
    >>> solver = NmpcSolver(com, NmpcConfig())
    >>> x0 = com.steady_state(2000.0, 15.0, 115.0, 111.0, 30.0)
    >>> prob = NmpcProblem.build(solver.config, x0, [15.0, 115.0, 111.0, 30.0],
    ...                          torque_demand_nm=90.0, residual_ref=0.12,
    ...                          u_ref=[20.0, 115.0, 111.0, 30.0])  # doctest: +SKIP
    >>> res = solver.solve(prob)  # doctest: +SKIP
    >>> res.status, res.u.shape  # doctest: +SKIP
    ('converged', (4,))
    """

    def __init__(self, com, config: NmpcConfig | None = None, load=None, sections=None):
        self.com = com
        self.config = config if config is not None else NmpcConfig()
        self.p = nmpc_parameters(com, load, sections)
        self._opt = self.config.options()
        self._tc = self.config.control_horizon
        self._tp = self.config.prediction_horizon
        self._cfg = _config_arrays(self.config)
        n = self._tc * N_D
        self._last = np.zeros(n)  # the last usable moves (valid while _has_last)
        self._has_last = False
        self._no_initial = np.zeros(n)
        o = O_U + N_D
        tp = self._tp
        self._slices = (slice(o, o + n), slice(o + n, o + 2 * n),
                        slice(o + 2 * n, o + 2 * n + 6 * (tp + 1)),
                        slice(o + 2 * n + 6 * (tp + 1), o + 2 * n + 6 * (tp + 1) + tp),
                        slice(o + 2 * n + 6 * (tp + 1) + tp, o + 2 * n + 6 * (tp + 1) + 2 * tp))
        self._out_size = _out_size(self._tc, tp)

    def reset(self) -> None:
        """Forget the last solution (the next solve starts from the feed-forward)."""
        self._has_last = False

    def initial_guess(self, problem: NmpcProblem, warm_start: bool = True) -> np.ndarray:
        """The first start candidate (Tc·4,): the last solution shifted by one move (the
        last move repeated) when there is one and ``warm_start``, else the feed-forward
        reference of each move's first cycle."""
        return self.start_candidates(problem, warm_start)[0]

    def start_candidates(self, problem: NmpcProblem, warm_start: bool = True) -> np.ndarray:
        """Start candidates (rows of Tc·4): the shifted last solution (if ``warm_start``
        and there is one), the feed-forward reference, and the feed-forward with the spark
        retarded by :data:`RETARD_START_DEG` (not below ``lower``). The compiled solver
        projects each onto the constraints and starts from the one of lowest cost (one
        forward-mode pass each, ~9 µs for Tp 3, which is also the first Jacobian): after a
        demand step the new feed-forward is often the better start.

        The retarded candidate: at the map's spark (near MBT) the torque's slope in spark is
        about zero, so a Gauss–Newton step never leaves it when the torque must fall (a
        saddle of the cost, not a minimum: the spark cap of ``spark_advance_max_deg`` closes
        the over-advanced side); from the retarded side the SQP reaches the retard minimum
        IPOPT finds."""
        self._check(problem)
        rows = np.zeros((3, self._tc * N_D))
        cnt = _candidates(problem.u_ref, self._tc, self._last, warm_start and self._has_last,
                          RETARD_START_DEG, float(self.config.lower[3]), rows)
        return rows[:cnt]

    def _check(self, problem: NmpcProblem) -> None:
        tp = self._tp
        if problem.torque_demand_nm.shape != (tp,) or problem.u_ref.shape != (tp, N_D):
            raise bad("problem", f"horizon {problem.torque_demand_nm.shape[0]}",
                      f"built for prediction_horizon {tp}")

    def solve(self, problem: NmpcProblem, warm_start: bool = True,
              initial: np.ndarray | None = None) -> NmpcResult:
        """Solve one OCP; ``initial`` (Tc, 4) overrides the start candidates (a single
        start, as given to the IPOPT reference, and no second run)."""
        tc, tp = self._tc, self._tp
        self._check(problem)
        if initial is None:
            start = self._no_initial
            mode = MODE_WARM if warm_start and self._has_last else MODE_COLD
        else:
            start = np.asarray(initial, dtype=float).reshape(-1)
            if start.shape != (tc * N_D,) or not np.all(np.isfinite(start)):
                raise bad("initial", f"shape {np.shape(initial)}",
                          f"({tc}, 4) finite commands")
            start = np.ascontiguousarray(start)
            mode = MODE_INITIAL
        out = np.empty(self._out_size)
        cfg_lim, cfg_w, cfg_s, sig = self._cfg
        pr = problem
        _solve_problem(self.p, pr.x0, pr.u_prev, pr.torque_demand_nm, pr.residual_ref,
                       pr.u_ref, pr.cmv_cmd, pr.load_torque_nm, pr.dyno_rpm, pr.accelerating,
                       tc, tp, cfg_lim, cfg_w, cfg_s, sig, self._opt, start, mode, self._last,
                       out)
        code = int(out[I_STATUS])
        if code <= STATUS_MAX_ITER:
            self._has_last = True
        s_mv, s_st, s_xs, s_yt, s_yx = self._slices
        return NmpcResult(u=out[O_U:O_U + N_D], moves=out[s_mv].reshape(tc, N_D),
                          status=STATUS_NAMES[code], cost=float(out[I_COST]),
                          cost_start=float(out[I_COST0]), iterations=int(out[I_ITER]),
                          qp_iterations=int(out[I_QP_ITER]),
                          line_search_cuts=int(out[I_LS_CUTS]),
                          solve_time_s=float(out[I_NS]) * 1e-9, torque_nm=out[s_yt],
                          residual=out[s_yx], states=out[s_xs].reshape(tp + 1, _com.N_X),
                          start=out[s_st].reshape(tc, N_D))

    def cost(self, problem: NmpcProblem, moves) -> float:
        """J at the given moves (Tc, 4), as defined in the module docstring."""
        c = self.config
        tc, tp = c.control_horizon, c.prediction_horizon
        x0, uprev, ref, w, sig, _lim = problem.arrays(c)
        v = np.asarray(moves, dtype=float).reshape(-1)
        if v.shape != (tc * N_D,):
            raise bad("moves", f"shape {np.shape(moves)}", f"({tc}, 4)")
        xs = np.zeros((tp + 1, _com.N_X))
        return float(_cost_at(self.p, x0, uprev, np.ascontiguousarray(v), tc, tp, ref, w,
                              sig, xs, np.zeros(tp), np.zeros(tp)))

    def output_jacobian(self, problem: NmpcProblem, moves) -> tuple[np.ndarray, np.ndarray]:
        """d torque_k / dv and d x_res,k / dv, each (Tp, 4·Tc) [N m/deg, 1/deg], by the
        forward-mode (dual-number) form of the cycle map, exact to rounding."""
        c = self.config
        tc, tp = c.control_horizon, c.prediction_horizon
        x0, _u, ref, _w, _s, _l = problem.arrays(c)
        v = np.ascontiguousarray(np.asarray(moves, dtype=float).reshape(-1))
        if v.shape != (tc * N_D,):
            raise bad("moves", f"shape {np.shape(moves)}", f"({tc}, 4)")
        gt = np.zeros((tp, tc * N_D))
        gx = np.zeros((tp, tc * N_D))
        _jacobian_at(self.p, x0, v, tc, tp, ref, gt, gx, np.zeros((tp + 1, _com.N_X)),
                     np.zeros(tp), np.zeros(tp))
        return gt, gx

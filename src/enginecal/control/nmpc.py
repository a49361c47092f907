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
  rows for the input deviations and moves; the Hessian model is 2 JᵣᵀJᵣ, the gradient 2 Jᵣᵀr
  exact;
* the Jacobian of the predicted torque and residual with respect to v is exact to rounding:
  complex-step differentiation through the COM's one cycle-map definition
  (:func:`enginecal.control.com._cycle_map`), instantiated a third time from the same code
  objects with complex arithmetic (exp, log, sqrt, tanh to first order in the imaginary
  part — exact to rounding for the step 1e-30, one real transcendental each; ``fmin``/
  ``fmax``/``fabs`` and the comparisons ordered by the real part — the complex-step
  convention, registered here for numba's ``complex`` type), one forward sensitivity per
  decision variable seeded at the first
  cycle it acts on and stopped once the seed has left the state (a spark move on the
  dynamometer touches one cycle only); checked against CasADi's algorithmic Jacobian to 1e-9
  in tests/control/test_nmpc.py;
* each step solves the dense strictly convex QP (4·Tc variables, bounds and rate
  constraints) with a dual active-set method (Goldfarb–Idnani: start at the unconstrained
  minimum, add the most violated constraint, drop a constraint whose multiplier would turn
  negative); the step is accepted by an Armijo backtracking on J (all constraints are linear,
  so every iterate is feasible);
* warm start from the shifted last solution (projected onto the constraints of the new
  problem), an iteration cap and a wall-clock budget (a monotonic clock read from inside the
  compiled code); the status says converged / max-iter / failed / over-budget, and the caller
  sends the feed-forward command when it is not usable.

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
from numba import njit
from numba import types as nbtypes
from numba.core import cgutils
from numba.extending import intrinsic, overload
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
CS_H = 1e-30
"""Complex-step size: the derivative is Im f(x + ih)/h, exact to rounding for any tiny h."""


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
    * ``accel``: torque 1, residual 0.1, inputs 0.01, moves 0.01 — torque tracking first (a
      5 % torque error costs as much as a 13° throttle or 6° cam deviation from the
      feed-forward); ``decel``: residual 0.5 — at falling MAP the residual fraction rises and
      combustion stability is the limit (§7.5.1: separate Q, R for both directions);
    * ``spark_advance_max_deg`` 0°: the spark command may not exceed the feed-forward (map)
      spark by more than this — the maps' spark is at or before MBT, so spark is the fast
      torque-*reduction* actuator (retard); without the bound the solver cut torque by
      over-advancing past MBT (the other side of the torque's maximum in spark), which raised
      the NOx peak of the 1500 rpm torque step fourfold over the feed-forward's (0.153
      against 0.039 g/s; with the bound 0.044 g/s; 2° of margin gave 0.053); None: only
      ``upper``;
    * ``spark_retard_max_deg`` 10°: nor fall below it by more than this — the torque reserve
      of spark retard, as ECUs bound it for combustion stability and exhaust temperature: on
      the engine a 25° retard at 1500 rpm and 50 N m (blocked CMV, 26–35 % residual) gave
      partial burns and a torque 40 % below the COM's prediction (the COM, trained on
      settled runs, does not know them); None: only ``lower``;
    * ``secant`` on: the structured SR1 model of the residual curvature (Gauss–Newton alone
      crawls where the torque error is large and the spark near MBT);
    * ``max_iter`` 8, ``time_budget_s`` 2 ms: the worst case stays below 2 ms per cycle (a
      cycle is 20 ms at 6000 rpm), the issue's bound; ``tol_rel`` 1e-8 on the QP's predicted
      decrease relative to J, ``step_tol`` 1e-6 on the scaled step.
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
    decel: NmpcWeights = Field(default_factory=lambda: NmpcWeights(residual=0.5))
    max_iter: int = Field(8, ge=1, le=100, description="SQP iteration cap per run (a solve "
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
        10.0, ge=0.0, le=50.0, description="spark command ≥ feed-forward spark − this [deg]")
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
        sigma (4), lim (3, 4) = lower, upper, Δ per cycle)."""
        tp = config.prediction_horizon
        if self.torque_demand_nm.shape != (tp,):
            raise bad("problem", f"horizon {self.torque_demand_nm.shape[0]}",
                      f"built for prediction_horizon {tp}")
        ref = np.zeros((tp, N_REF))
        ref[:, R_TQ] = self.torque_demand_nm
        ref[:, R_XRES] = self.residual_ref
        ref[:, R_U0:R_U3 + 1] = self.u_ref
        ref[:, R_CMV] = self.cmv_cmd
        ref[:, R_TLOAD] = self.load_torque_nm
        ref[:, R_NDYNO] = self.dyno_rpm
        ref[:, R_STQ] = np.maximum(np.abs(self.torque_demand_nm), config.torque_scale_min_nm)
        ref[:, R_SXRES] = np.maximum(self.residual_ref, config.residual_scale_min)
        lim = np.zeros((3, N_D))
        lim[0] = config.lower
        lim[1] = config.upper
        if config.spark_advance_max_deg is not None:  # spark retards from the map, never
            s_max = float(np.min(self.u_ref[:, 3])) + config.spark_advance_max_deg  # past MBT
            lim[1, 3] = max(min(lim[1, 3], s_max), lim[0, 3] + 1e-6)
        if config.spark_retard_max_deg is not None:
            s_min = float(np.max(self.u_ref[:, 3])) - config.spark_retard_max_deg
            lim[0, 3] = min(max(lim[0, 3], s_min), lim[1, 3] - 1e-6)
        lim[2] = np.array(config.rate_limit_per_s) * 120.0 / self.x0[5]
        u_prev = np.clip(self.u_prev, lim[0], lim[1])
        return (self.x0, u_prev, ref, self.weights(config).vector(), config.scales(), lim)


@dataclass(frozen=True)
class NmpcResult:
    """One solve: ``u`` the commands to apply now (the first move) [deg]; ``moves`` (Tc, 4);
    ``status`` (:data:`STATUS_NAMES`); ``cost`` J at ``moves`` and ``cost_start`` J at the
    start point; ``iterations`` SQP iterations, ``qp_iterations`` active-set changes in all,
    ``line_search_cuts`` step halvings in all, ``solve_time_s`` wall time of the compiled
    solve [s]; ``torque_nm``, ``residual`` the predicted outputs over Tp, ``states``
    (Tp + 1, 6); ``start`` (Tc, 4) the projected start point the SQP began from."""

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


# ============================================================== the complex-step form
def _register_complex_order():
    """Order numba's complex numbers by their real part in <, <=, >, >= (the complex-step
    convention: a branch or switch is taken as at the real point). Only makes comparisons
    that numba otherwise refuses to type compile; real comparisons are untouched."""
    impls = {operator.gt: lambda a, b: a.real > b.real,
             operator.ge: lambda a, b: a.real >= b.real,
             operator.lt: lambda a, b: a.real < b.real,
             operator.le: lambda a, b: a.real <= b.real}
    for op, fn in impls.items():
        def make(fn):
            def ov(a, b):
                if isinstance(a, nbtypes.Complex) or isinstance(b, nbtypes.Complex):
                    return fn
                return None
            return ov
        overload(op)(make(fn))


_register_complex_order()


@njit(cache=True)
def _cfmax(a, b):
    """max by real part (complex step): the derivative of the larger branch."""
    return a if a.real >= b.real else b


@njit(cache=True)
def _cfmin(a, b):
    return a if a.real <= b.real else b


@njit(cache=True)
def _cfabs(a):
    return a if a.real >= 0.0 else -a


@njit(cache=True, error_model="numpy")
def _cexp(z):
    """exp of a complex-step number a + ib (|b| ≪ 1): e^a (1 + ib), exact to rounding
    (cos b = 1 and sin b = b in double precision for |b| < 1e-8; the steps here carry
    b ≈ 1e-30·derivative) with one real exp instead of exp, sin and cos."""
    e = math.exp(z.real)
    return complex(e, e * z.imag)


@njit(cache=True, error_model="numpy")
def _clog(z):
    """log(a + ib) = log a + ib/a for a > 0 and |b| ≪ a (the complex-step first order)."""
    return complex(math.log(z.real), z.imag / z.real)


@njit(cache=True, error_model="numpy")
def _csqrt(z):
    """sqrt(a + ib) = √a + ib/(2√a) for a > 0 and |b| ≪ a."""
    r = math.sqrt(z.real)
    return complex(r, 0.5 * z.imag / r)


@njit(cache=True, error_model="numpy")
def _ctanh(z):
    """tanh(a + ib) = t + ib(1 − t²), t = tanh a by the COM's 1 − 2/(e^{2a} + 1) (so the
    real part is the real form's, bit for bit)."""
    t = 1.0 - 2.0 / (math.exp(2.0 * z.real) + 1.0)
    return complex(t, z.imag * (1.0 - t * t))


def _complex_forms():
    """The COM's definition (:data:`enginecal.control.com._DEFINITION`) compiled a third
    time, from the same code objects, for complex arguments."""
    consts = {k: v for k, v in vars(_com).items()
              if k.startswith("P_") or k in ("LOAD_DYNO", "SDIRK_GAMMA", "PR_LIN")}
    g = {"math": math, "sqrt": _csqrt, "exp": _cexp, "log": _clog,
         "fmin": _cfmin, "fmax": _cfmax, "fabs": _cfabs, "tanh": _ctanh, **consts}
    compiled = {}
    for f in _com._DEFINITION:
        if f is _com._tanh_by_exp:
            continue  # the networks' tanh is _ctanh (the same function, first order)
        fn = types.FunctionType(f.__code__, g, f.__name__, f.__defaults__)
        fn.__module__ = _com.__name__
        fn.__qualname__ = f"_nmpc_complex{f.__name__}"
        compiled[f.__name__] = njit(cache=True, error_model="numpy")(fn)
        g[f.__name__] = compiled[f.__name__]
    return compiled


_COMPLEX = _complex_forms()
_cycle_c = _COMPLEX["_cycle_map"]
_cycle_r = _com._NUMBA["_cycle_map"]


@intrinsic
def _monotonic_ns(typingctx):
    """CLOCK_MONOTONIC in ns from compiled code (libc ``clock_gettime``, resolved by name,
    so the caller stays cacheable)."""
    sig = nbtypes.int64()

    def codegen(context, builder, signature, args):
        from llvmlite import ir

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
def _output_jacobian(p, xs, v, tc, tp, ref, gt, gx, cx, cxn, cu, cy, cact, cmean, cwork):
    """d(torque_k)/dv and d(x_res,k)/dv (Tp × 4Tc) by complex step through the COM.

    One forward sensitivity per decision variable v_i (move m, channel j): the complex
    cycle map from the predicted (real) state of cycle m with Im u = h on the seeded input,
    cycle after cycle while the seed is applied or still in the state."""
    n = 4 * tc
    for k in range(tp):
        for i in range(n):
            gt[k, i] = 0.0
            gx[k, i] = 0.0
    for i in range(n):
        m = i // 4
        j = i % 4
        for q in range(6):
            cx[q] = xs[m, q]
        for k in range(m, tp):
            mk = min(k, tc - 1)
            seeded = mk == m
            if not seeded:
                live = False
                for q in range(6):
                    if cx[q].imag != 0.0:
                        live = True
                if not live:
                    break
            for q in range(4):
                cu[q] = v[mk * 4 + q]
            if seeded:
                cu[j] = v[mk * 4 + j] + 1j * CS_H
            cu[4] = ref[k, 6]
            cu[5] = ref[k, 7]
            cu[6] = ref[k, 8]
            _cycle_c(p, cx, cu, cxn, cy, cact, cmean, cwork)
            gt[k, i] = cy[0].imag / CS_H
            gx[k, i] = cy[2].imag / CS_H
            for q in range(6):
                cx[q] = cxn[q]


@njit(cache=True, error_model="numpy")
def _residual_jacobian(gt, gx, tc, tp, w, ref, sig, jr):
    """Jacobian of the residual vector with respect to the scaled variables z = v/σ."""
    n = 4 * tc
    jr[:, :] = 0.0
    sq_t = math.sqrt(w[0])
    sq_x = math.sqrt(w[1])
    for k in range(tp):
        for i in range(n):
            s = sig[i % 4]
            jr[k, i] = sq_t * gt[k, i] / ref[k, 9] * s
            jr[tp + k, i] = sq_x * gx[k, i] / ref[k, 10] * s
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
def qp_dual_active_set(h, g, cmat, b, nc, x, max_iter):
    """min ½ xᵀHx + gᵀx subject to C x ≥ b (rows 0..nc−1), H positive definite.

    Goldfarb–Idnani dual active-set method: start at the unconstrained minimum −H⁻¹g, add the
    most violated constraint, moving primal and dual along the directions z = (H⁻¹ −
    H⁻¹N(NᵀH⁻¹N)⁻¹NᵀH⁻¹) n_p and r = (NᵀH⁻¹N)⁻¹NᵀH⁻¹ n_p (computed afresh from the
    Cholesky factor of H for the active normals N: at most 4·Tc of them), dropping a
    constraint whose multiplier reaches zero. The active normals stay linearly independent.

    Returns (status, changes): status 0 optimal, 1 infeasible, 2 the cap ``max_iter`` of
    active-set changes reached (x is then the last dual iterate), 3 H not positive definite.
    Checked against a brute-force KKT enumeration in tests/control/test_nmpc.py.
    """
    n = g.size
    ell = np.zeros((n, n))
    if not _cholesky(h, ell, n):
        return 3, 0
    tmp = np.zeros(n)
    neg = np.empty(n)
    for i in range(n):
        neg[i] = -g[i]
    _fwd(ell, neg, tmp, n)
    _bwd(ell, tmp, x, n)
    active = np.zeros(n, dtype=np.int64)
    lam = np.zeros(n)
    is_active = np.zeros(nc, dtype=np.bool_)
    mm = np.zeros((n, n))  # columns: L⁻¹ n_a of the active constraints
    gram = np.zeros((n, n))
    gl = np.zeros((n, n))
    w = np.zeros(n)
    col = np.zeros(n)
    rhs = np.zeros(n)
    r = np.zeros(n)
    z = np.zeros(n)
    resid = np.zeros(n)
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


# ============================================================== the SQP
@njit(cache=True, error_model="numpy")
def _secant_update(smat, jr, jr_prev, r, step, ysec, ws, n, nr):
    """Structured secant update of S ≈ Σ r_i ∇²r_i (the curvature Gauss–Newton drops): with
    the last step s and y# = (J⁺ − J)ᵀ r⁺, S is first sized by min(1, |sᵀy#|/|sᵀSs|)
    (NL2SOL) and then updated by SR1 so that S s = y#; skipped when SR1's denominator is
    tiny. Exact for quadratic residual curvature along the steps taken."""
    ss = 0.0
    for a in range(n):
        s = 0.0
        for k in range(nr):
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


@njit(cache=True, error_model="numpy")
def _solve(p, x0, uprev, starts, tc, tp, ref, w, sig, lim, opt, v, v_start, xs, yt, yx,
           info):
    """Gauss–Newton SQP from the best of the start candidates ``starts`` (rows, each
    projected onto the constraints; the one of lowest J is taken, into v_start): the moves
    into v,
    predicted states/outputs into xs, yt, yx, and info = [status, iterations, J, J at start,
    wall ns, QP changes, step cuts]."""
    t_start = _now_ns()
    secant = opt[6] > 0.0
    n = 4 * tc
    nr = 2 * tp + 4 * tp + 4 * tc
    max_iter = int(opt[0])
    budget = opt[1]
    # workspaces
    u = np.zeros(7)
    y = np.zeros(_com.N_Y)
    act = np.zeros(4)
    mean = np.zeros(5)
    work = np.zeros(_com.WORK_SIZE)
    cx = np.zeros(6, dtype=np.complex128)
    cxn = np.zeros(6, dtype=np.complex128)
    cu = np.zeros(7, dtype=np.complex128)
    cy = np.zeros(_com.N_Y, dtype=np.complex128)
    cact = np.zeros(4, dtype=np.complex128)
    cmean = np.zeros(5, dtype=np.complex128)
    cwork = np.zeros(_com.WORK_SIZE, dtype=np.complex128)
    r = np.zeros(nr)
    jr = np.zeros((nr, n))
    gt = np.zeros((tp, n))
    gx = np.zeros((tp, n))
    hz = np.zeros((n, n))
    gz = np.zeros(n)
    nc_max = 2 * n + 8 * (tc - 1)
    cmat = np.zeros((nc_max, n))
    b = np.zeros(nc_max)
    dz = np.zeros(n)
    vt = np.zeros(n)
    xs_t = np.zeros((tp + 1, 6))
    yt_t = np.zeros(tp)
    yx_t = np.zeros(tp)
    # structured secant model of the residual curvature Σ r_i ∇²r_i (NL2SOL's idea, SR1)
    smat = np.zeros((n, n))
    jr_prev = np.zeros((nr, n))
    step = np.zeros(n)
    ysec = np.zeros(n)
    ws = np.zeros(n)
    ell = np.zeros((n, n))
    have_prev = False
    cost = np.inf
    for c in range(starts.shape[0]):
        for i in range(n):
            vt[i] = starts[c, i]
        _project(vt, tc, uprev, lim)
        _rollout(p, x0, vt, tc, tp, ref, xs_t, yt_t, yx_t, u, y, act, mean, work)
        c_try = _residuals(vt, yt_t, yx_t, tc, tp, uprev, ref, w, sig, r)
        if c_try < cost or c == 0:
            cost = c_try
            for i in range(n):
                v[i] = vt[i]
    for i in range(n):
        v_start[i] = v[i]
    _rollout(p, x0, v, tc, tp, ref, xs, yt, yx, u, y, act, mean, work)
    cost = _residuals(v, yt, yx, tc, tp, uprev, ref, w, sig, r)
    info[3] = cost
    status = 1
    it = 0
    qp_total = 0
    cuts = 0
    longest = 0.0
    while it < max_iter:
        t_it = _now_ns()
        if t_it - t_start + longest > budget:
            status = 3
            break
        if not math.isfinite(cost):
            status = 2
            break
        _output_jacobian(p, xs, v, tc, tp, ref, gt, gx, cx, cxn, cu, cy, cact, cmean, cwork)
        _residual_jacobian(gt, gx, tc, tp, w, ref, sig, jr)
        if have_prev and secant:
            _secant_update(smat, jr, jr_prev, r, step, ysec, ws, n, nr)
        for a in range(n):
            s = 0.0
            for k in range(nr):
                s += jr[k, a] * r[k]
            gz[a] = 2.0 * s
            for c in range(a + 1):
                s = 0.0
                for k in range(nr):
                    s += jr[k, a] * jr[k, c]
                hz[a, c] = 2.0 * (s + smat[a, c])
                hz[c, a] = hz[a, c]
            hz[a, a] += 1e-12
        if secant and not _cholesky(hz, ell, n):
            # the secant curvature made the model indefinite: Gauss–Newton for this step
            for a in range(n):
                for c in range(n):
                    hz[a, c] -= 2.0 * smat[a, c]
                    smat[a, c] = 0.0
        nc = _constraints(v, tc, uprev, lim, sig, cmat, b)
        qs, qn = qp_dual_active_set(hz, gz, cmat, b, nc, dz, int(opt[5]))
        qp_total += qn
        it += 1
        if qs == 1 or qs == 3:
            status = 2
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
        if pred <= opt[2] * cost + opt[3] or dmax <= opt[4]:
            status = 0
            break
        if slope >= 0.0:  # no descent direction (a QP capped before optimality)
            status = 2
            break
        alpha = 1.0
        accepted = False
        for _ls in range(12):
            for a in range(n):
                vt[a] = v[a] + alpha * dz[a] * sig[a % 4]
                j = a % 4
                vt[a] = min(max(vt[a], lim[0, j]), lim[1, j])
            _rollout(p, x0, vt, tc, tp, ref, xs_t, yt_t, yx_t, u, y, act, mean, work)
            c_try = _residuals(vt, yt_t, yx_t, tc, tp, uprev, ref, w, sig, r)
            if math.isfinite(c_try) and c_try <= cost + 1e-4 * alpha * slope:
                accepted = True
                break
            alpha *= 0.5
            cuts += 1
        if not accepted:
            # restore r at v; a kink of the COM (rate limit, choking) can stop the descent
            _residuals(v, yt, yx, tc, tp, uprev, ref, w, sig, r)
            status = 0 if pred <= 1e3 * (opt[2] * cost + opt[3]) else 2
            break
        for a in range(n):
            step[a] = (vt[a] - v[a]) / sig[a % 4]
            v[a] = vt[a]
            for k in range(nr):
                jr_prev[k, a] = jr[k, a]
        have_prev = True
        for k in range(tp):
            yt[k] = yt_t[k]
            yx[k] = yx_t[k]
            for q in range(6):
                xs[k + 1, q] = xs_t[k + 1, q]
        reduction = cost - c_try
        cost = c_try
        longest = max(longest, float(_now_ns() - t_it))
        if alpha * dmax <= opt[4] or (alpha == 1.0 and reduction <= opt[7] * cost + opt[3]):
            status = 0
            break
        if it == max_iter:
            status = 1
    elapsed = float(_now_ns() - t_start)
    if status == 1 and elapsed > budget:
        status = 3
    info[0] = status
    info[1] = it
    info[2] = cost
    info[4] = elapsed
    info[5] = qp_total
    info[6] = cuts
    return status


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
def _jacobian_at(p, x0, v, tc, tp, ref, gt, gx):
    u = np.zeros(7)
    y = np.zeros(_com.N_Y)
    act = np.zeros(4)
    mean = np.zeros(5)
    work = np.zeros(_com.WORK_SIZE)
    xs = np.zeros((tp + 1, 6))
    yt = np.zeros(tp)
    yx = np.zeros(tp)
    _rollout(p, x0, v, tc, tp, ref, xs, yt, yx, u, y, act, mean, work)
    cx = np.zeros(6, dtype=np.complex128)
    cxn = np.zeros(6, dtype=np.complex128)
    cu = np.zeros(7, dtype=np.complex128)
    cy = np.zeros(_com.N_Y, dtype=np.complex128)
    _output_jacobian(p, xs, v, tc, tp, ref, gt, gx, cx, cxn, cu, cy,
                     np.zeros(4, dtype=np.complex128), np.zeros(5, dtype=np.complex128),
                     np.zeros(_com.WORK_SIZE, dtype=np.complex128))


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


def _spark_saddle(v, yt, ref, lim, tc) -> bool:
    """True when a move's spark is at its upper bound while the predicted torque reaches the
    demand somewhere in the horizon (within 0.5 N m): a cycle where torque may have to be cut,
    so the retarded side of the MBT saddle is worth a second solve. Measured on 60 sampled
    problems with the spark cap: misses above 1 % of IPOPT's cost 4 → 0 (probing only when the
    mean predicted torque exceeded the demand left 2)."""
    at_cap = any(v[4 * m + 3] >= lim[1, 3] - 0.5 for m in range(tc))
    return bool(at_cap and float(np.max(yt)) > float(np.min(ref[:, R_TQ])) - 0.5)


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
    cycle (``warm_start=True``); :meth:`reset` forgets them. Solutions are checked against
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
        self._last: np.ndarray | None = None
        self._opt = self.config.options()

    def reset(self) -> None:
        """Forget the last solution (the next solve starts from the feed-forward)."""
        self._last = None

    def initial_guess(self, problem: NmpcProblem, warm_start: bool = True) -> np.ndarray:
        """The first start candidate (Tc·4,): the last solution shifted by one move (the
        last move repeated) when there is one and ``warm_start``, else the feed-forward
        reference of each move's first cycle."""
        return self.start_candidates(problem, warm_start)[0]

    def start_candidates(self, problem: NmpcProblem, warm_start: bool = True) -> np.ndarray:
        """Start candidates (rows of Tc·4): the shifted last solution (if ``warm_start``
        and there is one) and the feed-forward reference. The compiled solver projects each
        onto the constraints and starts from the one of lowest cost (a rollout each, ~3 µs
        a cycle): after a demand step the new feed-forward is often the better start."""
        tc = self.config.control_horizon
        rows = []
        if warm_start and self._last is not None:
            last = self._last.reshape(tc, N_D)
            rows.append(np.concatenate([last[1:], last[-1:]]).ravel())
        ff = np.array([problem.u_ref[m] for m in range(tc)])
        rows.append(ff.ravel())
        # the feed-forward with the spark retarded by RETARD_START_DEG: at the map's spark
        # (near MBT) the torque's slope in spark is about zero, so a Gauss–Newton step never
        # leaves it when the torque must fall (a saddle of the cost, not a minimum: the
        # spark cap of ``spark_advance_max_deg`` closes the over-advanced side); from the
        # retarded side the SQP reaches the retard minimum IPOPT finds
        ret = ff.copy()
        ret[:, 3] = np.maximum(ret[:, 3] - RETARD_START_DEG, self.config.lower[3])
        rows.append(ret.ravel())
        return np.array(rows)

    def solve(self, problem: NmpcProblem, warm_start: bool = True,
              initial: np.ndarray | None = None) -> NmpcResult:
        """Solve one OCP; ``initial`` (Tc, 4) overrides the start candidates (a single
        start, as given to the IPOPT reference)."""
        c = self.config
        tc, tp = c.control_horizon, c.prediction_horizon
        x0, uprev, ref, w, sig, lim = problem.arrays(c)
        if initial is None:
            starts = self.start_candidates(problem, warm_start)
        else:
            starts = np.asarray(initial, dtype=float).reshape(1, -1).copy()
        if starts.shape[1] != tc * N_D or not np.all(np.isfinite(starts)):
            raise bad("initial", f"shape {np.shape(initial)}", f"({tc}, 4) finite commands")
        v = np.zeros(tc * N_D)
        v_start = np.zeros(tc * N_D)
        xs = np.zeros((tp + 1, _com.N_X))
        yt = np.zeros(tp)
        yx = np.zeros(tp)
        info = np.zeros(N_INFO)
        _solve(self.p, x0, uprev, starts, tc, tp, ref, w, sig, lim, self._opt, v, v_start, xs,
               yt, yx, info)
        # max_iter caps each SQP run; the time budget bounds both together
        if initial is None and int(info[I_STATUS]) in (0, 1) and info[I_COST] > \
                SADDLE_PROBE_MIN_COST and _spark_saddle(v, yt, ref, lim, tc):
            # the solution sits at the spark cap while the torque must fall: the SQP stopped
            # at the MBT saddle (see start_candidates); solve again from the retarded start
            # with what is left of the budget and keep the lower cost
            opt = self._opt.copy()
            opt[1] = max(opt[1] - info[I_NS], 0.0)
            v2, vs2 = np.zeros_like(v), np.zeros_like(v)
            xs2, yt2, yx2, info2 = (np.zeros_like(xs), np.zeros_like(yt), np.zeros_like(yx),
                                    np.zeros_like(info))
            _solve(self.p, x0, uprev, starts[-1:], tc, tp, ref, w, sig, lim, opt, v2, vs2,
                   xs2, yt2, yx2, info2)
            spent = info[I_NS] + info2[I_NS]
            if int(info2[I_STATUS]) in (0, 1) and info2[I_COST] < info[I_COST]:
                v, v_start, xs, yt, yx = v2, vs2, xs2, yt2, yx2
                info2[I_ITER] += info[I_ITER]
                info2[I_QP_ITER] += info[I_QP_ITER]
                info2[I_COST0] = info[I_COST0]
                info = info2
            info[I_NS] = spent
        status = STATUS_NAMES[int(info[I_STATUS])]
        if status in ("converged", "max-iter"):
            self._last = v.copy()
        moves = v.reshape(tc, N_D)
        return NmpcResult(u=moves[0].copy(), moves=moves.copy(), status=status,
                          cost=float(info[I_COST]), cost_start=float(info[I_COST0]),
                          iterations=int(info[I_ITER]), qp_iterations=int(info[I_QP_ITER]),
                          line_search_cuts=int(info[I_LS_CUTS]),
                          solve_time_s=float(info[I_NS]) * 1e-9, torque_nm=yt, residual=yx,
                          states=xs, start=v_start.reshape(tc, N_D))

    def cost(self, problem: NmpcProblem, moves) -> float:
        """J at the given moves (Tc, 4), as defined in the module docstring."""
        c = self.config
        tc, tp = c.control_horizon, c.prediction_horizon
        x0, uprev, ref, w, sig, _lim = problem.arrays(c)
        v = np.asarray(moves, dtype=float).reshape(-1)
        if v.shape != (tc * N_D,):
            raise bad("moves", f"shape {np.shape(moves)}", f"({tc}, 4)")
        xs = np.zeros((tp + 1, _com.N_X))
        return float(_cost_at(self.p, x0, uprev, v, tc, tp, ref, w, sig, xs, np.zeros(tp),
                              np.zeros(tp)))

    def output_jacobian(self, problem: NmpcProblem, moves) -> tuple[np.ndarray, np.ndarray]:
        """d torque_k / dv and d x_res,k / dv, each (Tp, 4·Tc) [N m/deg, 1/deg], by the
        complex-step form."""
        c = self.config
        tc, tp = c.control_horizon, c.prediction_horizon
        x0, _u, ref, _w, _s, _l = problem.arrays(c)
        v = np.asarray(moves, dtype=float).reshape(-1)
        gt = np.zeros((tp, tc * N_D))
        gx = np.zeros((tp, tc * N_D))
        _jacobian_at(self.p, x0, v, tc, tp, ref, gt, gx)
        return gt, gx

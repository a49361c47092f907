"""Inverse networks of the calibration (dissertation §5.3, Figs. 5-6 to 5-8).

Each network maps the calibration's operating variables ``(rpm, bmep_kpa, icl_atdc, ecl_btdc,
spark_btdc, cmv)`` straight to one response at that load — fuel flow ``fuel_flow_kg_per_h``
[kg/h], manifold pressure ``map_kpa`` [kPa], 10–90 % burn duration ``burn_10_90_deg`` [deg CA]
— so that the optimiser never iterates on the throttle (the BMEP is an input, the throttle
the engine needed for it is implied). They are :class:`enginecal.surrogate.MLPSurrogate`
networks found by the structure search of Fig. 3-6 (Levenberg–Marquardt, h1 = h2 grown until
≥ 95 % of the search's test runs are within ±5 %), then validated on runs held out of the
search altogether (``holdout_fraction``, stratified by CMV): that hold-out is the criterion
reported (the issue's "≥ 95 % of held-out runs within ±5 %"). The search itself judges each
structure on a further 20 % of the calibration runs (other campaigns' rows only train).

Training rows: converged runs of a calibration campaign (plan ``calibration``: fixed spark
0–50° BTDC, load as a fraction of the row's own full load) at the reference ambient, and
optionally other reference-ambient campaigns of the same engine (the sensor campaigns) inside
the calibration domain (5-3) — they add rows, the hold-out is drawn from the calibration
campaign only. Fuel flow and burn duration are learned on their logarithm
(``output_transform = "log"``): both are positive and right-skewed (fuel 0.3–30 kg/h over the
map; burn 8–150° CA), and the criterion is relative.

The burn duration is a :class:`enginecal.surrogate.CascadeEnsemble` (:data:`INVERSE_STATES`):
networks of the manifold pressure and the residual fraction from the six inputs feed a
committee of burn networks that take the six inputs and those two predicted states. Measured
on the default engine's 2000 calibration runs (197 held out): one six-input network holds out
88 % within ±5 %, the same network given the *true* MAP and residual 98 %, the cascade with
predicted states and a committee of six 95–96 %. The burn is a smooth function of the trapped
charge; a six-input network has to relearn the air path from too few rows. Re-running held-out
runs from a cold start moved their burn duration by < 1 %, so the data's noise is not the
limit. The committee's spread also bounds the domain: where the engine stops burning (light
load, maximum overlap, rows without a 90 % point, left out) the members disagree by a factor
of ten, and the optimiser is kept out.

Checked in tests/calibration/test_inverse.py (domain filter, log outputs, hold-out report on
a synthetic engine) and, for the bundled networks, against their held-out runs.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from enginecal.errors import bad

__all__ = ["INVERSE_INPUTS", "INVERSE_OUTPUTS", "INVERSE_STATES", "calibration_training_table",
           "fit_inverse_network", "parity_figure", "split_holdout"]

INVERSE_INPUTS: tuple[str, ...] = ("rpm", "bmep_kpa", "icl_atdc", "ecl_btdc", "spark_btdc",
                                   "cmv")
"""The networks' inputs, in order."""

INVERSE_OUTPUTS: dict[str, tuple[str, str]] = {
    "fuel": ("fuel_flow_kg_per_h", "log"),
    "map": ("map_kpa", "identity"),
    "burn": ("burn_10_90_deg", "log"),
}
"""Role → (output column, output transform)."""

INVERSE_STATES: dict[str, tuple[tuple[str, str], ...]] = {
    "burn": (("map_kpa", "identity"), ("residual_fraction", "log")),
}
"""Role → the state columns (and their transforms) its :class:`CascadeEnsemble` learns first;
a role not listed is one :class:`MLPSurrogate`."""

STATE_COLUMNS: tuple[str, ...] = ("residual_fraction",)
"""Columns the training table carries for the cascades beside the three outputs (NaN where a
campaign lacks them)."""


def calibration_training_table(runs: Mapping[str, Any], bounds=None,
                               source: str = "calibration") -> dict[str, np.ndarray]:
    """The rows of ``runs`` (columns as arrays) inside the calibration domain, as a table
    of :data:`INVERSE_INPUTS`, the three outputs and ``source``.

    Kept: finite inputs, positive BMEP (motored and misfired rows have nothing to calibrate),
    and, with ``bounds`` (:class:`enginecal.calibration.problem.Bounds`), cams and spark
    inside (5-3) and a blocked CMV only where it is allowed (≤ 3000 rpm, ≤ 400 kPa). Rows
    without a burn duration (no 90 % point before EVO) keep NaN there; the burn network
    leaves them out.
    """
    need = (*INVERSE_INPUTS, "fuel_flow_kg_per_h", "map_kpa", "burn_10_90_deg")
    missing = [c for c in need if c not in runs]
    if missing:
        raise bad(f"runs.{missing[0]}", "missing column",
                  "the inverse networks need " + ", ".join(need))
    cols = {c: np.asarray(runs[c]) for c in need}
    n_rows = len(cols["rpm"])
    for c in STATE_COLUMNS:
        cols[c] = np.asarray(runs[c]) if c in runs else np.full(n_rows, np.nan)
    cmv = cols["cmv"].astype(str)
    num = {c: np.asarray(cols[c], dtype=float) for c in cols if c != "cmv"}
    keep = np.all([np.isfinite(num[c]) for c in INVERSE_INPUTS if c != "cmv"], axis=0)
    keep &= num["bmep_kpa"] > 0.0
    keep &= np.isin(cmv, ("unblocked", "blocked"))
    if bounds is not None:
        lo, hi = bounds.lower, bounds.upper
        for j, c in enumerate(("icl_atdc", "ecl_btdc", "spark_btdc")):
            keep &= (num[c] >= lo[j] - 1e-9) & (num[c] <= hi[j] + 1e-9)
        blocked = cmv == "blocked"
        keep &= ~blocked | bounds.blocked_allowed(num["rpm"], num["bmep_kpa"])
    out = {c: num[c][keep] for c in num}
    out["cmv"] = cmv[keep].astype(object)
    out["source"] = np.full(int(keep.sum()), source, dtype=object)
    return out


def _concat(tables: Sequence[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    keys = list(tables[0])
    return {k: np.concatenate([np.asarray(t[k]) for t in tables]) for k in keys}


def split_holdout(tables: Sequence[Mapping[str, np.ndarray]], role: str, *, seed: int = 0,
                  holdout_fraction: float = 0.1, holdout_source: str = "calibration"
                  ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The rows a network of ``role`` is fitted to and its hold-out: ``(table, hold)`` with
    the rows of a usable output (finite; positive for a log output) and a bool mask of the
    held-out ones (``holdout_fraction`` of the ``holdout_source`` rows, stratified by CMV,
    seeded by ``seed``) — what :func:`fit_inverse_network` uses, for re-checking a bundled
    network on exactly its hold-out."""
    from enginecal.surrogate import split_indices

    if role not in INVERSE_OUTPUTS:
        raise bad("role", repr(role), "one of " + ", ".join(INVERSE_OUTPUTS))
    out, transform = INVERSE_OUTPUTS[role]
    t = _concat(tables)
    y = np.asarray(t[out], dtype=float)
    ok = np.isfinite(y) & (y > 0.0 if transform == "log" else np.ones(len(y), bool))
    t = {k: np.asarray(v)[ok] for k, v in t.items()}
    src = np.asarray(t["source"]).astype(str)
    cal = np.nonzero(src == holdout_source)[0]
    if len(cal) < 20:
        raise bad("runs", f"{len(cal)} {holdout_source} rows", "at least 20 are needed")
    groups = (np.asarray(t["cmv"])[cal] == "blocked").astype(int)
    _, hold_local = split_indices(len(cal), holdout_fraction, seed + 505, groups)
    hold = np.zeros(len(src), bool)
    hold[cal[hold_local]] = True
    return t, hold


def fit_inverse_network(tables: Sequence[Mapping[str, np.ndarray]], role: str, *,
                        seed: int = 0, holdout_fraction: float = 0.1, start: int = 4,
                        max_hidden: int = 20, n_restarts: int = 3, max_epochs: int = 300,
                        holdout_source: str = "calibration", criterion=None,
                        holdout_criterion=None, n_members: int = 6,
                        state_hidden: tuple[int, int] = (12, 12), state_members: int = 1,
                        progress: Callable[[dict], None] | None = None):
    """The inverse network of ``role`` (``fuel``, ``map``, ``burn``) by the structure search.

    ``tables`` from :func:`calibration_training_table`; ``holdout_fraction`` of the rows of
    source ``holdout_source`` (stratified by CMV) are kept out of the search and reported in
    ``model.extra_["report"]["holdout"]`` (n, rmse, rel_rmse, within ±5 %, max rel. error),
    with the search's own test metrics, the structure history and the row counts per
    source. ``criterion`` is the search's acceptance (default ±5 % for 95 % of its test
    runs), ``holdout_criterion`` the one the hold-out is reported against (default the same
    ±5 % / 95 %; a stricter search leaves a margin for the hold-out's sampling error).
    A role in :data:`INVERSE_STATES` (the burn duration) is a
    :class:`enginecal.surrogate.CascadeEnsemble`: state networks of ``state_hidden`` (each the
    mean of ``state_members``), then
    ``n_members`` burn networks of the structure the search finds; the hold-out report adds
    the share of held-out runs inside its domain. Returns the fitted
    :class:`enginecal.surrogate.MLPSurrogate` (or ``CascadeEnsemble``).
    """
    from enginecal.surrogate import ErrorCriterion, error_metrics, split_indices, structure_search

    t, hold = split_holdout(tables, role, seed=seed, holdout_fraction=holdout_fraction,
                            holdout_source=holdout_source)
    out, transform = INVERSE_OUTPUTS[role]
    src = np.asarray(t["source"]).astype(str)
    fit_t = {k: np.asarray(v)[~hold] for k, v in t.items() if k != "source"}
    hold_t = {k: np.asarray(v)[hold] for k, v in t.items() if k != "source"}
    # the search judges each structure on calibration rows only (20 % of those left after
    # the hold-out): the other campaigns' rows sit mostly at full load and MBT spark, where
    # the networks are easiest, and would let too small a structure pass
    src_fit = src[~hold]
    cal_fit = np.nonzero(src_fit == holdout_source)[0]
    g_fit = (np.asarray(fit_t["cmv"])[cal_fit] == "blocked").astype(int)
    _, test_local = split_indices(len(cal_fit), 0.2, seed + 606, g_fit)
    crit = criterion or ErrorCriterion()
    if role in INVERSE_STATES:
        from enginecal.surrogate import CascadeEnsemble

        states = INVERSE_STATES[role]
        model = CascadeEnsemble(tuple(c for c, _ in states),
                                feature_transforms={c: tr for c, tr in states},
                                feature_hidden=state_hidden, feature_members=state_members,
                                n_members=n_members,
                                start=start, max_hidden=max_hidden, n_restarts=n_restarts,
                                max_epochs=max_epochs, criterion=crit, seed=seed,
                                output_transform=transform)
        model.fit({k: fit_t[k] for k in (*INVERSE_INPUTS, *model.features, out)}, out,
                  inputs=list(INVERSE_INPUTS), test_index=cal_fit[test_local],
                  progress=progress)
        rep = {"search": model.search_, "structure": model.structure_,
               "spread_limit": model.spread_limit_}
    else:
        res = structure_search({k: fit_t[k] for k in (*INVERSE_INPUTS, out)}, out,
                               inputs=list(INVERSE_INPUTS), start=start, max_hidden=max_hidden,
                               n_restarts=n_restarts, max_epochs=max_epochs, criterion=crit,
                               seed=seed, output_transform=transform,
                               test_index=cal_fit[test_local], progress=progress)
        model = res.model
        rep = {k: v for k, v in res.report(fit_t, out).items()
               if k not in ("train_target", "train_pred", "test_target", "test_pred")}
    pred = model.predict(hold_t)
    hcrit = holdout_criterion or ErrorCriterion()
    rep["holdout"] = error_metrics(hold_t[out], pred, hcrit.tolerance)
    rep["holdout"]["in_domain"] = float(np.mean(model.in_domain(hold_t)))
    rep["criterion"] = crit.describe()
    rep["holdout_criterion"] = (f">= {hcrit.fraction:.0%} of held-out runs within "
                                f"±{hcrit.tolerance:.0%}")
    rep["criterion_met_on_holdout"] = bool(rep["holdout"]["within"] >= hcrit.fraction)
    rep["output_transform"] = transform
    rep["rows"] = {s: int(np.sum(src == s)) for s in sorted(set(src))}
    rep["holdout_rows"] = {"source": holdout_source, "n": int(hold.sum())}
    model.extra_ = {"role": role, "report": rep,
                    "parity": {"y": hold_t[out].tolist(), "pred": pred.tolist(),
                               "cmv": [str(c) for c in hold_t["cmv"]]}}
    return model


def parity_figure(models: Mapping[str, Any], path, title: str = "") -> Any:
    """Parity plots of the held-out runs (dissertation Figs. 5-6 to 5-8), one panel per role,
    ±5 % lines, the share within them in each title; saved to ``path`` (PNG/SVG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from enginecal.io import atomic_path

    roles = [r for r in INVERSE_OUTPUTS if r in models]
    fig, axes = plt.subplots(1, len(roles), figsize=(4.2 * len(roles), 4.0), squeeze=False)
    labels = {"fuel": "fuel flow [kg/h]", "map": "MAP [kPa]", "burn": "10–90 % burn [deg CA]"}
    for ax, role in zip(axes[0], roles, strict=True):
        ex = models[role].extra_
        y = np.asarray(ex["parity"]["y"])
        p = np.asarray(ex["parity"]["pred"])
        blocked = np.asarray(ex["parity"]["cmv"]) == "blocked"
        lo, hi = float(min(y.min(), p.min())), float(max(y.max(), p.max()))
        xs = np.linspace(lo, hi, 2)
        ax.plot(xs, xs, "k-", lw=0.8)
        ax.plot(xs, 1.05 * xs, "k--", lw=0.6)
        ax.plot(xs, 0.95 * xs, "k--", lw=0.6)
        ax.scatter(y[~blocked], p[~blocked], s=9, label="CMV unblocked")
        ax.scatter(y[blocked], p[blocked], s=9, marker="^", label="CMV blocked")
        h = ex["report"]["holdout"]
        ax.set_title(f"{labels[role]}: {h['within']:.1%} of {h['n']} within ±5 %", fontsize=9)
        ax.set_xlabel("engine (held out)")
        ax.set_ylabel("network")
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format=str(path).rsplit(".", 1)[-1])
    plt.close(fig)
    return path

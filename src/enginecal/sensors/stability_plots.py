"""Figures of the combustion-stability analysis (dissertation Figs. 4-3, 4-4, 4-7…4-10).

* :func:`plot_trends` — COV of IMEP against each candidate variable (Figs. 4-3, 4-4);
* :func:`plot_residuals` — normal probability plot (eq. 4-15) and histogram of the final
  fit's ln-scale residuals (Figs. 4-7, 4-8);
* :func:`plot_response_surfaces` — the final equations over their data domain (Figs. 4-9,
  4-10);
* :func:`write_stability_figures` — all of them into one folder.

matplotlib is imported (Agg backend) only when a figure is drawn.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from enginecal.analysis.regression import normal_probability_points
from enginecal.sensors.cov import CMV_POSITIONS, LABELS, RESPONSE, CovEstimator

__all__ = ["plot_residuals", "plot_response_surfaces", "plot_trends", "write_stability_figures"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_trends(table, out_dir: str | Path) -> list[Path]:
    """Trend scatters of COV of IMEP [%] against each candidate, one figure per CMV position.

    Figs. 4-3 (unblocked) and 4-4 (blocked) of the dissertation show COV against the 10–90 %
    burn duration and (dp/dθ)max; here also spark, MAP, speed and valve overlap (§4.4).
    Files ``stability_trends_<cmv>.png``.
    """
    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    from enginecal.sensors.stability import validate_stability_table

    t = validate_stability_table(table)
    xs = ["burn_10_90_deg", "dpdtheta_max_bar_per_deg", "spark_btdc", "map_kpa", "rpm",
          "overlap_deg"]
    paths = []
    for cmv in CMV_POSITIONS:
        rows = t[t["cmv"] == cmv]
        fig, axes = plt.subplots(2, 3, figsize=(12, 7), constrained_layout=True)
        for ax, x in zip(axes.ravel(), xs, strict=True):
            if x in rows.columns:
                ax.scatter(rows[x], rows[RESPONSE], s=14, alpha=0.8)
            ax.set_xlabel(LABELS[x])
            ax.set_ylabel(LABELS[RESPONSE])
            ax.grid(alpha=0.3)
        fig.suptitle(f"COV of IMEP trends, CMV {cmv} ({len(rows)} points; cf. Figs. 4-3, 4-4)")
        p = out_dir / f"stability_trends_{cmv}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def plot_residuals(fit, out_dir: str | Path) -> list[Path]:
    """Normal probability plot (eq. 4-15) and histogram of the final fit's ln-scale residuals.

    Figs. 4-7 (unblocked) and 4-8 (blocked). Files ``stability_residuals_<cmv>.png``.
    """
    from scipy import stats

    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for cmv, a in fit.per_cmv.items():
        f = a.final
        r, q = normal_probability_points(f.residuals)
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5), constrained_layout=True)
        ax1.plot(r, q, "o", ms=4)
        s = f.sigma_ln if f.sigma_ln > 0 else 1.0
        line = np.array([r.min(), r.max()])
        ax1.plot(line, line / s, "-", lw=1, label=f"N(0, {s:.3f}²)")
        ax1.set_xlabel("residual of ln(COV)")
        ax1.set_ylabel("Φ⁻¹((i − 0.5)/N)")
        ax1.set_title(f"normal probability plot (Shapiro–Wilk p = "
                      f"{f.normality['p_value']:.3f})")
        ax1.grid(alpha=0.3)
        ax1.legend()
        ax2.hist(f.residuals, bins=max(5, min(20, f.n // 4)), density=True, alpha=0.7)
        xx = np.linspace(r.min() - s, r.max() + s, 200)
        ax2.plot(xx, stats.norm.pdf(xx, 0.0, s), "-", lw=1)
        ax2.set_xlabel("residual of ln(COV)")
        ax2.set_ylabel("density")
        ax2.set_title("histogram of the residuals")
        fig.suptitle(f"CMV {cmv}: ln(COV) ~ " + (" + ".join(f.variables) or "const")
                     + " (cf. Figs. 4-7, 4-8)")
        p = out_dir / f"stability_residuals_{cmv}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def plot_response_surfaces(fit, out_dir: str | Path) -> list[Path]:
    """Response surfaces of the final equations over their data domain (Figs. 4-9, 4-10).

    Axes: the two kept variables of largest |t| (burn duration and MAP in the dissertation);
    further kept variables are held at their data mean; the data are overlaid. One kept
    variable gives a curve. Files ``stability_surface_<cmv>.png``.
    """
    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    est = CovEstimator.from_fit(fit)
    t = fit.table
    paths = []
    for cmv, a in fit.per_cmv.items():
        f = a.final
        rows = t[t["cmv"] == cmv] if t is not None else None
        axes_vars = sorted(f.variables, key=lambda v: -abs(f.t[v]))[:2]
        means = {v: float(rows[v].mean()) if rows is not None else float(np.mean(a.domain[v]))
                 for v in f.variables}
        p = out_dir / f"stability_surface_{cmv}.png"
        if len(axes_vars) == 2:
            (v1, v2) = axes_vars
            g1 = np.linspace(*a.domain[v1], 40)
            g2 = np.linspace(*a.domain[v2], 40)
            m1, m2 = np.meshgrid(g1, g2)
            vals = {**{v: np.full(m1.shape, means[v]) for v in f.variables}, v1: m1, v2: m2}
            z = est.evaluate(cmv, **vals)["cov_imep_pct"]
            fig = plt.figure(figsize=(8, 6), constrained_layout=True)
            ax = fig.add_subplot(projection="3d")
            ax.plot_surface(m1, m2, z, cmap="viridis", alpha=0.75, linewidth=0)
            if rows is not None:
                ax.scatter(rows[v1], rows[v2], rows[RESPONSE], c="k", s=10)
            ax.set_xlabel(LABELS[v1])
            ax.set_ylabel(LABELS[v2])
            ax.set_zlabel(LABELS[RESPONSE])
        else:
            fig, ax = plt.subplots(figsize=(7, 5), constrained_layout=True)
            if axes_vars:
                v1 = axes_vars[0]
                g1 = np.linspace(*a.domain[v1], 100)
                ax.plot(g1, est.evaluate(cmv, **{v1: g1})["cov_imep_pct"], "-")
                if rows is not None:
                    ax.scatter(rows[v1], rows[RESPONSE], s=10, c="k")
                ax.set_xlabel(LABELS[v1])
            else:
                ax.axhline(math.exp(f.coef["const"]))
            ax.set_ylabel(LABELS[RESPONSE])
        fig.suptitle(f"CMV {cmv}: {est.equation_text(cmv, 3)} (cf. Figs. 4-9, 4-10)",
                     fontsize=9)
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def write_stability_figures(fit, out_dir: str | Path) -> list[Path]:
    """All diagnostic figures of §4.4–4.5 into ``out_dir`` (trends, residuals, surfaces)."""
    return [*plot_trends(fit.table, out_dir), *plot_residuals(fit, out_dir),
            *plot_response_surfaces(fit, out_dir)]

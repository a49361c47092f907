"""Parity plots with ±tolerance bands (dissertation Figs. 3-10, 3-11, 5-6, 5-7)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["parity_plot"]


def parity_plot(path: str | Path, train: tuple, test: tuple, *, title: str, label: str,
                tolerance: float = 0.05) -> Path:
    """Two panels, (a) training and (b) test data: predicted against simulated, the 45° line
    and the ±tolerance lines. ``train``/``test`` are (target, prediction) pairs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6), constrained_layout=True)
    lo = min(float(np.min(t[0])) for t in (train, test))
    hi = max(float(np.max(t[0])) for t in (train, test))
    pad = 0.03 * (hi - lo)
    line = np.array([lo - pad, hi + pad])
    for ax, (y, p), name in zip(axes, (train, test), ("(a) training data", "(b) test data"),
                                strict=True):
        y, p = np.asarray(y), np.asarray(p)
        rel = np.abs(p - y) / np.maximum(np.abs(y), 1e-300)
        inside = rel <= tolerance
        ax.plot(y[inside], p[inside], ".", ms=3, color="tab:blue", label="within band")
        ax.plot(y[~inside], p[~inside], "x", ms=4, color="tab:red",
                label=f"outside ({np.sum(~inside)})")
        ax.plot(line, line, "k-", lw=1)
        ax.plot(line, line * (1 + tolerance), "k--", lw=0.8, label=f"±{tolerance:.0%}")
        ax.plot(line, line * (1 - tolerance), "k--", lw=0.8)
        ax.set_xlim(line)
        ax.set_ylim(line)
        ax.set_aspect("equal")
        ax.set_xlabel(f"simulated {label}")
        ax.set_ylabel(f"network {label}")
        ax.set_title(f"{name}: {np.mean(inside):.1%} within ±{tolerance:.0%}, n = {len(y)}")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    fig.suptitle(title)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p

"""Matplotlib figures (an edge module: the core never imports it). Each function writes a PNG
atomically and returns its path."""

from __future__ import annotations

import numpy as np

from .._atomic import atomic_path


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str) -> str:
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=130, bbox_inches="tight")
    finally:
        fig.clf()
    return path


def transit_law_figure(result: dict, path: str) -> str:
    """Thesis Figs. 15a-c (T* against G* for each R*, one line per a*) and Fig. 16 (T* against
    R* at G* 100, with the fitted law and the thesis's Eq. 6.10) from a transit-law summary
    (``benchmarks/studies/transit_law.py``: ``{"cases": [...], "fit": {...}}``)."""
    from ..sweeps.law import THESIS_LAW, transit_law

    plt = _pyplot()
    done = [c for c in result["cases"] if c["status"] == "done"]
    R_values = sorted({c["params"]["R_star"] for c in done if c["params"]["G_star"] != 100.0} or {0.625})
    a_values = sorted({c["params"]["a_star"] for c in done})
    colors = dict(zip(a_values, plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    fig, axes = plt.subplots(1, len(R_values) + 1, figsize=(4.2 * (len(R_values) + 1), 3.6))
    for ax, R in zip(axes, R_values):
        for a in a_values:
            pts = sorted((c["params"]["G_star"], c["result"]["T_star"]) for c in done
                         if c["params"]["R_star"] == R and c["params"]["a_star"] == a)
            if pts:
                g, t = np.array(pts).T
                ax.plot(g, t, "o-", color=colors[a], label=f"a* {a:g} (jaxcell)")
            ax.axhline(float(transit_law(a, R, **THESIS_LAW)), color=colors[a], ls="--", lw=1,
                       label=f"a* {a:g}: Eq. 6.10 (thesis)")
        ax.set_xscale("log")
        ax.set_xlabel("G* = G / dp_eff")
        ax.set_ylabel("T* = T dp_eff / mu")
        ax.set_title(f"Fig. 15: R* = {R:g}")
        ax.legend(fontsize=6)
    ax = axes[-1]
    fit = result.get("fit")
    Rs = np.linspace(0.6, 0.9, 100)
    for a in a_values:
        pts = sorted((c["params"]["R_star"], c["result"]["T_star"]) for c in done
                     if c["params"]["G_star"] == 100.0 and c["params"]["a_star"] == a)
        if pts:
            r, t = np.array(pts).T
            ax.plot(r, t, "o", color=colors[a], label=f"a* {a:g} (jaxcell, G* 100)")
        ax.plot(Rs, transit_law(a, Rs, **THESIS_LAW), "--", color=colors[a], lw=1)
        if fit:
            ax.plot(Rs, transit_law(a, Rs, fit["coefficient"], fit["a_exponent"], fit["R_exponent"]), "-", color=colors[a], lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("R* = R_min / R_cell")
    ax.set_ylabel("T*")
    title = "Fig. 16: dashed Eq. 6.10 (thesis)"
    if fit:
        title += f"\nsolid: {fit['coefficient']:.3g} a*^{fit['a_exponent']:.3g} (R*^{fit['R_exponent']:.3g} - 1)"
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=6)
    fig.tight_layout()
    return _save(fig, path)


def curve_figure(path: str, x, curves: dict, *, xlabel: str, ylabel: str, title: str = "") -> str:
    """One panel of curves y(x) (``curves``: label -> y values) written as a PNG to ``path``."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for label, y in curves.items():
        ax.plot(np.asarray(x), np.asarray(y), "o-", ms=2.5, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=9)
    if len(curves) > 1:
        ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)

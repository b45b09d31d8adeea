"""Figures of the comparison study (matplotlib, Agg): Pareto fronts and robustness curves."""

from __future__ import annotations

from pathlib import Path

from .analysis import METRICS, SHORT, pareto, usable
from .conditions import EI_CURVE, PAYLOAD_CURVE, PAYLOAD_20, CONDITIONS
from .methods import FEEDBACK, OPEN_LOOP

STYLE = {"trapezoid": ("tab:gray", "-"), "poly345": ("tab:olive", "-"), "cycloidal": ("tab:brown", "-"),
         "zv": ("tab:blue", "--"), "zvd": ("tab:cyan", "--"), "ei": ("tab:purple", "--"),
         "drc": ("tab:red", "-"), "drc-poly345": ("tab:orange", "-"), "drc-cycloidal": ("tab:pink", "-"),
         "drc-zv": ("tab:green", "-."), "drc-zvd": ("darkgreen", "-.")}
UE = 1e6
PALETTE = ("black", "tab:gray", "tab:blue", "tab:cyan", "tab:purple", "tab:olive", "tab:red", "tab:orange",
           "tab:green", "tab:brown", "tab:pink")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def pareto_figure(records, condition: str, out: Path) -> Path:
    """Peak and residual dynamic strain vs added time, one front per method family, one condition."""
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True)
    rs = [r for r in records if r["condition"] == condition and usable(r)]
    for ax, k in zip(axes.flat, METRICS):
        for fam in OPEN_LOOP + FEEDBACK:
            pts = [(r["added_time"], r[k] * UE) for r in rs if r["family"] == fam]
            if not pts:
                continue
            color, ls = STYLE[fam]
            ax.scatter(*zip(*pts), s=9, color=color, alpha=0.35, linewidths=0)
            front = pareto(pts)
            ax.plot(*zip(*front), ls, color=color, lw=1.6 if fam in FEEDBACK else 1.2, label=fam,
                    marker="o" if fam in FEEDBACK else None, ms=3)
        for r in rs:
            if r["method"].get("preset") and abs(r["method"]["t_motion"] - 0.6) < 1e-9:
                ax.annotate(r["method"]["preset"], (r["added_time"], r[k] * UE), fontsize=7, color="darkred",
                            xytext=(3, 3), textcoords="offset points")
        ax.set_ylabel(f"{SHORT[k]} [µε]")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("added motion time [s] (arrival in 1 mrad band - planned end 1.1 s)")
    axes[0, 0].legend(fontsize=7, ncol=3)
    fig.suptitle(f"Pareto fronts (lower-left is better), condition: {condition}; dots = every run")
    fig.tight_layout()
    path = out / f"pareto_{condition}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def robustness_figure(records, methods: list[str], out: Path) -> Path:
    """Each metric vs payload at C and vs EI error, one line per method (by label)."""
    plt = _plt()
    fig, axes = plt.subplots(2, 4, figsize=(15, 7))
    curves = ((PAYLOAD_CURVE, lambda c: CONDITIONS[c].payload_mass, "payload at C [kg]"),
              (EI_CURVE, lambda c: 100 * (CONDITIONS[c].ei_scale - 1), "EI error [%]"))
    for row, (conds, xval, xlabel) in enumerate(curves):
        for col, k in enumerate(METRICS):
            ax = axes[row, col]
            for lab in methods:
                pts = []
                for c in conds:
                    r = next((r for r in records if r["label"] == lab and r["condition"] == c), None)
                    if r is not None and usable(r):
                        pts.append((xval(c), r[k] * UE))
                if pts:
                    fam = next(r["family"] for r in records if r["label"] == lab)
                    ls = "-" if fam in FEEDBACK else "--"
                    nominal = next((r for r in records if r["label"] == lab and r["condition"] == "nominal"), None)
                    added = f" ({nominal['added_time']:+.2f} s)" if nominal and usable(nominal) else ""
                    ax.plot(*zip(*pts), ls, marker="o" if fam in FEEDBACK else "s", ms=3.5, lw=1.4,
                            color=PALETTE[methods.index(lab) % len(PALETTE)], label=lab + added)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(f"{SHORT[k]} [µε]")
            ax.set_yscale("log")
            ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=6)
    fig.suptitle(f"Robustness: every method designed on the nominal model (payload up to {PAYLOAD_20} kg "
                 "lowers the first mode 20 %)\ndashed = open loop, solid = DRC, (nominal added time); "
                 "a missing point = arrived later than the 0.6 s budget")
    fig.tight_layout()
    path = out / "robustness.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

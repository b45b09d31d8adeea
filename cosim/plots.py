"""PNG figures matching the paper's Figs. 4-7, every controller on each (matplotlib, Agg backend).

- ``fig4_crank_angle.png``: reference q_ref* (dashed) and actual crank angle q (solid)
- ``fig5_tau_l.png``: delay tau and action reference parameter l versus time
- ``fig6_crank_strain.png``: crank gauge strain
- ``fig7_follower_strain.png``: follower gauge strain
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

COLORS = ("0.15", "tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple")
MICRO = 1e6


def _figure(title: str, rows: int = 1):
    fig, axes = plt.subplots(rows, 1, figsize=(7.0, 3.2 * rows + 0.6), sharex=True, squeeze=False)
    fig.suptitle(title)
    return fig, axes[:, 0]


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def paper_figures(runs: Sequence[tuple[str, object]], signals: Mapping, out: Path | str) -> list[Path]:
    """Write Figs. 4-7 for `runs` = [(label, Results), ...] into folder `out`; return the paths.

    Parameters
    ----------
    signals : mapping
        Column names: ``time``, ``q``, ``q_ref``, ``tau``, ``l`` and ``gauges`` (name -> column)
        with at least "crank" and "follower".
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ts = signals.get("time", "time")
    paths = []

    fig, axes = plt.subplots(1, 2, figsize=(11.0, 3.8), gridspec_kw={"width_ratios": [3, 2]})
    fig.suptitle("Fig. 4: reference (dashed) and actual (solid) crank angle")
    for ax in axes:
        for (label, res), color in zip(runs, COLORS):
            ax.plot(res[ts], res[signals["q_ref"]], "--", color=color, lw=1.0)
            ax.plot(res[ts], res[signals["q"]], "-", color=color, lw=1.4, label=label)
        ax.set(xlabel="time [s]", ylabel="crank angle [rad]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower right")
    q_end = max(float(res[signals["q_ref"]][-1]) for _, res in runs)
    axes[1].set(xlim=(0.9, 1.6), ylim=(q_end - 0.08, q_end + 0.01), title="arrival (zoom)")
    paths.append(_save(fig, out / "fig4_crank_angle.png"))

    fig, (ax_tau, ax_l) = _figure("Fig. 5: time delay tau and action reference parameter l", rows=2)
    for (label, res), color in zip(runs, COLORS):
        ax_tau.plot(res[ts], res[signals["tau"]], color=color, label=label)
        ax_l.plot(res[ts], res[signals["l"]], color=color, label=label)
    ax_l.plot(runs[0][1][ts], runs[0][1][ts], ":", color="0.6", lw=0.8, label="l = t")
    ax_tau.set(ylabel="tau [s]")
    ax_l.set(xlabel="time [s]", ylabel="l [s]")
    for a in (ax_tau, ax_l):
        a.grid(alpha=0.3)
        a.legend(loc="best", fontsize="small")
    paths.append(_save(fig, out / "fig5_tau_l.png"))

    for number, gauge, name in ((6, "crank", "fig6_crank_strain.png"), (7, "follower", "fig7_follower_strain.png")):
        fig, (ax,) = _figure(f"Fig. {number}: {gauge} strain")
        for (label, res), color in zip(runs, COLORS):
            ax.plot(res[ts], MICRO * res[signals["gauges"][gauge]], color=color, lw=1.0, label=label)
        ax.set(xlabel="time [s]", ylabel="strain [micro]")
        ax.legend(loc="best", fontsize="small")
        ax.grid(alpha=0.3)
        paths.append(_save(fig, out / name))
    return paths

"""Figures of the comparison study (matplotlib, Agg): Pareto fronts and robustness curves, drawn here or
on Dask workers (:func:`draw`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .analysis import METRICS, PEAK, SHORT, pareto, usable
from .conditions import EI_CURVE, PAYLOAD_CURVE, PAYLOAD_20, CONDITIONS
from .runner import ADDED_BUDGET
from .methods import FAMILIES, FEEDBACK, OPEN_LOOP, paper_move

_COLORS = ("tab:gray", "tab:olive", "tab:brown", "tab:blue", "tab:cyan", "tab:purple", "navy", "teal",
           "slateblue", "darkcyan", "steelblue", "yellowgreen", "darkkhaki", "peru", "rosybrown", "sienna",
           "chocolate", "tan")
_FEEDBACK_COLORS = ("tab:red", "tab:orange", "tab:pink", "tab:green", "darkgreen", "crimson", "magenta",
                    "gold", "black", "firebrick", "darkorange")


def _style(fam: str):
    """(colour, line style) of a family: open-loop dashed (shaped) or solid (plain law), feedback bold."""
    if fam in OPEN_LOOP:
        return _COLORS[OPEN_LOOP.index(fam) % len(_COLORS)], ("--" if FAMILIES[fam].shaper else "-")
    return _FEEDBACK_COLORS[FEEDBACK.index(fam) % len(_FEEDBACK_COLORS)], "-"
UE = 1e6
PALETTE = ("black", "tab:gray", "tab:blue", "tab:cyan", "tab:purple", "tab:olive", "tab:red", "tab:orange",
           "tab:green", "tab:brown", "tab:pink")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def pareto_figure(records, condition: str, out: Path, highlight=()) -> Path:
    """Peak and RMS residual dynamic strain vs added time, one front per family, one condition.

    The peak panels draw the quasi-static peak floor (`drc_fmu.study.floor`, nominal plant): the
    least peak any method following a plan of that duration can reach. `highlight` labels are
    annotated (the selected configurations).
    """
    from .floor import floor_curve

    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(12, 8), sharex=True)
    rs = [r for r in records if r["condition"] == condition and usable(r)]
    t_plan = paper_move().t_motion
    floor = None
    if rs:   # both peak panels draw the same floor: evaluated once (each point is a quasi-static solve per law)
        xs = np.linspace(min(r["added_time"] for r in rs), max(r["added_time"] for r in rs), 12)
        floor = floor_curve(xs, t_planned=t_plan) * UE
    for ax, k in zip(axes.flat, METRICS):
        for fam in OPEN_LOOP + FEEDBACK:
            pts = [(r["added_time"], r[k] * UE) for r in rs if r["family"] == fam]
            if not pts:
                continue
            color, ls = _style(fam)
            ax.scatter(*zip(*pts), s=9, color=color, alpha=0.35, linewidths=0)
            front = pareto(pts)
            ax.plot(*zip(*front), ls, color=color, lw=1.8 if fam in FEEDBACK else 1.1, label=fam,
                    marker="o" if fam in FEEDBACK else None, ms=3)
        for r in rs:
            if r["label"] in highlight or r["method"].get("preset"):
                ax.annotate(r["method"].get("preset") or r["family"], (r["added_time"], r[k] * UE), fontsize=6,
                            color="darkred", xytext=(3, 3), textcoords="offset points")
        if k in PEAK and floor is not None:
            ax.plot(xs, floor[:, PEAK.index(k)], ":", color="black", lw=1.5, label="quasi-static floor")
        ax.set_ylabel(f"{SHORT[k]} [µε]")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel(f"added motion time [s] (arrival in the 1 mrad band - planned end, {t_plan:g} s plan)")
    axes[0, 0].legend(fontsize=6, ncol=3)
    fig.suptitle(f"Pareto fronts (lower-left is better), condition: {condition}; dots = every run; "
                 "dotted = quasi-static peak floor")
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
                 f"a missing point = arrived later than the {ADDED_BUDGET:g} s budget")
    fig.tight_layout()
    path = out / "robustness.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _render(job) -> tuple[str, bytes]:
    """Draw one figure job (see :func:`draw`) into a scratch folder; return its file name and bytes."""
    import tempfile

    kind, records, what, highlight = job
    with tempfile.TemporaryDirectory() as tmp:
        if kind == "pareto":
            path = pareto_figure(records, what, Path(tmp), highlight=highlight)
        else:
            path = robustness_figure(records, what, Path(tmp))
        return path.name, path.read_bytes()


IN_PROCESS = 2
"""Figures drawn here rather than on a cluster not yet started (`drc_fmu.study.sweep.dask_client`'s lazy
client): starting one costs more than drawing two."""


def draw(jobs, out: Path, client=None) -> list[Path]:
    """Draw figure `jobs` into `out`; return their paths, in the order of `jobs`.

    A job is ``("pareto", records, condition, highlight)`` (:func:`pareto_figure`) or
    ``("robustness", records, methods, None)`` (:func:`robustness_figure`). With a Dask `client`
    each job is a task on its workers, which return the PNG's bytes (so a remote cluster works
    too) and this process writes them: the same files as drawn here, a figure per core at a time
    (each costs seconds: the quasi-static floor's solves and matplotlib's rendering).
    """
    out = Path(out)
    if client is None or (len(jobs) <= IN_PROCESS and not getattr(client, "started", True)):
        done = [_render(job) for job in jobs]
    else:
        futures = client.map(_render, jobs, pure=False)
        done = client.gather(futures)
    paths = []
    for name, data in done:
        path = out / name
        path.write_bytes(data)
        paths.append(path)
    return paths

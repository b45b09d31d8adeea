"""PNG figures matching the paper's Figs. 4-7, every controller on each (matplotlib, Agg backend).

- ``fig4_crank_angle.png``: reference q_ref* (dashed, drawn over) and actual crank angle q
  (solid); right: the arrival, zoomed on a window taken from the move, with the settling band
- ``fig5_tau_l.png``: delay tau and action reference parameter l versus time, l = t dotted on top
- ``fig6_crank_strain.png``, ``fig7_follower_strain.png``: the gauge strain as measured (total,
  gravity included) with the static gravity strain at the current crank angle, and below it the
  *dynamic* strain (their difference), which is what every strain metric of the summary table
  measures; the peak |dynamic strain| of each run is marked and is the table's "peak" value.

Strain is plotted in :data:`drc_fmu.paper.report.STRAIN_UNIT` (microstrain), the unit of the tables.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from drc_cosim.metrics import DEFAULT_BAND, dynamic_strain  # noqa: E402
from .report import STRAIN_SCALE, STRAIN_UNIT  # noqa: E402

COLORS = ("0.15", "tab:red", "tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive",
          "tab:cyan", "0.55")  # not orange: that is Fig. 5's l = t


def _colors(runs) -> list[str]:
    """One color per run, in order (repeating after len(COLORS) runs rather than dropping any)."""
    return [COLORS[i % len(COLORS)] for i in range(len(runs))]
MOVE_KEYS = ("q_start", "q_end", "t_start", "t_motion")


def _figure(title: str, rows: int = 1, height: float = 3.2):
    fig, axes = plt.subplots(rows, 1, figsize=(7.0, height * rows + 0.6), sharex=True, squeeze=False)
    fig.suptitle(title)
    return fig, axes[:, 0]


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def resolve_move(move, runs: Sequence[tuple[str, object]], signals: Mapping) -> dict[str, float]:
    """The planned move ``{q_start, q_end, t_start, t_motion}`` [rad, s] the figures are framed on.

    Parameters
    ----------
    move : mapping, object or None
        The DRC start values of a run (a mapping with keys ``q_start``, ``q_end``, ``t_start``,
        ``t_motion``; other keys are ignored), or an object with those attributes (a
        ``drc_fmu.control.motion.MotionLaw``). None: read from the recorded reference of the run
        with the smallest peak delay (its q_ref* is closest to the plan): first and last value,
        the last sample still at the start, the first sample at the target.
    """
    if move is not None:
        get = move.get if isinstance(move, Mapping) else lambda k: getattr(move, k, None)
        values = {k: get(k) for k in MOVE_KEYS}
        missing = [k for k, v in values.items() if v is None]
        if missing:
            raise ValueError(f"move: missing {', '.join(missing)} (need {', '.join(MOVE_KEYS)} [rad, s])")
        return {k: float(v) for k, v in values.items()}
    ts, qs, taus = signals.get("time", "time"), signals["q_ref"], signals.get("tau")
    _, res = min(runs, key=lambda r: float(np.max(np.abs(r[1][taus]))) if taus in r[1] else 0.0)
    t, q_ref = np.asarray(res[ts], dtype=float), np.asarray(res[qs], dtype=float)
    q0, q1 = float(q_ref[0]), float(q_ref[-1])
    tol = 1e-6 * max(abs(q1 - q0), 1e-12)
    moving = np.flatnonzero(np.abs(q_ref - q0) > tol)
    arrived = np.flatnonzero(np.abs(q_ref - q1) <= tol)
    if moving.size == 0 or arrived.size == 0:
        raise ValueError(f"move: the reference {qs!r} does not move; pass move= explicitly")
    t0 = float(t[max(moving[0] - 1, 0)])
    t1 = float(t[arrived[arrived > moving[0]][0]]) if np.any(arrived > moving[0]) else float(t[-1])
    return {"q_start": q0, "q_end": q1, "t_start": t0, "t_motion": t1 - t0}


def zoom_window(move: Mapping, runs: Sequence[tuple[str, object]], signals: Mapping, band: float):
    """((t0, t1), (y0, y1)) of the arrival zoom [s], [rad], from the move and the recorded delays.

    From the last quarter of the planned motion to the planned end plus the largest delay of
    any run plus half the motion time (the delayed arrivals and the first rings); vertically
    the last 10 % of the stroke, up to the highest overshoot in the window plus a margin.
    """
    ts, qs = signals.get("time", "time"), signals["q"]
    t_end = move["t_start"] + move["t_motion"]
    tau_max = max((float(np.max(np.abs(res[signals["tau"]]))) for _, res in runs
                   if signals.get("tau") in res), default=0.0)
    x0, x1 = move["t_start"] + 0.75 * move["t_motion"], t_end + tau_max + 0.5 * move["t_motion"]
    stroke = move["q_end"] - move["q_start"]
    sign = 1.0 if stroke >= 0 else -1.0
    over = 0.0
    for _, res in runs:
        t, q = np.asarray(res[ts]), np.asarray(res[qs])
        inside = (t >= x0) & (t <= x1)
        if np.any(inside):
            over = max(over, float(np.max(sign * (q[inside] - move["q_end"]))))
    near, far = move["q_end"] - 0.1 * stroke, move["q_end"] + sign * max(1.5 * band, 1.4 * over, 0.01 * abs(stroke))
    return (x0, x1), (min(near, far), max(near, far))


def _per_run(static, n: int) -> list:
    if static is None or isinstance(static, Mapping):
        return [static] * n
    static = list(static)
    if len(static) != n:
        raise ValueError(f"static: {len(static)} tables for {n} runs; pass one mapping or one per run")
    return static


def fig4_crank_angle(runs, signals, move: Mapping, band: float):
    """Fig. 4 as a matplotlib Figure; `move` as :func:`resolve_move` returns it, `band` [rad]."""
    ts = signals.get("time", "time")
    fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.0), gridspec_kw={"width_ratios": [3, 2]})
    fig.suptitle("Fig. 4: reference q_ref* (dashed) and actual crank angle q (solid); planned move "
                 f"{move['q_start']:.4g} → {move['q_end']:.4g} rad in {move['t_motion']:.4g} s from t = "
                 f"{move['t_start']:.4g} s")
    # q follows q_ref* within a few mrad, so at full scale the two coincide: q is a wide, light
    # band and q_ref* a thin dashed line on top of it, so both stay visible.
    for ax, width in zip(axes, (3.4, 2.4)):
        for (label, res), color in zip(runs, _colors(runs)):
            ax.plot(res[ts], res[signals["q"]], "-", color=color, lw=width, alpha=0.35, label=label, zorder=2,
                    solid_capstyle="butt")
            ax.plot(res[ts], res[signals["q_ref"]], "--", color=color, lw=1.1, dashes=(4, 2.5), zorder=3)
        ax.set(xlabel="time [s]", ylabel="crank angle [rad]")
        ax.grid(alpha=0.3)
    handles = [Line2D([], [], color=c, lw=3.4, alpha=0.6) for c in _colors(runs)]
    runs_legend = axes[0].legend(handles, [label for label, _ in runs], loc="lower right", title="run",
                                 fontsize="small")
    axes[0].add_artist(runs_legend)
    styles = [Line2D([], [], color="0.2", lw=1.1, ls="--", dashes=(4, 2.5),
                     label="reference q_ref* (delayed plan; the plan itself when alone)"),
              Line2D([], [], color="0.2", lw=3.4, alpha=0.35, label="actual crank angle q (plant)")]
    axes[0].legend(handles=styles, loc="center right", fontsize="small")
    (x0, x1), (y0, y1) = zoom_window(move, runs, signals, band)
    t_end = move["t_start"] + move["t_motion"]
    zoom = axes[1]
    zoom.axhspan(move["q_end"] - band, move["q_end"] + band, color="0.85", zorder=0,
                 label=f"settling band ±{band * 1e3:g} mrad")
    zoom.axvline(t_end, color="0.4", ls=":", lw=1.0, label=f"planned end of move, t = {t_end:.3g} s")
    zoom.set(xlim=(x0, x1), ylim=(y0, y1), title="arrival (zoom)")
    zoom.legend(handles=zoom.get_legend_handles_labels()[0][-2:], loc="lower right", fontsize="small")
    return fig


def fig5_tau_l(runs, signals):
    """Fig. 5 as a matplotlib Figure."""
    ts = signals.get("time", "time")
    fig, (ax_tau, ax_l) = _figure("Fig. 5: time delay tau and action reference parameter l", rows=2)
    for (label, res), color in zip(runs, _colors(runs)):
        ax_tau.plot(res[ts], res[signals["tau"]], color=color, lw=1.4, label=label)
        ax_l.plot(res[ts], res[signals["l"]], color=color, lw=1.4, label=label)
    t = runs[0][1][ts]
    # Drawn last and wider than the run lines: without delay l = t, which the inner loop's line
    # covers exactly; on top, its dots stay visible.
    ax_l.plot(t, t, ":", color="tab:orange", lw=2.2, label="l = t (no delay, as the inner loop alone)", zorder=5)
    ax_tau.set(ylabel="tau [s]")
    ax_l.set(xlabel="time [s]", ylabel="l [s]")
    for a in (ax_tau, ax_l):
        a.grid(alpha=0.3)
        a.legend(loc="best", fontsize="small")
    return fig


def fig_strain(number: int, gauge: str, runs, signals, static: list):
    """Fig. 6 (crank) or 7 (follower) as a Figure: total and static strain, then dynamic strain and its peaks.

    `static`: one static strain table mapping per run (None entries: total strain only).
    """
    ts, col = signals.get("time", "time"), signals["gauges"][gauge]
    unit = f"[{STRAIN_UNIT}]"
    if any(s is None or gauge not in s for s in static):
        fig, (ax,) = _figure(f"Fig. {number}: {gauge} gauge strain, total (gravity included)")
        for (label, res), color in zip(runs, _colors(runs)):
            ax.plot(res[ts], STRAIN_SCALE * res[col], color=color, lw=1.0, label=label)
        ax.set(xlabel="time [s]", ylabel=f"total strain {unit}",
               title="not what the metrics measure: they use dynamic strain (total - static gravity strain)")
        ax.title.set_fontsize("medium")
        ax.legend(loc="best", fontsize="small")
        ax.grid(alpha=0.3)
        return fig
    fig, (ax_tot, ax_dyn) = _figure(f"Fig. {number}: {gauge} gauge strain", rows=2, height=2.9)
    for (label, res), color, table in zip(runs, _colors(runs), static):
        total = np.asarray(res[col], dtype=float)
        dyn = dynamic_strain(total, res[signals["q"]], *table[gauge])
        ax_tot.plot(res[ts], STRAIN_SCALE * total, color=color, lw=1.0, label=label)
        ax_tot.plot(res[ts], STRAIN_SCALE * (total - dyn), "--", color=color, lw=1.0, dashes=(5, 2.5), zorder=3)
        ax_dyn.plot(res[ts], STRAIN_SCALE * dyn, color=color, lw=1.0, label=label)
        i = int(np.argmax(np.abs(dyn)))
        ax_dyn.plot(res[ts][i], STRAIN_SCALE * dyn[i], "o", ms=5, mfc="white", mec=color, mew=1.4, zorder=4)
    ax_tot.set(ylabel=f"strain {unit}", title="total gauge strain (solid); static gravity strain at q(t) (dashed)")
    ax_dyn.axhline(0.0, color="0.5", lw=0.6)
    ax_dyn.set(xlabel="time [s]", ylabel=f"dynamic strain {unit}",
               title="dynamic strain = total - static, what the metrics measure (o: peak |.|)")
    ax_tot.legend(loc="best", fontsize="small")
    for a in (ax_tot, ax_dyn):
        a.grid(alpha=0.3)
        a.title.set_fontsize("medium")
    return fig


def paper_figures(runs: Sequence[tuple[str, object]], signals: Mapping, out: Path | str, *, static=None,
                  move=None, band: float = DEFAULT_BAND) -> list[Path]:
    """Write Figs. 4-7 for `runs` = [(label, Results), ...] into folder `out`; return the paths.

    Parameters
    ----------
    signals : mapping
        Column names: ``time``, ``q``, ``q_ref``, ``tau``, ``l`` and ``gauges`` (name -> column)
        with at least "crank" and "follower".
    static : mapping or sequence of mappings, optional
        Static gravity strain tables ``{gauge: (q_grid [rad], eps_grid [1])}`` (what
        ``drc_fmu.paper.job.static_strain_tables`` returns), one for all runs or one per run (each
        run's own plant). Without them Figs. 6-7 show total strain only, labelled so.
    move : mapping or object, optional
        The planned move (``q_start``, ``q_end`` [rad], ``t_start``, ``t_motion`` [s]), e.g. the
        resolved DRC start values; see :func:`resolve_move` for what None does.
    band : float
        Settling band shown in the zoom of Fig. 4 [rad] (the metrics' ``settle_band``).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if not runs:
        raise ValueError("paper_figures: no runs to plot")
    resolved = resolve_move(move, runs, signals)
    tables = _per_run(static, len(runs))
    return [_save(fig4_crank_angle(runs, signals, resolved, float(band)), out / "fig4_crank_angle.png"),
            _save(fig5_tau_l(runs, signals), out / "fig5_tau_l.png"),
            _save(fig_strain(6, "crank", runs, signals, tables), out / "fig6_crank_strain.png"),
            _save(fig_strain(7, "follower", runs, signals, tables), out / "fig7_follower_strain.png")]

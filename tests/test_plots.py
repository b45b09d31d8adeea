"""drc_fmu.paper.plots: what the figures show (line order, legends, zoom from the move, dynamic strain)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.legend import Legend

from drc_cosim.metrics import dynamic_strain, peak_abs
from drc_fmu.paper.plots import fig4_crank_angle, fig5_tau_l, fig_strain, paper_figures, resolve_move, zoom_window
from drc_fmu.paper.report import STRAIN_UNIT
from drc_cosim.results import Results

SIGNALS = {"time": "time", "q": "plant.q", "q_ref": "DRC.q_ref", "tau": "DRC.tau", "l": "DRC.l",
           "gauges": {"crank": "plant.strain_crank", "follower": "plant.strain_follower"}}
MOVE = {"q_start": 0.1, "q_end": 0.9, "t_start": 0.3, "t_motion": 0.4}
# A static strain table that is not flat, so total and dynamic strain differ by a q-dependent amount.
STATIC = {g: (np.linspace(-0.2, 1.2, 15), s * (2e-4 + 1e-4 * np.linspace(-0.2, 1.2, 15)))
          for g, s in (("crank", 1.0), ("follower", -0.1))}


def _run(delay: float, ring: float) -> Results:
    """A synthetic rest-to-rest record on MOVE: cycloidal reference delayed by `delay`, q lagging it."""
    t = np.arange(0.0, 1.6 + 1e-9, 1e-3)
    u = np.clip((t - MOVE["t_start"] - delay) / MOVE["t_motion"], 0.0, 1.0)
    q_ref = MOVE["q_start"] + (MOVE["q_end"] - MOVE["q_start"]) * (u - np.sin(2 * np.pi * u) / (2 * np.pi))
    q = np.interp(t - 0.01, t, q_ref)
    tau = np.where(t > MOVE["t_start"], delay, 0.0)
    vib = ring * np.sin(60 * t) * (t > MOVE["t_start"])
    cols = {"time": t, "DRC.q_ref": q_ref, "DRC.tau": tau, "DRC.l": t - tau, "plant.q": q}
    for g, (qg, eg) in STATIC.items():
        cols[f"plant.strain_{g}"] = np.interp(q, qg, eg) + vib * (1.0 if g == "crank" else 0.05)
    return Results(list(cols), np.column_stack(list(cols.values())))


RUNS = [("inner loop alone", _run(0.0, 8e-5)), ("DRC b", _run(0.15, 4e-5))]


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def test_fig4_draws_the_dashed_reference_above_the_actual_angle_and_explains_the_styles():
    fig = fig4_crank_angle(RUNS, SIGNALS, MOVE, 1e-3)
    main, zoom = fig.axes
    for ax in (main, zoom):
        dashed = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
        solid = [ln for ln in ax.get_lines() if ln.get_linestyle() == "-"]
        assert len(dashed) == len(solid) == len(RUNS)
        assert min(ln.get_zorder() for ln in dashed) > max(ln.get_zorder() for ln in solid)
        assert max(ln.get_linewidth() for ln in dashed) < min(ln.get_linewidth() for ln in solid)
    texts = [t.get_text() for leg in main.findobj(Legend) for t in leg.get_texts()]
    assert any("reference" in t for t in texts) and any("actual" in t for t in texts)
    assert all(label in texts for label, _ in RUNS)


def test_fig4_zoom_follows_the_move_not_fixed_numbers():
    (x0, x1), (y0, y1) = zoom_window(MOVE, RUNS, SIGNALS, 1e-3)
    t_end = MOVE["t_start"] + MOVE["t_motion"]
    assert x0 < t_end < x1 and x0 > MOVE["t_start"]
    assert x1 >= t_end + 0.15  # the largest delay of the runs fits
    assert y0 < MOVE["q_end"] < y1 and y0 > MOVE["q_start"]
    later = dict(MOVE, t_start=MOVE["t_start"] + 0.2)
    (u0, u1), _ = zoom_window(later, RUNS, SIGNALS, 1e-3)
    assert (u0, u1) == pytest.approx((x0 + 0.2, x1 + 0.2))
    fig = fig4_crank_angle(RUNS, SIGNALS, MOVE, 1e-3)
    assert fig.axes[1].get_xlim() == pytest.approx((x0, x1))


def test_resolve_move_reads_the_start_values_or_the_least_delayed_reference():
    assert resolve_move(dict(MOVE, k_crank=-1.0), RUNS, SIGNALS) == MOVE
    guessed = resolve_move(None, RUNS, SIGNALS)
    assert guessed["q_start"] == pytest.approx(MOVE["q_start"]) and guessed["q_end"] == pytest.approx(MOVE["q_end"])
    # the cycloid leaves its start as u^3: the guess sees it move a few samples late
    assert guessed["t_start"] == pytest.approx(MOVE["t_start"], abs=5e-3)
    assert guessed["t_start"] + guessed["t_motion"] == pytest.approx(MOVE["t_start"] + MOVE["t_motion"], abs=5e-3)
    with pytest.raises(ValueError, match="t_motion"):
        resolve_move({"q_start": 0, "q_end": 1, "t_start": 0}, RUNS, SIGNALS)


def test_fig5_draws_l_equals_t_last_and_wider_than_the_inner_loop_line_it_lies_on():
    fig = fig5_tau_l(RUNS, SIGNALS)
    ax_l = fig.axes[1]
    lines = ax_l.get_lines()
    ident = [ln for ln in lines if ln.get_label().startswith("l = t")]
    assert len(ident) == 1
    (ident,) = ident
    others = [ln for ln in lines if ln is not ident]
    assert ident.get_zorder() > max(ln.get_zorder() for ln in others)
    assert ident.get_linewidth() > max(ln.get_linewidth() for ln in others)
    assert ident.get_color() not in {ln.get_color() for ln in others}
    np.testing.assert_array_equal(ident.get_xdata(), ident.get_ydata())


@pytest.mark.parametrize("number, gauge", [(6, "crank"), (7, "follower")])
def test_strain_figures_show_the_dynamic_strain_the_metrics_measure_in_the_table_unit(number, gauge):
    fig = fig_strain(number, gauge, RUNS, SIGNALS, [STATIC, STATIC])
    ax_tot, ax_dyn = fig.axes
    assert STRAIN_UNIT in ax_tot.get_ylabel() and STRAIN_UNIT in ax_dyn.get_ylabel()
    assert "dynamic" in ax_dyn.get_ylabel()
    curves = [ln for ln in ax_dyn.get_lines() if ln.get_label() in dict(RUNS)]
    markers = [ln for ln in ax_dyn.get_lines() if ln.get_marker() == "o"]
    for (label, res), curve, marker in zip(RUNS, curves, markers):
        dyn = dynamic_strain(res[SIGNALS["gauges"][gauge]], res["plant.q"], *STATIC[gauge])
        np.testing.assert_allclose(curve.get_ydata(), 1e6 * dyn, rtol=1e-12)
        assert abs(marker.get_ydata()[0]) == pytest.approx(1e6 * peak_abs(dyn), rel=1e-12)
    totals = [ln for ln in ax_tot.get_lines() if ln.get_linestyle() == "-"]
    np.testing.assert_allclose(totals[0].get_ydata(), 1e6 * RUNS[0][1][SIGNALS["gauges"][gauge]])


def test_strain_figures_without_static_tables_say_they_show_total_strain():
    fig = fig_strain(6, "crank", RUNS, SIGNALS, [None, None])
    (ax,) = fig.axes
    assert ax.get_ylabel().startswith("total strain") and STRAIN_UNIT in ax.get_ylabel()
    assert "dynamic" in ax.get_title()


@pytest.mark.slow   # ~0.8 s: renders four PNGs; out of the 10 s quick maths subset
def test_paper_figures_writes_four_pngs_and_checks_the_static_list(tmp_path):
    paths = paper_figures(RUNS, SIGNALS, tmp_path, static=STATIC, move=MOVE)
    assert [p.name for p in paths] == ["fig4_crank_angle.png", "fig5_tau_l.png", "fig6_crank_strain.png",
                                       "fig7_follower_strain.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)
    with pytest.raises(ValueError, match="1 tables for 2 runs"):
        paper_figures(RUNS, SIGNALS, tmp_path, static=[STATIC], move=MOVE)


def test_every_run_gets_a_line_even_beyond_the_palette():
    many = [(f"run {i}", RUNS[i % 2][1]) for i in range(13)]
    fig = fig4_crank_angle(many, SIGNALS, MOVE, 1e-3)
    assert len([ln for ln in fig.axes[0].get_lines() if ln.get_linestyle() == "-"]) == 13

"""Closed-loop eigenvalues of linearized plant + servo + DRC, in the spirit of the paper's Table 2.

The closed loop is assembled from linear blocks by `drc_cosim.linear.connect`, with the
paper's connection table (`drc_fmu.closed_loop.CONNECTIONS`, the scenario's
``[connections]``): no step here knows another block's state layout.

Around the paper's linearization angle q_e (``drc_fmu.mechanics.fourbar_params.PAPER_Q_E``)
with the planned velocity frozen at beta (the cruise speed of each controller's planned
move, ``MotionLaw.peak_velocity``: 1.75 rad/s for the paper's trapezoid), the DRC adds one
state tau:

    dtau/dt = -I_cut tau - K(beta) . eps,     eps = C x  (crank and follower strain rows)
    q_ref*  = q_ref(t - tau)  ->  dq_ref* = -beta tau  (small-signal reference deviation)

which feeds the servo's position loop and, with ``feedforward``, its velocity feed-forward
d(q_ref*)/dt = -beta dtau/dt, taken unfiltered and continuous (the servo's 2 ms derivative
filter and the 1 kHz sampling are left out, as in the inner-loop eigenvalues of
``drc_fmu.plant.servo.closed_loop_eigenvalues``). The unfiltered rate is not a proper
function of q_ref*, so the DRC block offers it as a second output ``q_ref_rate`` and the
plant block takes it as an input: one wire beyond the paper's table. At beta = 0 the gain K
is 0 and tau only adds the eigenvalue -I_cut.

With ``feedforward_filter=True`` the plant is the plant's own small-signal block,
``Plant.linear_block`` (`drc_fmu.plant.linear`): the feed-forward as the 2 ms filtered
derivative it is (one more state, pole -1/T_ff), the paper's connection table exactly, one
wire from the DRC to the plant (so `drc_cosim.linear.loop_transfer` at ``DRC.q_ref`` is the
whole DRC loop). The filter moves the DRC runs' first mode by a few per cent (DRC "b":
-7.75 +- 44.7i unfiltered, -8.12 +- 45.1i filtered); the inner loop's poles do not move.
"""

from __future__ import annotations

import numpy as np

from drc_cosim.linear import LinearBlock, connect

GAUGES = ("strain_crank", "strain_follower")
"""The plant outputs the DRC reads (the paper's two gauges)."""


def plant_block(lin, gains) -> LinearBlock:
    """Linearized plant + servo as a LinearBlock (state [dx (n), dx' (n), I, T] of `closed_loop_matrix`).

    Inputs ``q_ref`` [rad] (the reference deviation, through the position gain) and
    ``q_ref_rate`` [rad/s] (the velocity feed-forward, unfiltered); outputs the gauge strains
    `GAUGES` [1] on dx.

    Parameters
    ----------
    lin : drc_fmu.mechanics.fourbar.Linearization
    gains : drc_fmu.plant.servo.ServoGains
    """
    from drc_fmu.plant.servo import closed_loop_matrix

    a = closed_loop_matrix(lin, gains)
    m = a.shape[0]
    n = lin.M_EE.shape[0] + 1
    # how a reference deviation r enters the speed error e = Kpp (r - dq) + ff - dq'
    b_e = np.zeros(m)
    b_e[2 * n] = gains.Kpv / gains.Tiv
    b_e[-1] = gains.Kpv / gains.T_current
    b = np.column_stack([b_e * gains.Kpp, b_e if gains.feedforward else np.zeros(m)])
    c = np.zeros((2, m))
    c[:, :n] = np.asarray(lin.strain_output())[:2]  # crank, follower on dx
    states = [f"dx{i}" for i in range(n)] + [f"dxdot{i}" for i in range(n)] + ["I", "T"]
    return LinearBlock(a, b, c, states=states, inputs=["q_ref", "q_ref_rate"], outputs=list(GAUGES))


def drc_block(K, beta: float, I_cut: float, rate: bool = True) -> LinearBlock:
    """The DRC linearized at planned velocity `beta` [rad/s]: state tau [s].

    ``tau' = -I_cut tau - K . eps``; outputs ``q_ref = -beta tau`` [rad] and, with `rate`, its
    rate ``q_ref_rate = -beta tau'`` [rad/s] (feed-through from the strains).

    Parameters
    ----------
    K : array (2,)
        DRC gain K(beta) on `GAUGES` [s per unit strain].
    beta : float
        Planned velocity at the operating point [rad/s].
    I_cut : float
        High-pass cut-off [rad/s].
    """
    K = np.asarray(K, dtype=float).reshape(1, -1)
    if not rate:
        return LinearBlock([[-I_cut]], -K, [[-beta]], states=["tau"], inputs=list(GAUGES), outputs=["q_ref"])
    return LinearBlock([[-I_cut]], -K, [[-beta], [beta * I_cut]], np.vstack([np.zeros_like(K), beta * K]),
                       states=["tau"], inputs=list(GAUGES), outputs=["q_ref", "q_ref_rate"])


def closed_loop(lin, gains, K, beta: float, I_cut: float, feedforward: bool = True) -> LinearBlock:
    """Plant + servo + DRC connected as in the paper's scenario (plus the feed-forward rate wire)."""
    from drc_fmu.closed_loop import CONNECTIONS

    wiring = dict(CONNECTIONS)
    if feedforward:
        wiring["DRC.q_ref_rate"] = "plant.q_ref_rate"
    return connect({"plant": plant_block(lin, gains), "DRC": drc_block(K, beta, I_cut)}, wiring)


def filtered_closed_loop(plant, q_e: float, K, beta: float, I_cut: float) -> LinearBlock:
    """`plant`'s own linear block (`Plant.linear_block(q_e)`, filtered feed-forward) + the DRC, the paper's wiring."""
    from drc_fmu.closed_loop import CONNECTIONS

    return connect({"plant": plant.linear_block(q_e), "DRC": drc_block(K, beta, I_cut, rate=False)}, CONNECTIONS)


def drc_closed_loop_matrix(lin, gains, K, beta: float, I_cut: float, feedforward: bool = True) -> np.ndarray:
    """Dynamics matrix of plant + servo + DRC, state [dx (n), dx' (n), I, T, tau] (`closed_loop`'s A)."""
    return np.array(closed_loop(lin, gains, K, beta, I_cut, feedforward).A)


def sorted_eigenvalues(a) -> np.ndarray:
    """Eigenvalues sorted by |imag| then real part (as Table 2 lists them)."""
    eig = np.linalg.eigvals(a)
    return eig[np.lexsort((eig.real, np.abs(eig.imag)))]


def _fmt(z: complex) -> str:
    if abs(z.imag) < 1e-9 * max(1.0, abs(z.real)):
        return f"{z.real:.5g}"
    return f"{z.real:.5g} ± {abs(z.imag):.5g}i"


def _unique(eig) -> list[complex]:
    """One of each complex-conjugate pair (the one with positive imaginary part)."""
    return [z for z in eig if z.imag >= -1e-12 * max(1.0, abs(z.real))]


def eigen_report(q_e: float | None = None, controllers=("a", "b", "c"), show: int = 12,
                 feedforward_filter: bool = False) -> str:
    """Markdown report: the inner loop alone and with each DRC controller at cruise speed.

    `q_e` [rad] defaults to the paper's linearization angle, ``PAPER_Q_E``. With
    `feedforward_filter` the plant is ``Plant().linear_block(q_e)`` (the servo's feed-forward
    filtered, as it runs; see the module docstring), else the feed-forward is ideal.
    """
    from drc_fmu.control.design import parameter_set
    from drc_fmu.control.drc import DelayedReferenceControl
    from drc_fmu.mechanics.fourbar import FourBar
    from drc_fmu.mechanics.fourbar_params import PAPER_Q_E
    from drc_fmu.plant.servo import ServoGains

    q_e = PAPER_Q_E if q_e is None else q_e

    lin = FourBar().linearize(q_e)
    gains = ServoGains()
    plant = None
    if feedforward_filter:
        from drc_fmu.plant.model import Plant

        plant = Plant()
        gains = plant.servo.gains
    inner = plant.linear_block(q_e).A if plant is not None else plant_block(lin, gains).A
    columns = {"inner loop alone": sorted_eigenvalues(inner)}
    info = []
    for name in controllers:
        params = parameter_set(name)
        ctrl = DelayedReferenceControl(params)
        beta = float(params.motion_law().peak_velocity)
        K = np.asarray(ctrl.gain(beta), dtype=float)
        if plant is not None:
            a = filtered_closed_loop(plant, q_e, K, beta, params.I_cut).A
        else:
            a = drc_closed_loop_matrix(lin, gains, K, beta, params.I_cut)
        columns[f"DRC {name}"] = sorted_eigenvalues(a)
        info.append(f"DRC {name}: beta = {beta:.4g} rad/s, K(beta) = [{K[0]:+.4g}, {K[1]:+.4g}] s")
    lines = [f"# Closed-loop eigenvalues at q_e = {q_e} rad (continuous time, 1/s)", "",
             f"Servo: Kpp = {gains.Kpp:g} 1/s, Kpv = {gains.Kpv:g} N m s/rad, Tiv = {gains.Tiv:g} s, "
             f"T_current = {gains.T_current:g} s, velocity feed-forward "
             + (f"filtered (T_ff = {gains.T_ff:g} s)" if plant is not None else "ideal")
             + "; DRC at the cruise speed of the planned move.", ""]
    lines += [f"- {s}" for s in info] + [""]
    lines.append("| case | stable | max Re [1/s] | slowest real poles | lowest oscillatory poles |")
    lines.append("|---|---|---|---|---|")
    for case, eig in columns.items():
        uniq = _unique(eig)
        real = sorted((z for z in uniq if abs(z.imag) < 1e-9 * max(1, abs(z.real))), key=lambda z: -z.real)
        osc = [z for z in uniq if z not in real]
        lines.append(f"| {case} | {'yes' if eig.real.max() < 0 else 'NO'} | {eig.real.max():.4g} | "
                     f"{', '.join(_fmt(z) for z in real[:3])} | {', '.join(_fmt(z) for z in osc[:4])} |")
    lines += ["", f"## All eigenvalues (one per conjugate pair, first {show} by |imag|)", "",
              "| # | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
    uniq = {c: _unique(e) for c, e in columns.items()}
    for i in range(min(show, max(len(u) for u in uniq.values()))):
        lines.append(f"| {i + 1} | " + " | ".join(_fmt(u[i]) if i < len(u) else "" for u in uniq.values()) + " |")
    return "\n".join(lines)

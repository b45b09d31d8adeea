"""Design the reference correction from the linearized closed loop (``drc-cosim design``).

The loop: the mechanism with its servo, linearized at postures along the planned path, under model
errors; the correction dq = C(s) (dq_gain y) of `drc_fmu.control.correction` (its continuous form)
behind the controller's delay (one sample of computation plus the hold, 1.5 sample periods, as a
second-order Pade approximant); y = the strain deviation (the maps remove the static and
quasi-static strain, which the linearization does not contain). `drc_cosim.linear.connect` closes
it and `drc_cosim.linear.margins` measures it at the cut ``plant.q_ref``.

What is designed: the corner wp and the damping zp of the filter (its phase lead must meet the
modes' residues, which sit near +90 deg), and the gain g on a fixed direction of the gauges (the four-bar: the crank gauge, the
one the first mode strains most; a modal model: W = M_ER^T pinv(S), actuator i feeding back the
modal coordinates it excites), sign included. wh (the high-pass) is a fifth of the first mode: it
sets how fast a constant strain error is forgotten.
Criterion, on the *selection* conditions only (nominal, EI x0.9 and x1.1, payload_10): the smallest
|g| whose closed loop reaches `target_zeta` on every mode in the band (the oscillatory closed-loop
poles between half the lowest and 1.5 times the highest target mode), with gain margin >= 2, phase
margin >= 30 deg and sensitivity peak <= 2 at every posture and condition; if no gain reaches the
target, the gain of the largest worst-case damping. The report adds the held-out model errors (EI
x0.8, x1.2, payload_20, servo x0.7, x1.3), evaluated, never selected on.

For a mechanism given to ``build-drc`` the plant is the model file's modal model and servo
(`drc_fmu.control.model_file.modal_model`): q_i'' = ws^2 (q_ref_i - q_i) - 2 zs ws q_i',
u'' + 2 zeta w u' + w^2 u = -M_ER q'', eps = S u (posture-independent: one linearization).

Why one file of ~450 lines: the plants' linear blocks, the correction's block, the evaluation and the
search belong to one procedure and share its conventions (signal names, the delay, the band); split,
each part would restate them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .correction import state_space

SELECTION = {"nominal": {}, "EI_-10": {"ei_scale": 0.9}, "EI_+10": {"ei_scale": 1.1},
             "payload_10": {"payload_mass": 0.176}}
"""Conditions the design selects on (the study's selection set; payload_10 = half the 0.352 kg that
lowers the loop's first mode by 20 %)."""

REPORT = {"EI_-20": {"ei_scale": 0.8}, "EI_+20": {"ei_scale": 1.2}, "payload_20": {"payload_mass": 0.352},
          "servo_-30": {"servo_scale": 0.7}, "servo_+30": {"servo_scale": 1.3}}
"""Held-out conditions: evaluated and reported, never used to choose."""

WP_FACTORS = (0.55, 0.75, 1.0, 1.3, 1.7, 2.2)
"""Filter corners tried, as multiples of the lowest target mode: below it (lead over the first mode
alone) to above it (lead spread over a band of modes, as a modal model's second mode needs)."""

ZP_CHOICES = (0.7, 1.0)
"""Filter damping ratios tried (0.7: a flat lead around the corner; 1.0 spreads it over a wider band)."""

CUTOFF = 3000.0
"""Plant modes faster than this [rad/s] enter the design by their static part only (`truncated`)."""

GAIN_MARGIN, PHASE_MARGIN, SENSITIVITY_PEAK = 2.0, 30.0, 2.0
"""Robustness required at every posture and selection condition: |L| may grow 2x, 30 deg of phase, Ms <= 2."""


@dataclass
class Case:
    """One linearized plant: a condition at a posture, its target modes [rad/s] and zeta without dq."""

    condition: str
    posture: float
    plant: object
    modes: tuple
    zeta_open: float
    selection: bool


@dataclass
class DesignResult:
    """The designed correction, its closed-loop figures and where its files went."""

    gains: dict
    wp: float
    zp: float
    wh: float
    target_zeta: float
    reached: bool
    table: list = field(default_factory=list)
    preset: str | None = None
    figure: str | None = None

    def lines(self) -> list[str]:
        """The report, one line per posture and condition (what ``drc-cosim design`` prints)."""
        gains = ", ".join(f"{k} = {v:+.4g}" for k, v in self.gains.items())
        out = [f"correction: {gains} rad per unit strain; dq_wp = {self.wp:.4g} rad/s, dq_zp = {self.zp:.3g}, "
               f"dq_wh = {self.wh:.4g} rad/s; target zeta {self.target_zeta:g} "
               + ("reached on every selection case" if self.reached else "NOT reached (best worst case shown)"),
               f"{'condition':<12} {'set':<9} {'posture':>8} {'mode':>8} {'zeta off':>9} {'zeta on':>8} "
               f"{'GM':>6} {'PM':>6} {'Ms':>5} stable"]
        for row in self.table:
            out.append(f"{row['condition']:<12} {'select' if row['selection'] else 'held-out':<9} "
                       f"{row['posture']:>8.3f} {row['mode']:>8.2f} {row['zeta_open']:>9.4f} {row['zeta']:>8.4f} "
                       f"{row['gain_margin']:>6.2f} {row['phase_margin']:>6.1f} {row['ms']:>5.2f} "
                       f"{'yes' if row['stable'] else 'NO'}")
        return out


# ------------------------------------------------------------------ linear blocks
def _lb():
    from drc_cosim.linear import LinearBlock

    return LinearBlock


def four_bar_plant(q: float, params=None, servo=None):
    """The four-bar with its servo linearized at crank angle q [rad] as a LinearBlock.

    Input ``q_ref`` [rad]; outputs ``strain_crank``, ``strain_follower`` (deviations [1]) and ``q``.
    The servo as `drc_fmu.plant.servo.closed_loop_matrix` (continuous position loop, current lag)
    with the reference and its feed-forward omega_ff = s / (T_ff s + 1) q_ref.
    """
    from ..mechanics.fourbar import FourBar
    from ..plant.servo import ServoGains, closed_loop_matrix

    gains = servo or ServoGains()
    lin = FourBar(params=params).linearize(q)
    a = closed_loop_matrix(lin, gains)
    m = a.shape[0]
    n = (m - 2) // 2
    A = np.zeros((m + 1, m + 1))
    A[:m, :m] = a
    B = np.zeros((m + 1, 1))
    ff = 1.0 / gains.T_ff if gains.feedforward else 0.0
    # speed error e += Kpp q_ref + omega_ff, omega_ff = (q_ref - z) / T_ff, z' = (q_ref - z) / T_ff
    for row, k in ((m - 2, gains.Kpv / gains.Tiv), (m - 1, gains.Kpv / gains.T_current)):
        B[row, 0] = k * (gains.Kpp + ff)
        A[row, m] = -k * ff
    A[m, m], B[m, 0] = -1.0 / gains.T_ff, 1.0 / gains.T_ff
    C = np.zeros((3, m + 1))
    C[:2, :n] = lin.strain_output()[:2]
    C[2, n - 1] = 1.0
    states = [f"x{i}" for i in range(n)] + [f"v{i}" for i in range(n)] + ["I", "T", "ff"]
    return _lb()(A, B, C, states=states, inputs=["q_ref"], outputs=["strain_crank", "strain_follower", "q"])


def truncated(block, cutoff: float):
    """`block` without its modes faster than `cutoff` [rad/s], their static part kept in D.

    Ordered real Schur form, the slow block decoupled from the fast one by a Sylvester solve, the
    fast block replaced by its DC gain: exact at 0 rad/s and for the slow poles; the error at
    frequency w is of order w / cutoff of the fast part's share. The four-bar loop's 65 states
    (FE modes up to 1e5 rad/s, the current loop at 2e4 rad/s) become ~15 below 3000 rad/s, which
    makes the margins' frequency sweeps fast.
    """
    from scipy.linalg import schur, solve_sylvester

    A, B, C, D = block.A, block.B, block.C, block.D
    T, Z, k = schur(A, output="real", sort=lambda re, im: math.hypot(re, im) < cutoff)
    if k == A.shape[0]:
        return block
    T11, T12, T22 = T[:k, :k], T[:k, k:], T[k:, k:]
    X = solve_sylvester(T11, -T22, -T12)           # T11 X - X T22 = -T12 block-diagonalizes T
    Bz, Cz = Z.T @ B, C @ Z
    B1 = Bz[:k] - X @ Bz[k:]
    C1, C2 = Cz[:, :k], Cz[:, :k] @ X + Cz[:, k:]
    D1 = D - C2 @ np.linalg.solve(T22, Bz[k:])
    return _lb()(T11, B1, C1, D1, states=[f"m{i}" for i in range(k)], inputs=block.inputs, outputs=block.outputs)


def modal_plant(model: dict):
    """The modal model of a model file with its servo (module docstring) as a LinearBlock."""
    params, M, w, zeta, S, servo = (model[k] for k in ("params", "M_ER", "omega", "zeta", "S", "servo"))
    if servo is None:
        raise ValueError("the model file needs a servo {\"omega\": ..., \"zeta\": ...} for the design")
    r, e = M.shape[1], M.shape[0]
    ws, zs = servo["omega"], servo["zeta"]
    nx = 2 * r + 2 * e
    A, B = np.zeros((nx, nx)), np.zeros((nx, r))
    A[:r, r:2 * r] = np.eye(r)
    A[r:2 * r, :r], A[r:2 * r, r:2 * r] = -ws ** 2 * np.eye(r), -2 * zs * ws * np.eye(r)
    B[r:2 * r] = ws ** 2 * np.eye(r)
    u, ud = slice(2 * r, 2 * r + e), slice(2 * r + e, nx)
    A[u, ud] = np.eye(e)
    A[ud, u], A[ud, ud] = -np.diag(w ** 2), -np.diag(2 * zeta * w)
    A[ud] -= M @ A[r:2 * r]
    B[ud] -= M @ B[r:2 * r]
    C = np.zeros((params.n, nx))
    C[:, u] = S
    states = [f"q_{a}" for a in params.actuators] + [f"qd_{a}" for a in params.actuators] + \
        [f"u{k}" for k in range(e)] + [f"ud{k}" for k in range(e)]
    return _lb()(A, B, C, states=states, inputs=[f"q_ref_{a}" for a in params.actuators],
                 outputs=[f"strain_{g}" for g in params.gauges])


def correction_block(gains, gauges, actuators, wp: float, zp: float, wh: float, delay: float):
    """dq = delay(C(s) (gains y)) per actuator as a LinearBlock: inputs ``strain_<g>``, outputs ``dq_<a>``.

    `delay` [s] by a second-order Pade approximant (exact phase to ~(w delay)^4 / 120).
    """
    Af, Bf, Cf, _ = state_space(wp, zp, wh)
    d = float(delay)
    # (1 - s d/2 + (s d)^2/12) / (1 + s d/2 + (s d)^2/12)
    Ap = np.array([[0.0, 1.0], [-12.0 / d ** 2, -6.0 / d]])
    Bp = np.array([[0.0], [1.0]])
    Cp = np.array([[0.0, -12.0 / d]])            # numerator minus denominator, over 12/d^2
    Dp = np.array([[1.0]])
    W = np.atleast_2d(np.asarray(gains, dtype=float))
    r, n = W.shape
    blocks = []
    for _ in range(r):                          # filter then delay: 6 states per actuator
        A = np.zeros((6, 6))
        A[:4, :4], A[4:, :4], A[4:, 4:] = Af, Bp @ Cf, Ap
        blocks.append((A, np.vstack([Bf, np.zeros((2, 1))]), np.hstack([Dp @ Cf, Cp])))
    nx = 6 * r
    A, B, C = np.zeros((nx, nx)), np.zeros((nx, n)), np.zeros((r, nx))
    for i, (a, b, c) in enumerate(blocks):
        k = slice(6 * i, 6 * i + 6)
        A[k, k], B[k] = a, b @ W[i:i + 1]
        C[i, k] = c[0]
    states = [f"{a}.{s}" for a in actuators for s in ("hp1", "hp2", "p", "pd", "d1", "d2")]
    return _lb()(A, B, C, states=states, inputs=[f"strain_{g}" for g in gauges],
                 outputs=[f"dq_{a}" for a in actuators])


def _connections(gauges, actuators, r1: bool):
    wires = {f"plant.strain_{g}": f"DRC.strain_{g}" for g in gauges}
    wires.update({f"DRC.dq_{a}": f"plant.q_ref" + ("" if r1 else f"_{a}") for a in actuators})
    return wires


# ------------------------------------------------------------------ evaluation
def _band_damping(eig, modes) -> tuple[float, float]:
    """(min damping ratio, its frequency) of the oscillatory poles in [0.5 min(modes), 1.5 max(modes)]."""
    lo, hi = 0.5 * min(modes), 1.5 * max(modes)
    worst = (math.inf, math.nan)
    for z in eig:
        if z.imag > 1e-9 and lo <= abs(z) <= hi:
            worst = min(worst, (-z.real / abs(z), abs(z)))
    return worst


def _target_modes(plant, band: float) -> tuple[tuple, float]:
    """The plant's lightly damped modes up to `band` x the first, and the first one's damping ratio."""
    eig = plant.eigenvalues()
    modes = sorted((abs(z), -z.real / abs(z)) for z in eig if z.imag > 1e-9 and -z.real / abs(z) < 0.5)
    if not modes:
        raise ValueError("the plant has no lightly damped oscillatory mode to damp")
    first = modes[0][0]
    return tuple(w for w, _ in modes if w <= band * first), modes[0][1]


def evaluate(case: Case, W, wp, zp, wh, delay, gauges, actuators, with_margins=True) -> dict:
    """The closed loop of one case with the correction: band damping, stability and margins."""
    from drc_cosim.linear import connect, loop_transfer, margins

    blocks = {"plant": case.plant, "DRC": correction_block(W, gauges, actuators, wp, zp, wh, delay)}
    wires = _connections(gauges, actuators, len(actuators) == 1)
    closed = connect(blocks, wires)
    eig = closed.eigenvalues()
    zeta, mode = _band_damping(eig, case.modes)
    row = {"condition": case.condition, "posture": case.posture, "selection": case.selection,
           "mode": mode, "zeta_open": case.zeta_open, "zeta": zeta, "stable": bool(np.all(eig.real < 0.0)),
           "gain_margin": math.nan, "phase_margin": math.nan, "ms": math.nan}
    if with_margins:
        # every actuator's loop with the others closed; a grid over the loop's band (the plant's
        # current loop at ~2e4 rad/s would otherwise stretch the default grid over nine decades)
        omega = np.geomspace(0.05 * min(case.modes), 60.0 * max(case.modes), 1500)
        cuts = ["plant.q_ref"] if len(actuators) == 1 else [f"plant.q_ref_{a}" for a in actuators]
        gm, pm, ms = math.inf, math.inf, 0.0
        for cut in cuts:
            m = margins(loop_transfer(blocks, wires, cut), omega=omega)
            gm, pm, ms = min(gm, m.gain_margin), min(pm, _phase_distance(m.phase_margin)), max(ms, m.sensitivity_peak)
        row.update(gain_margin=gm, phase_margin=pm, ms=ms)
    return row


def _phase_distance(pm: float) -> float:
    """The phase margin as the angle [deg] from L(j w_c) to -1 along the unit circle, in [0, 180].

    ``180 + angle L`` reads -92 deg for a loop whose L sits at +88 deg at crossover (the
    correction's phase lead): 92 deg away from -1, not a negative margin.
    """
    if not math.isfinite(pm):
        return pm
    angle = (pm - 180.0 + 180.0) % 360.0 - 180.0        # angle of L, in [-180, 180)
    return 180.0 - abs(angle)


def _robust(row) -> bool:
    return (row["stable"] and row["gain_margin"] >= GAIN_MARGIN and row["phase_margin"] >= PHASE_MARGIN
            and row["ms"] <= SENSITIVITY_PEAK)


# ------------------------------------------------------------------ the command
def _four_bar_cases(params, postures, band):
    from ..mechanics.fourbar_params import FourBarParams
    from ..plant.servo import ServoGains

    cases = []
    for selection, table in ((True, SELECTION), (False, REPORT)):
        for name, change in table.items():
            base = FourBarParams()
            mech = replace(base, payload_mass=base.payload_mass + change.get("payload_mass", 0.0),
                           EI=base.EI * change.get("ei_scale", 1.0))
            g = ServoGains()
            s = change.get("servo_scale", 1.0)
            servo = replace(g, Kpp=g.Kpp * s, Kpv=g.Kpv * s)
            for q in postures:
                plant = truncated(four_bar_plant(q, mech, servo).select("q_ref", ["strain_crank", "strain_follower"]),
                                  CUTOFF)
                modes, zeta = _target_modes(plant, band)
                cases.append(Case(name, float(q), plant, modes, zeta, selection))
    return cases


def design(model_file=None, *, target_zeta: float = 0.15, base: str = "b", postures: int = 5, zp: float | None = None,
           band: float = 2.5, preset: str | None = None, directory=None, figure=None, reporter=None) -> DesignResult:
    """Design the correction (module docstring); optionally write a preset and a figure.

    Parameters
    ----------
    model_file : path, optional
        A ``build-drc`` model file with ``modes`` and ``servo`` (default: the paper's four-bar).
    target_zeta : float
        Damping ratio wanted on every target mode, in (0, 1).
    base : str
        The four-bar's paper controller the preset starts from (its maps and move).
    postures : int
        Linearization postures along the planned path (its end points included).
    zp : float, optional
        The filter's damping ratio (> 0); default: chosen among `ZP_CHOICES`.
    band : float
        Target modes: the plant's lightly damped modes up to `band` x the first.
    preset : str, optional
        Write the design as preset `preset` (`drc_fmu.control.presets`; `directory` or the user folder).
    figure : path, optional
        Write the damping-versus-posture and root-locus figure there (PNG or PDF).
    reporter : callable of str, optional
        Receives progress lines.
    """
    from . import presets

    if not 0.0 < target_zeta < 1.0:
        raise ValueError(f"target_zeta = {target_zeta!r} rejected: must be in (0, 1) (a damping ratio)")
    if zp is not None and not zp > 0.0:
        raise ValueError(f"zp = {zp!r} rejected: must be in (0, inf)")
    if not (isinstance(postures, int) and postures >= 1):
        raise ValueError(f"postures = {postures!r} rejected: must be an integer >= 1")
    say = reporter or (lambda line: None)
    if model_file is None:
        from .design import parameter_set

        params = parameter_set(base)
        gauges, actuators = params.gauges, params.actuators
        law = params.motion_law()
        path = np.linspace(law.q_start, law.q_end, postures)
        say(f"linearizing the four-bar at {postures} postures x {len(SELECTION) + len(REPORT)} conditions")
        cases = _four_bar_cases(params, path, band)
        direction = np.array([[1.0, 0.0]])     # the crank gauge: the first mode strains it ~20x the follower
    else:
        from .model_file import modal_model

        model = modal_model(model_file)
        if model is None:
            raise ValueError(f"{model_file}: the design needs the mechanism's modes (and servo) in the model file")
        params = model["params"]
        gauges, actuators = params.gauges, params.actuators
        plant = modal_plant(model)
        modes, zeta = _target_modes(plant, band)
        cases = [Case("model file", float("nan"), plant, modes, zeta, True)]
        direction = model["M_ER"].T @ np.linalg.pinv(model["S"])
        direction = direction / np.max(np.abs(direction))
    h = params.sample_period
    delay = 1.5 * h
    selection = [c for c in cases if c.selection]
    first = min(min(c.modes) for c in selection)
    wh = round(first / 5.0, 2)
    candidates = []
    for wp_factor in WP_FACTORS:
        wp = round(wp_factor * first, 2)
        for z in ZP_CHOICES if zp is None else (zp,):
            for g in np.concatenate([-np.geomspace(0.5, 200.0, 25), np.geomspace(0.5, 200.0, 25)]):
                W = g * direction
                rows = [evaluate(c, W, wp, z, wh, delay, gauges, actuators, with_margins=False) for c in selection]
                if all(r["stable"] for r in rows):
                    worst = min(r["zeta"] for r in rows)
                    reached = worst >= target_zeta
                    # preference: reach the target with the least gain (noise, cap), else the best worst case
                    candidates.append(((0, abs(g)) if reached else (1, -worst), W, wp, z, reached))
        say(f"  wp = {wp:g} rad/s: {len(candidates)} stable candidates so far")
    candidates.sort(key=lambda c: c[0])
    best = None
    for candidate in candidates[:40]:     # margins (costly) in order of preference until one passes
        rows = [evaluate(c, candidate[1], candidate[2], candidate[3], wh, delay, gauges, actuators)
                for c in selection]
        if all(_robust(r) for r in rows):
            best = candidate
            break
    if best is None:
        raise ValueError(f"no correction is stable with margins on every selection case (target_zeta = "
                         f"{target_zeta:g}, {len(candidates)} stable candidates tried): the plant's modes or servo "
                         "in the model file leave no robust gain; check them, or lower --band")
    _, W, wp, zp, reached = best
    table = [evaluate(c, W, wp, zp, wh, delay, gauges, actuators) for c in cases]
    names = [f"dq_gain_{g}" for g in gauges] if len(actuators) == 1 else \
        [f"dq_gain_{a}_{g}" for a in actuators for g in gauges]
    gains = {k: float(v) for k, v in zip(names, W.ravel()) if v != 0.0}
    result = DesignResult(gains, wp, zp, wh, target_zeta, reached, table)
    if preset is not None:
        if model_file is not None:
            raise ValueError("a preset is a four-bar controller; for a model file put the values in its "
                             "\"parameters\" (design(...).gains, wp, zp, wh)")
        data = {"base": base, "drc_enabled": False, "profile": "cycloidal", "dq_enabled": True,
                **{k: round(v, 6) for k, v in gains.items()}, "dq_wp": wp, "dq_zp": zp, "dq_wh": wh}
        worst = min(r["zeta"] for r in table if r["selection"])
        comment = (f"drc-cosim design --target-zeta {target_zeta:g}: worst first-mode damping {worst:.3f} over "
                   f"{len(selection)} selection cases (nominal, EI +-10 %, payload_10 at {postures} postures); "
                   "the paper delay off, on the cycloidal plan the correction is meant for")
        result.preset = str(presets.write(preset, data, directory, comment))
        say(f"wrote preset {result.preset}")
    if figure is not None:
        result.figure = str(_figure(result, cases, W, wp, zp, wh, delay, gauges, actuators, figure))
        say(f"wrote figure {result.figure}")
    return result


def _figure(result, cases, W, wp, zp, wh, delay, gauges, actuators, path):
    """Damping ratio versus posture per condition (dq off / on), and the root locus of the gain."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from drc_cosim.linear import connect

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    for name in dict.fromkeys(c.condition for c in cases):
        rows = [r for r in result.table if r["condition"] == name]
        x = [r["posture"] for r in rows]
        line, = left.plot(x, [r["zeta"] for r in rows], "o-" if rows[0]["selection"] else "s--", label=name)
        left.plot(x, [r["zeta_open"] for r in rows], ":", color=line.get_color())
    left.axhline(result.target_zeta, color="k", lw=0.8)
    left.set_xlabel("posture q [rad]")
    left.set_ylabel("damping ratio of the target modes")
    left.set_title("with dq (solid/dashed) and without (dotted)")
    left.legend(fontsize=7, ncol=2)
    nominal = next(c for c in cases if c.selection)
    wires = _connections(gauges, actuators, len(actuators) == 1)
    for scale in np.linspace(0.0, 2.0, 41):
        eig = connect({"plant": nominal.plant,
                       "DRC": correction_block(W * scale, gauges, actuators, wp, zp, wh, delay)}, wires).eigenvalues()
        keep = (eig.imag > 0) & (np.abs(eig) < 4 * max(nominal.modes))
        right.plot(eig.real[keep], eig.imag[keep], ".", color=plt.cm.viridis(scale / 2.0), ms=3)
    right.set_xlabel("real [1/s]")
    right.set_ylabel("imag [rad/s]")
    right.set_title(f"root locus, gain x0 .. x2 ({nominal.condition}, q = {nominal.posture:.2f} rad)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path

"""Linear blocks and their interconnection: eigenvalues, loop transfers, margins.

A block that can be linearized about an operating point offers
``linear_block(**operating_point) -> LinearBlock``: the continuous-time
state-space model of its deviations,

    dx/dt = A x + B u,      y = C x + D u,

with named states, inputs and outputs (the names of the block's signals).
:func:`connect` couples such blocks with the connection table of a scenario
(``{"DRC.q_ref": "plant.q_ref", ...}``, the same as `drc_cosim.blocks.interconnect`
and the master use), giving the closed loop as one LinearBlock: its eigenvalues
are the closed loop's poles. :func:`loop_transfer` breaks the loop at one
connection and :func:`margins` reads gain and phase margins and the sensitivity
peaks from it, for a controller design.

Conventions (stated once here):

- A connection is an identity: the input equals the output it is wired to
  (u = y, no sign). Signs belong to the blocks.
- The loop transfer at a break point follows the negative-feedback habit of
  Nyquist plots: with G(s) the transfer from a signal injected at the break to
  the signal returning there, ``L = -G`` and the return difference is ``1 + L``.
  A plain negative feedback loop ``u = -K y`` on a plant P gives ``L = K P``.
- Frequencies are angular [rad/s], phases in degrees, gains as ratios.

The models are continuous-time: a sampled loop (a controller at the
communication step h) behaves like this one for frequencies well below
pi / h; the delay of the step, h/2 on average, costs ``omega h / 2`` rad of
phase margin at crossover omega (0.3 deg at 10 rad/s for h = 1 ms).

(Over 400 lines: the model, its interconnection and the margins read from it are one topic,
with one set of sign conventions stated above.)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .errors import CosimError, UnknownNameError, suggest
from .naming import connection_pairs, split_name, wire

__all__ = ["LinearBlock", "connect", "loop_transfer", "margins", "Margins"]


def _names(names, what: str) -> tuple[str, ...]:
    names = tuple(str(n) for n in names)
    seen = set()
    for n in names:
        if n in seen:
            raise ValueError(f"{what} name {n!r} appears twice")
        seen.add(n)
    return names


def _matrix(value, shape: tuple[int, int], what: str) -> np.ndarray:
    a = np.array(value, dtype=float)
    if a.size == 0:
        a = a.reshape(shape)
    if a.shape != shape:
        raise ValueError(f"{what} has shape {a.shape}, expected {shape} (from the numbers of states, "
                         f"inputs and outputs)")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} has non-finite entries")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, init=False, eq=False)
class LinearBlock:
    """A continuous-time linear state-space model with named signals.

    Parameters
    ----------
    A, B, C, D : array_like
        (n, n), (n, m), (p, n), (p, m) with n states, m inputs, p outputs;
        ``D=None`` is zero. Units: those of the named signals per second
        (A, B) and per unit (C, D).
    states, inputs, outputs : sequence of str
        Names, unique within each group. In a :func:`connect` result they are
        ``"block.name"``.

    The arrays are copied and read-only: a LinearBlock is a value.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]

    def __init__(self, A, B, C, D=None, *, states: Sequence[str], inputs: Sequence[str], outputs: Sequence[str]):
        states, inputs, outputs = _names(states, "state"), _names(inputs, "input"), _names(outputs, "output")
        n, m, p = len(states), len(inputs), len(outputs)
        set_ = object.__setattr__
        set_(self, "states", states)
        set_(self, "inputs", inputs)
        set_(self, "outputs", outputs)
        set_(self, "A", _matrix(A, (n, n), "A"))
        set_(self, "B", _matrix(B, (n, m), "B"))
        set_(self, "C", _matrix(C, (p, n), "C"))
        set_(self, "D", _matrix(np.zeros((p, m)) if D is None else D, (p, m), "D"))

    def __repr__(self) -> str:
        return (f"LinearBlock({len(self.states)} states, inputs {list(self.inputs)}, "
                f"outputs {list(self.outputs)})")

    # -- analysis ------------------------------------------------------------------------------

    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of A [1/s], sorted by |imag| then real part (conjugate pairs adjacent)."""
        eig = np.linalg.eigvals(self.A) if self.A.size else np.empty(0, complex)
        return eig[np.lexsort((eig.imag, eig.real, np.abs(eig.imag)))]

    def is_stable(self) -> bool:
        """All eigenvalues strictly in the left half plane."""
        return bool(self.A.size == 0 or np.linalg.eigvals(self.A).real.max() < 0.0)

    def _index(self, names, table: tuple[str, ...], kind: str) -> list[int]:
        if names is None:
            return list(range(len(table)))
        names = [names] if isinstance(names, str) else list(names)
        out = []
        for name in names:
            if name not in table:
                raise UnknownNameError(f"no {kind} {name!r}." + suggest(name, table, f"{kind}s"))
            out.append(table.index(name))
        return out

    def select(self, inputs: str | Sequence[str] | None = None,
               outputs: str | Sequence[str] | None = None) -> "LinearBlock":
        """The same states with only the named inputs and outputs (in the order given)."""
        i = self._index(inputs, self.inputs, "input")
        o = self._index(outputs, self.outputs, "output")
        return LinearBlock(self.A, self.B[:, i], self.C[o], self.D[np.ix_(o, i)], states=self.states,
                           inputs=[self.inputs[k] for k in i], outputs=[self.outputs[k] for k in o])

    def frequency_response(self, omega, inputs: str | Sequence[str] | None = None,
                           outputs: str | Sequence[str] | None = None) -> np.ndarray:
        """``C (j omega I - A)^-1 B + D`` at angular frequencies `omega` [rad/s].

        Returns
        -------
        numpy.ndarray of complex
            Shape ``(len(omega), outputs, inputs)``; with one named input and one
            named output (strings), shape ``(len(omega),)``.
        """
        sub = self.select(inputs, outputs)
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        n = len(sub.states)
        if n == 0:
            g = np.broadcast_to(sub.D, (len(omega), *sub.D.shape)).astype(complex)
        else:
            # one batched solve; the Hessenberg form would save a factor ~n for very large n
            shifted = 1j * omega[:, None, None] * np.eye(n) - sub.A
            g = sub.C @ np.linalg.solve(shifted, np.broadcast_to(sub.B, (len(omega), *sub.B.shape))) + sub.D
        if isinstance(inputs, str) and isinstance(outputs, str):
            return g[:, 0, 0]
        return g

    def dc_gain(self) -> np.ndarray:
        """``D - C A^-1 B`` (p, m); raises CosimError when A is singular (an integrator)."""
        if not self.states:
            return self.D.copy()
        try:
            return self.D - self.C @ np.linalg.solve(self.A, self.B)
        except np.linalg.LinAlgError:
            raise CosimError("dc_gain: A is singular (the block integrates), the gain at 0 rad/s is infinite") from None


# -- interconnection ---------------------------------------------------------------------------


def connect(blocks: Mapping[str, LinearBlock], connections, *, inputs: Sequence[str] | None = None,
            outputs: Sequence[str] | None = None) -> LinearBlock:
    """The interconnection of linear blocks as one LinearBlock.

    Parameters
    ----------
    blocks : mapping of name -> LinearBlock
    connections : mapping ``"block.output" -> "block.input"`` (or a list of inputs), or pairs
        A scenario's ``[connections]`` table; checked like the master's (unknown names
        with suggestions, an input driven twice).
    inputs, outputs : sequence of "block.signal", optional
        The result's inputs (among the inputs no connection drives; default all of them,
        in block order) and outputs (any block output; default all).

    Returns
    -------
    LinearBlock
        States ``"block.state"`` (block order), inputs and outputs ``"block.signal"``.

    Raises
    ------
    CosimError
        An algebraic loop that has no solution: with the blocks' feed-through ``D`` the
        connected outputs must satisfy ``(I - D_loop) y = ...`` and that matrix is singular
        (for example a unit gain fed back on itself).
    """
    names = list(blocks)
    for name, blk in blocks.items():
        if not isinstance(blk, LinearBlock):
            raise TypeError(f"block {name!r} is a {type(blk).__name__}, not a LinearBlock")
    sources = wire(connections, {b: blk.outputs for b, blk in blocks.items()},
                   {b: blk.inputs for b, blk in blocks.items()})

    def offsets(sizes):
        out, k = {}, 0
        for b, size in zip(names, sizes):
            out[b] = k
            k += size
        return out, k

    xo, n = offsets([len(blocks[b].states) for b in names])
    uo, m = offsets([len(blocks[b].inputs) for b in names])
    yo, p = offsets([len(blocks[b].outputs) for b in names])
    a = np.zeros((n, n))
    b_ = np.zeros((n, m))
    c = np.zeros((p, n))
    d = np.zeros((p, m))
    for name in names:
        blk = blocks[name]
        xs = slice(xo[name], xo[name] + len(blk.states))
        us = slice(uo[name], uo[name] + len(blk.inputs))
        ys = slice(yo[name], yo[name] + len(blk.outputs))
        a[xs, xs], b_[xs, us], c[ys, xs], d[ys, us] = blk.A, blk.B, blk.C, blk.D

    # stacked inputs u = L y + E w: L routes outputs to connected inputs, E the free inputs w
    wiring = np.zeros((m, p))
    for (tb, ts), (sb, ss) in sources.items():
        wiring[uo[tb] + blocks[tb].inputs.index(ts), yo[sb] + blocks[sb].outputs.index(ss)] = 1.0
    free = [f"{b}.{s}" for b in names for s in blocks[b].inputs if (b, s) not in sources]
    if inputs is None:
        inputs = free
    else:
        inputs = list(inputs)
        for ref in inputs:
            if ref not in free:
                blk, sig = split_name(ref)
                why = "is driven by a connection" if (blk, sig) in sources else "is not a block input"
                raise CosimError(f"connect: input {ref!r} {why}." + suggest(ref, free, "free inputs"))
    select = np.zeros((m, len(inputs)))
    for j, ref in enumerate(inputs):
        blk, sig = split_name(ref)
        select[uo[blk] + blocks[blk].inputs.index(sig), j] = 1.0

    # y = C x + D (L y + E w)  ->  y = (I - D L)^-1 (C x + D E w)
    loop = np.eye(p) - d @ wiring
    if np.linalg.cond(loop) > 1e12:
        raise CosimError("connect: the connections close an algebraic loop through the blocks' direct "
                         "feed-through (D) that has no unique solution (I - D_loop is singular)")
    solve = np.linalg.solve(loop, np.hstack([c, d @ select]))
    cy, dy = solve[:, :n], solve[:, n:]
    a_cl = a + b_ @ wiring @ cy
    b_cl = b_ @ (wiring @ dy + select)

    all_outputs = [f"{b}.{s}" for b in names for s in blocks[b].outputs]
    if outputs is None:
        rows = list(range(p))
    else:
        rows = []
        for ref in outputs:
            if ref not in all_outputs:
                raise UnknownNameError(f"connect: no block output {ref!r}." + suggest(ref, all_outputs, "outputs"))
            rows.append(all_outputs.index(ref))
    states = [f"{b}.{s}" for b in names for s in blocks[b].states]
    return LinearBlock(a_cl, b_cl, cy[rows], dy[rows], states=states, inputs=inputs,
                       outputs=[all_outputs[r] for r in rows])


def loop_transfer(blocks: Mapping[str, LinearBlock], connections, at: str) -> LinearBlock:
    """The loop transfer L(s) of the interconnection broken at one signal (SISO).

    Parameters
    ----------
    blocks, connections
        As :func:`connect`.
    at : str
        Where to break: a connected input ``"block.input"`` (that one wire is cut), or a
        connection source ``"block.output"`` (every wire it drives is cut).

    Returns
    -------
    LinearBlock
        One input (named `at`) and one output (the source of the cut wires), with
        ``L = -G`` where G is the transfer from the injected signal to the returning one:
        the closed loop is stable when ``1 + L`` has no zeros in the right half plane
        (Nyquist), as for a negative-feedback loop. Feed it to :func:`margins`.
    """
    pairs = connection_pairs(connections)
    targets = [dst for _, dst in pairs]
    sources = [src for src, _ in pairs]
    if at in targets:
        cut = [k for k, (_, dst) in enumerate(pairs) if dst == at]
        source = pairs[cut[0]][0]
    elif at in sources:
        cut = [k for k, (src, _) in enumerate(pairs) if src == at]
        source = at
    else:
        raise UnknownNameError(f"loop_transfer: {at!r} is neither a connected input nor a connection source."
                               + suggest(at, set(targets) | set(sources), "connected signals"))
    kept = [pr for k, pr in enumerate(pairs) if k not in cut]
    injected = [pairs[k][1] for k in cut]
    sys = connect(blocks, kept, inputs=injected, outputs=[source])
    b = sys.B.sum(axis=1, keepdims=True)  # one injected signal drives every cut input
    d = sys.D.sum(axis=1, keepdims=True)
    return LinearBlock(sys.A, b, -sys.C, -d, states=sys.states, inputs=[at], outputs=[source])


# -- margins -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Margins:
    """Stability margins of a loop transfer L (negative-feedback convention, see :func:`loop_transfer`).

    Attributes
    ----------
    gain_margin : float
        Factor on L that brings the Nyquist curve to -1 at the phase crossover closest to
        instability (``inf`` when L never crosses the negative real axis). Below 1: a gain
        *reduction* by that factor destabilizes (a conditionally stable loop).
    gain_margin_frequency : float
        That phase crossover [rad/s] (nan when none).
    phase_margin : float
        ``180 + angle L(j w_c)`` [deg] at the gain crossover (|L| = 1) with the smallest
        margin (``inf`` when |L| never crosses 1).
    phase_margin_frequency : float
        That gain crossover [rad/s] (nan when none).
    sensitivity_peak : float
        ``Ms = max |1 / (1 + L)|``; ``1 / Ms`` is the shortest distance from the Nyquist
        curve to -1 (Ms <= 2, i.e. 6 dB, is the usual robustness target).
    sensitivity_peak_frequency : float
        [rad/s]
    complementary_peak : float
        ``Mt = max |L / (1 + L)|``.
    complementary_peak_frequency : float
        [rad/s]
    closed_loop_stable : bool
        The closed loop ``1 + L`` has all poles in the left half plane (from the
        state-space model, not from the plot: margins of an unstable loop mean little).
    gain_crossovers, phase_crossovers : tuple of float
        Every gain (|L| = 1) and phase (angle L = -180 deg) crossover found [rad/s].
    """

    gain_margin: float
    gain_margin_frequency: float
    phase_margin: float
    phase_margin_frequency: float
    sensitivity_peak: float
    sensitivity_peak_frequency: float
    complementary_peak: float
    complementary_peak_frequency: float
    closed_loop_stable: bool
    gain_crossovers: tuple[float, ...]
    phase_crossovers: tuple[float, ...]

    @property
    def gain_margin_db(self) -> float:
        """`gain_margin` in dB."""
        return 20.0 * math.log10(self.gain_margin) if self.gain_margin > 0 else -math.inf


def _frequency_grid(sys: LinearBlock, points_per_decade: int) -> np.ndarray:
    """Log grid over the block's dynamics, plus each lightly damped pole's frequency and its
    half-power neighbours, so that no resonance peak falls between grid points."""
    eig = np.linalg.eigvals(sys.A) if sys.states else np.empty(0, complex)
    mags = np.abs(eig[np.abs(eig) > 0])
    lo, hi = (mags.min() / 100.0, mags.max() * 100.0) if mags.size else (1e-2, 1e2)
    grid = [np.logspace(math.log10(lo), math.log10(hi), int(points_per_decade * math.log10(hi / lo)) + 2)]
    res = eig[(eig.imag > 0)]
    if res.size:
        w = res.imag
        width = np.maximum(np.abs(res.real), 1e-12 * w)
        grid.append(np.concatenate([w, w - width, w + width, np.abs(res)]))
    grid = np.concatenate(grid)
    return np.unique(grid[grid > 0])


def _roots(f, w: np.ndarray, values: np.ndarray) -> list[float]:
    """Zeros of a real function of frequency bracketed by sign changes on the grid (brentq in log w)."""
    from scipy.optimize import brentq

    roots = []
    for k in np.nonzero(np.signbit(values[:-1]) != np.signbit(values[1:]))[0]:
        if values[k] == 0.0:
            roots.append(float(w[k]))
            continue
        x = brentq(lambda lw: f(math.exp(lw)), math.log(w[k]), math.log(w[k + 1]), xtol=1e-14, rtol=1e-13)
        roots.append(math.exp(x))
    return roots


def _peak(f, w: np.ndarray, values: np.ndarray) -> tuple[float, float]:
    """Maximum of f over frequency: the grid maximum refined between its neighbours."""
    from scipy.optimize import minimize_scalar

    k = int(np.argmax(values))
    best = (float(values[k]), float(w[k]))
    if 0 < k < len(w) - 1:
        r = minimize_scalar(lambda lw: -f(math.exp(lw)), bounds=(math.log(w[k - 1]), math.log(w[k + 1])),
                            method="bounded", options={"xatol": 1e-12})
        if -r.fun > best[0]:
            best = (float(-r.fun), float(math.exp(r.x)))
    return best


def margins(loop: LinearBlock, omega=None, points_per_decade: int = 100) -> Margins:
    """Gain and phase margins and sensitivity peaks of a SISO loop transfer.

    Parameters
    ----------
    loop : LinearBlock
        One input, one output: L(s) in the negative-feedback convention
        (:func:`loop_transfer` gives it for a connection table).
    omega : array_like, optional
        Frequency grid [rad/s]; default a log grid from 1/100 of the slowest to 100 times
        the fastest pole of L with `points_per_decade`, plus every oscillatory pole's
        frequency. Crossovers are refined between grid points (Brent), peaks by a bounded
        search; a feature narrower than the grid spacing between two points may be missed.

    Returns
    -------
    Margins
    """
    if len(loop.inputs) != 1 or len(loop.outputs) != 1:
        raise CosimError(f"margins: the loop transfer must have one input and one output, got "
                         f"{len(loop.inputs)} and {len(loop.outputs)} (use loop_transfer)")
    w = _frequency_grid(loop, points_per_decade) if omega is None else np.unique(np.asarray(omega, float))
    if w.size < 2 or not np.all(w > 0):
        raise ValueError("margins: omega must hold at least two frequencies > 0 rad/s")
    u, y = loop.inputs[0], loop.outputs[0]

    def resp(x):
        return loop.frequency_response(np.atleast_1d(x), u, y)

    L = resp(w)

    def one(x):
        return complex(resp(x)[0])

    # gain crossovers: |L| = 1; phase crossovers: L on the negative real axis (Im L = 0, Re L < 0)
    gain_x = _roots(lambda x: math.log(abs(one(x))), w, np.log(np.abs(L) + 1e-300))
    phase_x = [x for x in _roots(lambda x: one(x).imag, w, L.imag) if one(x).real < 0.0]
    pm, pm_w = math.inf, math.nan
    for x in gain_x:
        margin = (math.degrees(np.angle(one(x))) + 180.0 + 180.0) % 360.0 - 180.0
        if abs(margin) < abs(pm):
            pm, pm_w = margin, x
    gm, gm_w = math.inf, math.nan
    for x in phase_x:
        g = -1.0 / one(x).real
        if abs(math.log(g)) < abs(math.log(gm)):
            gm, gm_w = g, x
    ms, ms_w = _peak(lambda x: abs(1.0 / (1.0 + one(x))), w, np.abs(1.0 / (1.0 + L)))
    mt, mt_w = _peak(lambda x: abs(one(x) / (1.0 + one(x))), w, np.abs(L / (1.0 + L)))
    # closed loop u = -y_L: x' = A x - B (1 + D)^-1 C x
    d = float(loop.D[0, 0])
    if abs(1.0 + d) < 1e-12:
        raise CosimError("margins: 1 + L(inf) = 0, the closed loop is an algebraic loop without solution")
    a_cl = loop.A - np.outer(loop.B[:, 0], loop.C[0]) / (1.0 + d)
    stable = bool(a_cl.size == 0 or np.linalg.eigvals(a_cl).real.max() < 0.0)
    return Margins(gm, gm_w, pm, pm_w, ms, ms_w, mt, mt_w, stable, tuple(gain_x), tuple(phase_x))

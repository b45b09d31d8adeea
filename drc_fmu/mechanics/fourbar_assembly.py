"""Finite-element layout of the ERLS four-bar: DOF numbering and constant stacks.

Everything here is computed once per parameter set.  The configuration
dependence of the model is carried by a short coefficient vector built from
the link angles (see `trig_rows`), so that

    M(q) = sum_k coef_k(q) * M_stack[k]        (same for K, and for d/dq)

with ``coef = (1, cos phi_l, sin phi_l, cos 2phi_l, sin 2phi_l for l = 0..2)``.

Full nodal vector ``b`` (size N): free (elastic) DOFs first, then the five
ERLS-constrained ones ``(A_x, A_y, A_theta(crank root), D_x, D_y)``.
Translations of joints B and C are shared by the links meeting there, their
rotations are not.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from . import fem

N_COEF = 13          # 1 + 4 trig terms per link
# list -> float64 buffer is ~3x faster through struct than through np.array
_PACK = {order: struct.Struct(f"{order * N_COEF + 18}d") for order in (2, 3)}


@dataclass(frozen=True)
class Layout:
    """DOF numbering of the assembled four-bar.

    Attributes
    ----------
    n_full, n_free : int
        Size of the full nodal vector and number of free elastic DOFs (e).
    link_nodes : tuple of numpy.ndarray
        Per link, (n_el + 1, 3) global indices (x, y, theta) of its nodes,
        ordered from the link origin (A, B, D) to its tip (B, C, C).
    sensitivity_map : numpy.ndarray
        (N, 9) constant G with S = G @ z(q), see `FourBar.sensitivity`.
    gravity_field : numpy.ndarray
        (N,) unit downward translation field (0, -1, 0 per node).
    """

    n_full: int
    n_free: int
    link_nodes: tuple
    sensitivity_map: np.ndarray
    gravity_field: np.ndarray


def build_layout(elements, lengths) -> Layout:
    """Number the DOFs for ``elements = (n_crank, n_coupler, n_follower)``.

    Parameters
    ----------
    elements : tuple of int
        Elements per link (crank, coupler, follower).
    lengths : tuple of float
        Link lengths (crank, coupler, follower) [m].

    Returns
    -------
    Layout
    """
    info = []          # raw DOF -> (kind, link, fraction); kind in 'x', 'y', 't'
    fixed = set()

    def new(kind, link, frac, constrained=False):
        info.append((kind, link, frac))
        if constrained:
            fixed.add(len(info) - 1)
        return len(info) - 1

    n1, n2, n3 = elements
    crank = []
    for i in range(n1 + 1):
        root = i == 0
        crank.append([new("x", 0, i / n1, root), new("y", 0, i / n1, root),
                      new("t", 0, i / n1, root)])
    follower = []
    for k in range(n3 + 1):
        root = k == 0
        follower.append([new("x", 2, k / n3, root), new("y", 2, k / n3, root),
                         new("t", 2, k / n3)])
    coupler = []
    for j in range(n2 + 1):
        if j == 0:
            xy = crank[-1][:2]                 # B belongs to the crank
        elif j == n2:
            xy = follower[-1][:2]              # C belongs to the follower
        else:
            xy = [new("x", 1, j / n2), new("y", 1, j / n2)]
        coupler.append(xy + [new("t", 1, j / n2)])

    n_full = len(info)
    order = [i for i in range(n_full) if i not in fixed] + sorted(
        fixed, key=lambda i: (info[i][1], "xyt".index(info[i][0])))
    new_index = np.empty(n_full, dtype=int)
    new_index[order] = np.arange(n_full)
    n_free = n_full - len(fixed)

    G = np.zeros((n_full, 9))
    grav = np.zeros(n_full)
    for raw, (kind, link, frac) in enumerate(info):
        row = new_index[raw]
        if kind == "t":
            G[row, 3 * link + 2] = 1.0
            continue
        col = 0 if kind == "x" else 1
        G[row, 3 * link + col] += frac * lengths[link]
        if link == 1:                           # coupler origin B moves with the crank
            G[row, col] += lengths[0]
        if kind == "y":
            grav[row] = -1.0
    nodes = tuple(new_index[np.array(n, dtype=int)] for n in (crank, coupler, follower))
    return Layout(n_full, n_free, nodes, G, grav)


def link_matrix(layout: Layout, link: int, elem_local: np.ndarray, phi: float) -> np.ndarray:
    """Full (N, N) matrix of one link's elements rotated to angle ``phi`` [rad]."""
    out = np.zeros((layout.n_full, layout.n_full))
    glob = fem.to_global(elem_local, phi)
    nodes = layout.link_nodes[link]
    for k in range(len(nodes) - 1):
        idx = np.concatenate([nodes[k], nodes[k + 1]])
        out[np.ix_(idx, idx)] += glob
    return out


def matrix_stack(layout: Layout, elem_locals, constant: np.ndarray) -> np.ndarray:
    """Stack (N_COEF, N, N) of constant matrices for `trig_rows` coefficients.

    Parameters
    ----------
    elem_locals : sequence of numpy.ndarray
        Per link, its (6, 6) local element matrix (uniform mesh per link).
    constant : numpy.ndarray
        (N, N) configuration-independent part (lumped masses, inertias).
    """
    n = layout.n_full
    stack = np.zeros((N_COEF, n, n))
    stack[0] = constant
    for link, a_loc in enumerate(elem_locals):
        coef = fem.trig2_coefficients(lambda p: link_matrix(layout, link, a_loc, p))
        stack[0] += coef[0]
        stack[1 + 4 * link:5 + 4 * link] = coef[1:]
    return stack


def trig_rows(c, s, w, a, order: int) -> np.ndarray:
    """Coefficient rows of ``(1, cos phi, sin phi, cos 2phi, sin 2phi)`` per link.

    Parameters
    ----------
    c, s, w, a : sequence of float
        Per link cos phi, sin phi, dphi/dq, d2phi/dq2.
    order : int
        1, 2 or 3 rows: value, d/dq, d2/dq2.

    Returns
    -------
    numpy.ndarray
        (order, N_COEF).
    """
    # plain Python floats then one array: this runs in the integrator's inner loop
    r0, r1, r2 = [1.0], [0.0], [0.0]
    for cl, sl, wl, al in zip(c, s, w, a):
        c2, s2 = cl * cl - sl * sl, 2.0 * cl * sl
        r0 += (cl, sl, c2, s2)
        r1 += (-sl * wl, cl * wl, -2.0 * s2 * wl, 2.0 * c2 * wl)
        if order > 2:
            w2 = wl * wl
            r2 += (-cl * w2 - sl * al, -sl * w2 + cl * al,
                   -4.0 * c2 * w2 - 2.0 * s2 * al, -4.0 * s2 * w2 + 2.0 * c2 * al)
    return np.array((r0, r1, r2)[:order])


def sensitivity_z(c, s, w, a) -> np.ndarray:
    """(9, 2) link quantities z with ``[S, dS/dq] = G @ z`` (see `build_layout`).

    Per link: ``d/dq`` and ``d2/dq2`` of ``(cos phi, sin phi, phi)``.
    """
    z = []
    for cl, sl, wl, al in zip(c, s, w, a):
        w2 = wl * wl
        z += (-wl * sl, -al * sl - w2 * cl, wl * cl, al * cl - w2 * sl, wl, al)
    return np.array(z).reshape(9, 2)


def configuration(trig, order: int) -> tuple[np.ndarray, np.ndarray]:
    """`trig_rows` and `sensitivity_z` from one array (the inner loop's hot path).

    Parameters
    ----------
    trig : tuple of float
        Output of `drc_fmu.mechanics.kinematics.link_trig`.
    order : int
        2 or 3 coefficient rows.

    Returns
    -------
    (rows, z) : (numpy.ndarray (order, N_COEF), numpy.ndarray (9, 2))
    """
    c1, s1, c2, s2, c3, s3, w2, w3, a2, a3 = trig[:10]
    r0, r1, r2, z = [1.0], [0.0], [0.0], []
    for cl, sl, wl, al in ((c1, s1, 1.0, 0.0), (c2, s2, w2, a2), (c3, s3, w3, a3)):
        cc, ss = cl * cl - sl * sl, 2.0 * cl * sl
        dc, ds, ww = -sl * wl, cl * wl, wl * wl
        ddc, dds = -al * sl - ww * cl, al * cl - ww * sl
        r0 += (cl, sl, cc, ss)
        r1 += (dc, ds, -2.0 * ss * wl, 2.0 * cc * wl)
        if order > 2:
            r2 += (ddc, dds, -4.0 * cc * ww - 2.0 * ss * al, -4.0 * ss * ww + 2.0 * cc * al)
        z += (dc, ddc, ds, dds, wl, al)
    flat = np.frombuffer(_PACK[order].pack(*r0, *r1, *(r2 if order > 2 else ()), *z))
    k = order * N_COEF
    return flat[:k].reshape(order, N_COEF), flat[k:].reshape(9, 2)


def gauge_stack(layout: Layout, link: int, frac: float, length: float,
                n_el: int, half_thickness: float) -> np.ndarray:
    """Constant rows (3, n_free) giving strain = R0 + cos(phi) Rc + sin(phi) Rs.

    Surface strain on the local +y face, ``-(h/2) w''``, with ``w`` the local
    transverse displacement ``-sin(phi) x + cos(phi) y``.  A gauge exactly on
    an interior node averages the curvature of the two adjacent elements
    (the Hermite curvature jumps there).
    """
    le = length / n_el
    pos = frac * n_el
    k = min(int(np.floor(pos)), n_el - 1)
    xi = pos - k
    pieces = [(k, xi)]
    if abs(xi) < 1e-12 and k > 0:
        pieces.append((k - 1, 1.0))
    elif abs(xi - 1.0) < 1e-12 and k < n_el - 1:
        pieces.append((k + 1, 0.0))
    rows = np.zeros((3, layout.n_full))
    nodes = layout.link_nodes[link]
    for elem, x in pieces:
        b = -half_thickness * fem.hermite_curvature_row(x, le) / len(pieces)
        for node, (bv, bt) in zip((nodes[elem], nodes[elem + 1]), ((b[0], b[1]), (b[2], b[3]))):
            ix, iy, it = node
            rows[0, it] += bt          # rotations pass through unrotated
            rows[1, iy] += bv          # cos(phi) * y
            rows[2, ix] -= bv          # -sin(phi) * x
    return rows[:, :layout.n_free]

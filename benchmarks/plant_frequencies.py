"""Clamped-crank natural frequencies of the ERLS four-bar at the paper's q_e (PAPER_Q_E = 0.35 rad).

Prints the first six eigenfrequencies of eig(K_EE, M_EE) (crank angle held,
i.e. an infinitely stiff servo) for the paper's 1/2/2 mesh, the plant's default
mesh and refined meshes, the free-crank frequencies of the full linearized model
on the paper's mesh (no servo, gravity stiffness K_RR only), and the imaginary
parts of the paper's Table 2 (closed loop with servo and DRC "b", so only
roughly comparable).

With the default plant (geometric stiffness and curvature stiffening on) the clamped-crank stiffness is
the tangent at the gravity-loaded static equilibrium; ``--without-geometric-stiffness`` gives the linear
model's (both terms off).

Usage: python benchmarks/plant_frequencies.py [--q ANGLE] [--without-geometric-stiffness]
"""

import argparse

import numpy as np
import scipy.linalg

from drc_fmu.mechanics.fourbar import FourBar, FourBarParams
from drc_fmu.mechanics.fourbar_params import PAPER_ELEMENTS, PAPER_Q_E

PAPER_TABLE2_IMAG = np.array([70.436, 229.33, 324.10, 956.52, 1347.6, 1438.7])
MESHES = tuple(dict.fromkeys((PAPER_ELEMENTS, FourBarParams().elements, (2, 4, 4), (8, 8, 8), (16, 16, 16))))


def free_crank_frequencies(model, q, n=6):
    """Lowest n |omega| [rad/s] of the linearized model with the crank free."""
    M, _, K = model.linearize(q).matrices()
    lam = scipy.linalg.eigh(K, M, eigvals_only=True)
    return np.sort(np.sqrt(np.abs(lam)))[:n], lam


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--q", type=float, default=PAPER_Q_E)
    ap.add_argument("--without-geometric-stiffness", action="store_true")
    args = ap.parse_args()
    geometric = not args.without_geometric_stiffness
    terms = {"geometric_stiffness": geometric, "curvature_stiffening": geometric}
    table = {m: FourBar(elements=m, **terms).clamped_crank_frequencies(args.q, 6) for m in MESHES}
    free, lam = free_crank_frequencies(FourBar(elements=PAPER_ELEMENTS, **terms), args.q)
    head = " ".join(f"{'/'.join(map(str, m)):>10s}" for m in MESHES)
    print(f"clamped-crank frequencies at q = {args.q} rad [rad/s], geometric stiffness and curvature "
          f"stiffening {'on' if geometric else 'off'}")
    print(f"mode {head} {'paper T2':>10s} {'1/2/2 / T2':>10s} {'free crank':>10s}")
    for i in range(6):
        row = " ".join(f"{table[m][i]:10.1f}" for m in MESHES)
        print(f"{i + 1:4d} {row} {PAPER_TABLE2_IMAG[i]:10.1f} "
              f"{table[PAPER_ELEMENTS][i] / PAPER_TABLE2_IMAG[i]:10.3f} {free[i]:10.1f}")
    conv = table[(16, 16, 16)]
    for mesh, label in ((PAPER_ELEMENTS, "paper"), (FourBarParams().elements, "default")):
        err = np.abs(table[mesh] / conv - 1) * 100
        print(f"{label} mesh {'/'.join(map(str, mesh))} error vs 16/16/16 [%]: " + " ".join(f"{x:.1f}" for x in err))
    print(f"free crank: lowest eigenvalue of (K, M) = {lam.min():.4g} (rad/s)^2 "
          f"({'gravity-stable' if lam.min() > 0 else 'gravity-unstable'} rigid mode)")


if __name__ == "__main__":
    main()

"""Micro-benchmark of the ERLS four-bar model calls (on the paper's mesh 1/2/2 unless --mesh).

Prints microseconds per call of `FourBar.evaluate`, `tangent`, `strains` and
`strain_rows`, and the ratio to a naive baseline measured in the same process:
assembling M(q) and K(q) element by element with `fem.to_global` (what the
trig-polynomial stacks replace).  Also prints the per-step budget of an
implicit integrator at a 1 ms step (3 evaluate + 1 tangent + one 16x16 solve).

Usage: python benchmarks/bench_model.py [--mesh 1 2 2] [--repeat 20000]
"""

import argparse
import timeit

import numpy as np

from drc_fmu.mechanics import fem
from drc_fmu.mechanics.fourbar import FourBar
from drc_fmu.mechanics.fourbar_params import PAPER_ELEMENTS, PAPER_Q_E


def naive_assembly(model, q):
    """Element-by-element M(q), K(q): the baseline the stacks replace."""
    p, lay = model.params, model.layout
    kin = model.kinematics(q)
    n = lay.n_full
    M, K = np.zeros((n, n)), np.zeros((n, n))
    for link, (L, n_el) in enumerate(zip((p.crank, p.coupler, p.follower), p.elements)):
        mg = fem.to_global(fem.frame_mass_local(p.rho_a, L / n_el), kin.phi[link])
        kg = fem.to_global(fem.frame_stiffness_local(p.EA, p.EI, L / n_el), kin.phi[link])
        nodes = lay.link_nodes[link]
        for k in range(n_el):
            idx = np.concatenate([nodes[k], nodes[k + 1]])
            M[np.ix_(idx, idx)] += mg
            K[np.ix_(idx, idx)] += kg
    return M, K


def per_call_us(fn, repeat):
    best = min(timeit.repeat(fn, number=repeat, repeat=3))
    return best / repeat * 1e6


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", type=int, nargs=3, default=PAPER_ELEMENTS)
    ap.add_argument("--repeat", type=int, default=20000)
    args = ap.parse_args()
    fb = FourBar(elements=tuple(args.mesh))
    rng = np.random.default_rng(0)
    e = fb.n_elastic
    q, qd = PAPER_Q_E, 1.2
    u, ud = rng.normal(size=e) * 1e-4, rng.normal(size=e) * 1e-2
    m_gen, f = fb.evaluate(q, qd, u, ud)
    rep = args.repeat
    t_eval = per_call_us(lambda: fb.evaluate(q, qd, u, ud), rep)
    t_tan = per_call_us(lambda: fb.tangent(q, qd, u, ud), rep)
    t_str = per_call_us(lambda: fb.strains(q, u), rep)
    t_rows = per_call_us(lambda: fb.strain_rows(q), rep)
    t_solve = per_call_us(lambda: np.linalg.solve(m_gen, f), rep)
    t_naive = per_call_us(lambda: naive_assembly(fb, q), max(rep // 10, 100))
    print(f"mesh {tuple(args.mesh)}: e = {e}, n = {fb.n_dof}")
    print(f"{'call':28s} {'us/call':>9s} {'vs naive M,K assembly':>22s}")
    for name, t in (("evaluate", t_eval), ("tangent", t_tan), ("strains", t_str),
                    ("strain_rows", t_rows), ("np.linalg.solve (n x n)", t_solve),
                    ("naive M,K assembly (baseline)", t_naive)):
        print(f"{name:28s} {t:9.1f} {t_naive / t:21.1f}x")
    step = 3 * t_eval + t_tan + t_solve + t_str
    print(f"implicit step budget (3 evaluate + tangent + solve + strains): {step:.0f} us "
          f"-> {1000.0 / step:.1f}x real time at a 1 ms step (model calls only)")


if __name__ == "__main__":
    main()

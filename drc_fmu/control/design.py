"""DRC design: M_ER from the linearized four-bar, gain signs, default parameter sets.

The paper (section 4.1) uses G(s) = [k_C1 k_C3; 0 0] s/(s + I_cut): one gain
per gauge acting along one direction of the elastic coordinates. Here
G0 = g [k_crank, k_follower] with g = M_ER/|M_ER| (the only direction the rigid
motion can push, DESIGN.md section 3), and the three controllers keep the
paper's gain ratios 160 : 125 : 100 with I_cut = 0.15 rad/s, Omega = I,
psi = 1e-4.

Sign rule (why k_crank < 0 < k_follower for this linkage)
--------------------------------------------------------
With q_ref*(t) = q_ref(t - tau) ~ q_ref(t) - beta tau (eq. (9)) the DRC adds
the force M_ER beta tau'' to the elastic equations (eq. (10)), and at the
modal frequencies (>> I_cut) tau'' ~ -K(beta) eps'. Projected on a
mass-normalized mode phi with eps = C phi eta, the added modal force is

    -(phi^T M_ER) beta K(beta) (C phi) eta'
      = -(phi^T M_ER)(M_ER^T Omega g) beta^2/(beta^2 m2 + psi) (k . C phi) eta',

a damping force when (phi^T M_ER)(M_ER^T Omega g) k_i (C_i phi) > 0 for each
gauge i. So sign(k_i) = sign((phi_1^T M_ER)(M_ER^T Omega g)(C_i phi_1)) for
the dominant mode phi_1 of (K_EE, M_EE) (the lowest: it carries ~all of the
strain response to crank acceleration). For g = M_ER/|M_ER| this is the
rule sign((phi_1^T g)(C_i phi_1)). The sign of phi_1 cancels.

Gain scale (the paper's gain units are unknown)
-----------------------------------------------
For beta^2 m2 >> psi (all of the cruise) the added modal damping above is
c_add = (phi_1^T M_ER)(M_ER^T Omega g)/m2 sum_i k_i C_i phi_1, i.e. a damping
ratio zeta_add = c_add / (2 omega_1). The paper's Table 2 (controller "b")
has mode 1 at -2.75 +- 70.4i, zeta = 0.039, of which ~0.009 is structural:
matching that ("b" adds `ZETA_ADD_B` = 0.03, `gain_scale_for`) gives a scale
of 0.12, which proved far too timid in closed loop on the nonlinear plant
(peak tau 0.026 s, residual vibration 80 % *worse* than the inner loop alone).

`GAIN_SCALE` is therefore chosen in closed loop (`benchmarks/gain_scale_scan.py`,
nonlinear plant, default servo, 1 ms Jacobi coupling): the peak dynamic
strain reduction saturates at ~36 % from a scale of ~0.24 on, while the
residual vibration keeps improving with gain; but the raw gauge strains carry
the static gravity strain (~2.2e-4 on the crank), which the leaky integrator
of eq. (16) turns into delay at a rate -K(beta) eps_static, largest at small
beta, until l stalls (dl/dt -> 0) near the start of the motion. GAIN_SCALE =
0.48 is the largest scale of the scan at which controller "a" (the highest
gain) stays clear of that stall (peak tau "a" 0.30 s; at 0.54 it is 0.79 s,
at 0.60 1.5 s). At 0.48, "b" adds zeta ~0.12 to mode 1 at cruise speed.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from .drc import N_ELASTIC, DRCParameters

PAPER_GAINS = {"a": 160.0, "b": 125.0, "c": 100.0}
"""k_C1 = k_C3 of the paper's controllers (section 4.1), units unstated."""

ZETA_ADD_B = 0.03
"""Modal damping ratio controller "b" adds to mode 1 (paper Table 2 minus structural)."""

GAIN_SCALE = 0.48
"""Gain per unit strain per paper gain unit: k_i = sign_i * GAIN_SCALE * PAPER_GAINS[name].

Chosen in closed loop (module docstring, `benchmarks/gain_scale_scan.py`):
the largest scale at which controller "a" does not stall. Retune here and
nowhere else.
"""

PAPER_MANEUVER = dict(q_start=0.0, q_end=0.7, t_start=0.5, t_motion=0.6,
                      profile="trapezoidal", accel_fraction=1.0 / 3.0)
"""Paper section 4.2: trapezoidal speed, 0 -> 0.7 rad in 0.6 s from t = 0.5 s."""

Q_E = 0.35
"""Linearization point [rad] (paper section 4.1)."""

DATA_FILE = Path(__file__).with_name("data") / "m_er_default.json"


# ------------------------------------------------------------ model data
def model_data(lin, g=None, omega=None):
    """Design quantities of a linearization (``drc_fmu.mechanics.fourbar.Linearization``).

    Returns
    -------
    dict
        ``M_ER`` (e,), ``omega_1`` [rad/s], ``phi1_M_ER`` = phi_1^T M_ER,
        ``C_phi1`` = strain of (crank, follower) per unit modal coordinate of
        the mass-normalized mode 1, and ``gain_signs`` (crank, follower).
    """
    from scipy.linalg import eigh

    M_ER = np.asarray(lin.M_ER, dtype=float)
    omega = np.ones_like(M_ER) if omega is None else np.asarray(omega, dtype=float)
    g = M_ER / np.linalg.norm(M_ER) if g is None else np.asarray(g, dtype=float)
    w2, phi = eigh(lin.K_EE, lin.M_EE)
    phi1 = phi[:, 0]
    c_phi1 = np.asarray(lin.strain_rows, dtype=float)[:2] @ phi1
    coupling = float(M_ER @ (omega * g))
    signs = np.sign(float(phi1 @ M_ER) * coupling * c_phi1)
    return {
        "q_e": float(lin.q),
        "M_ER": M_ER.tolist(),
        "omega_1": float(math.sqrt(w2[0])),
        "phi1_M_ER": float(phi1 @ M_ER),
        "C_phi1": c_phi1.tolist(),
        "gain_signs": signs.tolist(),
    }


def linearized_model_data(q_e=Q_E):
    """:func:`model_data` of ``drc_fmu.mechanics.fourbar.FourBar().linearize(q_e)``."""
    from ..mechanics.fourbar import FourBar

    return model_data(FourBar().linearize(q_e))


def load_model_data(path=DATA_FILE):
    """The stored model data (fast; no model build). See :func:`write_model_data`."""
    with open(path) as fh:
        data = json.load(fh)
    if len(data["M_ER"]) != N_ELASTIC:
        raise ValueError(f"{path}: M_ER has {len(data['M_ER'])} entries, expected e = {N_ELASTIC}")
    return data


def write_model_data(path=DATA_FILE, q_e=Q_E):
    """Regenerate the stored data from the four-bar model (``python -m drc_fmu.control.design --write``)."""
    data = {"_comment": "Generated by `python -m drc_fmu.control.design --write` from "
                        "drc_fmu.mechanics.fourbar.FourBar().linearize(q_e) (default parameters, "
                        "paper Table 1). Default FMU parameters are read from here so that "
                        "building the FMU does not need the FE model; tests/test_design.py "
                        "checks it still matches the model."}
    data.update(linearized_model_data(q_e))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2) + "\n")
    return data


# ------------------------------------------------------------------ gains
def added_damping_ratio(data, k_crank, k_follower, beta=None, psi=1e-4):
    """Mode-1 damping ratio the DRC adds at planned velocity beta [rad/s] (None: beta -> inf)."""
    M_ER = np.asarray(data["M_ER"], dtype=float)
    m2 = float(M_ER @ M_ER)
    coupling = float(np.linalg.norm(M_ER))          # M_ER^T Omega g for g = M_ER/|M_ER|, Omega = I
    factor = 1.0 if beta is None else beta ** 2 * m2 / (beta ** 2 * m2 + psi)
    c_add = data["phi1_M_ER"] * coupling / m2 * factor * float(
        np.dot([k_crank, k_follower], data["C_phi1"]))
    return c_add / (2.0 * data["omega_1"])


def gain_scale_for(data, zeta=ZETA_ADD_B, paper_gain=PAPER_GAINS["b"]):
    """GAIN_SCALE giving `zeta` of added mode-1 damping for a paper gain (beta -> inf)."""
    signs = np.asarray(data["gain_signs"], dtype=float)
    per_unit = added_damping_ratio(data, *(signs * paper_gain))
    return zeta / per_unit


def parameter_set(name="b", data=None, gain_scale=None, **overrides):
    """Default DRC parameters of controller `name` ("a", "b", "c") on the paper maneuver.

    Parameters
    ----------
    name : {"a", "b", "c"}
    data : dict, optional
        Model data (default: :func:`load_model_data`).
    gain_scale : float, optional
        Default `GAIN_SCALE`.
    **overrides
        Any `DRCParameters` field.
    """
    if name not in PAPER_GAINS:
        raise ValueError(f"controller name = {name!r} must be one of {sorted(PAPER_GAINS)}")
    data = load_model_data() if data is None else data
    scale = GAIN_SCALE if gain_scale is None else gain_scale
    s_crank, s_follower = data["gain_signs"]
    M_ER = np.asarray(data["M_ER"], dtype=float)
    params = DRCParameters(
        k_crank=s_crank * scale * PAPER_GAINS[name],
        k_follower=s_follower * scale * PAPER_GAINS[name],
        I_cut=0.15, psi=1e-4, M_ER=M_ER, Omega=np.ones_like(M_ER),
        g=M_ER / np.linalg.norm(M_ER), drc_enabled=True, sample_period=1e-3,
        **PAPER_MANEUVER)
    return replace(params, **overrides)


def fmu_start_values(params: DRCParameters):
    """``{FMI scalar name: value}`` for ``fmpy.simulate_fmu(start_values=...)``."""
    values = {}
    for key, value in params.as_dict().items():
        if key == "g" and value is None:
            value = (np.asarray(params.M_ER) / np.linalg.norm(params.M_ER)).tolist()
        if isinstance(value, list):
            values.update({f"{key}[{i + 1}]": float(v) for i, v in enumerate(value)})
        else:
            values[key] = value
    return values


def main(argv=None):
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"regenerate {DATA_FILE.name}")
    args = parser.parse_args(argv)
    data = write_model_data() if args.write else linearized_model_data()
    print(f"omega_1 = {data['omega_1']:.2f} rad/s, phi_1^T M_ER = {data['phi1_M_ER']:.4g}, "
          f"C phi_1 = {data['C_phi1']}, gain signs = {data['gain_signs']}")
    print(f"GAIN_SCALE for zeta_add(b) = {ZETA_ADD_B}: {gain_scale_for(data):.4g} (in use: {GAIN_SCALE})")
    for name in PAPER_GAINS:
        p = parameter_set(name, data)
        print(f"  {name}: k_crank = {p.k_crank:+.4g}, k_follower = {p.k_follower:+.4g}, "
              f"zeta_add = {added_damping_ratio(data, p.k_crank, p.k_follower):.4f}")


if __name__ == "__main__":
    main()

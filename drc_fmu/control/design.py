"""DRC design: M_ER from the linearized four-bar, gain signs, default parameter sets.

The paper (section 4.1) uses G(s) = [k_C1 k_C3; 0 0] s/(s + I_cut): one gain
per gauge acting along one direction of the elastic coordinates. Here
G0 = g [k_crank, k_follower] with g = M_ER/|M_ER| (the only direction the rigid
motion can push, docs/drc.md), and the three controllers keep the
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

from ..mechanics.fourbar_params import PAPER_ELEMENTS, PAPER_Q_E
from . import presets
from .parameters import DRCParameters, correction_gain_names, start_values
from .strain_maps import four_bar_maps, from_dict

N_ELASTIC = 15
"""e: elastic DOFs of the paper's four-bar design model (the stored M_ER)."""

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

DATA_FILE = Path(__file__).with_name("data") / "m_er_default.json"

MAPS_FILE = Path(__file__).with_name("data") / "strain_maps_default.json"
"""The nominal plant's strain maps (`write_maps`); tests/test_correction.py checks them against the model."""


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


def linearized_model_data(q_e=PAPER_Q_E):
    """:func:`model_data` of the paper's design model linearized at q_e [rad].

    The design model is the paper's mesh (`PAPER_ELEMENTS`, e = 15) whatever the
    plant's default mesh: the controller is designed on the model the paper used.
    """
    from ..mechanics.fourbar import FourBar
    from ..mechanics.fourbar_params import FourBarParams

    return model_data(FourBar(FourBarParams(elements=PAPER_ELEMENTS)).linearize(q_e))


def load_model_data(path=DATA_FILE):
    """The stored model data (fast; no model build). See :func:`write_model_data`."""
    with open(path) as fh:
        data = json.load(fh)
    if len(data["M_ER"]) != N_ELASTIC:
        raise ValueError(f"{path}: M_ER has {len(data['M_ER'])} entries, expected e = {N_ELASTIC}")
    return data


def write_model_data(path=DATA_FILE, q_e=PAPER_Q_E):
    """Regenerate the stored data from the four-bar model (``python -m drc_fmu.control.design --write``)."""
    data = {"_comment": "Generated by `python -m drc_fmu.control.design --write` from "
                        "drc_fmu.mechanics.fourbar.FourBar().linearize(q_e) (paper Table 1, paper mesh "
                        "PAPER_ELEMENTS). Default FMU parameters are read from here so that "
                        "building the FMU does not need the FE model; tests/test_design.py "
                        "checks it still matches the model."}
    data.update(linearized_model_data(q_e))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2) + "\n")
    return data


def load_maps(path=MAPS_FILE):
    """The stored strain maps of the nominal plant (fast; no model build). See :func:`write_maps`."""
    data = json.loads(Path(path).read_text())
    return from_dict({k: v for k, v in data.items() if not k.startswith("_")}, n=2, r=1, where=str(path))


def write_maps(path=MAPS_FILE):
    """Regenerate the stored maps from the nominal plant model (``python -m drc_fmu.control.design --write``)."""
    maps = four_bar_maps()
    data = {"_comment": "Generated by `python -m drc_fmu.control.design --write` from "
                        "drc_fmu.control.strain_maps.four_bar_maps() (the nominal plant: paper Table 1, "
                        "the plant's default mesh); gauges crank, follower."}
    data.update(maps.as_dict())
    Path(path).write_text(json.dumps(data) + "\n")
    return maps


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


def preset_names() -> list[str]:
    """The paper's controllers and every preset on the search path (`drc_fmu.control.presets`)."""
    return presets.names()


def parameter_set(name="b", data=None, gain_scale=None, **overrides) -> DRCParameters:
    """DRC parameters of controller `name` on the paper maneuver.

    What a preset sets is what the mechanism and the paper fix: A_dir and C (the design model),
    the gains (their signs from the model, their scale and ratios from the paper or a tuning) and
    the strain maps of the nominal plant; every other value is the declaration's default
    (`DRCParameters`: I_cut, psi, sample_period, the gauge and actuator names and the paper's
    move), so a declared default changes every preset and the FMU with it.

    Parameters
    ----------
    name : str
        "a", "b", "c" (the paper's gains, section 4.1) or a preset on the search path
        (`drc_fmu.control.presets`) whose keys are this function's arguments (``"base"`` = the
        paper controller it starts from).
    data : dict, optional
        Model data (default: :func:`load_model_data`).
    gain_scale : float, optional
        Default `GAIN_SCALE`.
    **overrides
        Any `DRCParameters` field, or a gain by FMU name (``k_crank=...``, ``dq_gain_crank=...``).
    """
    if name not in PAPER_GAINS:
        try:
            preset = presets.load(name)
        except LookupError as exc:
            raise ValueError(f"controller name = {name!r} must be one of {', '.join(preset_names())} "
                             f"({exc})") from None
        base = preset.pop("base")
        scale = preset.pop("gain_scale", None) if gain_scale is None else gain_scale
        return parameter_set(base, data, scale, **{**preset, **overrides})
    data = load_model_data() if data is None else data
    scale = GAIN_SCALE if gain_scale is None else gain_scale
    s_crank, s_follower = data["gain_signs"]
    params = DRCParameters.from_model(
        data["M_ER"], (s_crank * scale * PAPER_GAINS[name], s_follower * scale * PAPER_GAINS[name]),
        maps=paper_maps())
    return with_overrides(params, **overrides)


def with_overrides(params: DRCParameters, **overrides) -> DRCParameters:
    """`params` with fields, gains ``k_<gauge>`` and correction gains ``dq_gain_<gauge>`` replaced."""
    gains = {k: overrides.pop(k) for k in list(overrides) if k.startswith("k_")}
    if gains:
        params = params.with_gains(**gains)
    dq = {k: overrides.pop(k) for k in list(overrides) if k.startswith("dq_gain_")}
    if dq:
        names = correction_gain_names(params)
        unknown = sorted(set(dq) - set(names))
        if unknown:
            raise KeyError(f"{', '.join(unknown)}: not correction gains; they are {', '.join(names)}")
        flat = params.array("dq_gain").ravel().copy()
        for key, value in dq.items():
            flat[names.index(key)] = float(value)
        params = replace(params, dq_gain=flat.reshape(params.shape("dq_gain")))
    return replace(params, **overrides)


def paper_maps():
    """The strain maps of the nominal plant (`drc_fmu.control.strain_maps`), stored data."""
    return load_maps()


def fmu_start_values(params: DRCParameters) -> dict:
    """``{FMI scalar name: value}`` of `params` for the DRC FMU (``fmpy.simulate_fmu(start_values=...)``)."""
    return start_values(params)


def preset_start_values(name: str) -> dict:
    """FMU start values of the DRC FMU for preset `name` ("a", "b", "c" or a preset file)."""
    return start_values(parameter_set(name))


def main(argv=None):
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"regenerate {DATA_FILE.name} and {MAPS_FILE.name}")
    args = parser.parse_args(argv)
    data = write_model_data() if args.write else linearized_model_data()
    if args.write:
        write_maps()
    print(f"omega_1 = {data['omega_1']:.2f} rad/s, phi_1^T M_ER = {data['phi1_M_ER']:.4g}, "
          f"C phi_1 = {data['C_phi1']}, gain signs = {data['gain_signs']}")
    print(f"GAIN_SCALE for zeta_add(b) = {ZETA_ADD_B}: {gain_scale_for(data):.4g} (in use: {GAIN_SCALE})")
    for name in PAPER_GAINS:
        p = parameter_set(name, data)
        k_crank, k_follower = p.array("gains")
        print(f"  {name}: k_crank = {k_crank:+.4g}, k_follower = {k_follower:+.4g}, "
              f"zeta_add = {added_damping_ratio(data, k_crank, k_follower):.4f}")


if __name__ == "__main__":
    main()

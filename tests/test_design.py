"""DRC design: stored model data, gain sets, and the damping sign rule in closed loop."""


import numpy as np
import pytest
from scipy.integrate import solve_ivp

from drc_fmu.control.design import (GAIN_SCALE, PAPER_GAINS, added_damping_ratio,
                                    fmu_start_values, gain_scale_for, linearized_model_data,
                                    load_model_data, parameter_set, preset_start_values)
from drc_fmu.control.drc import DelayedReferenceControl


@pytest.fixture(scope="module")
def live():
    return linearized_model_data()


def test_stored_data_matches_the_current_four_bar_model(live):
    stored = load_model_data()
    np.testing.assert_allclose(stored["M_ER"], live["M_ER"], rtol=1e-9, atol=1e-15)
    assert stored["gain_signs"] == live["gain_signs"]
    assert stored["omega_1"] == pytest.approx(live["omega_1"], rel=1e-9)


def test_parameter_sets_keep_the_paper_ratios_and_constants():
    sets = {name: parameter_set(name) for name in PAPER_GAINS}
    M_ER = np.array(load_model_data()["M_ER"])
    for name, p in sets.items():
        k_crank, k_follower = p.array("gains")
        assert p.I_cut == 0.15 and p.psi == 1e-4
        assert abs(k_crank) == abs(k_follower) == pytest.approx(GAIN_SCALE * PAPER_GAINS[name])
        # A_dir = M_ER^T Omega g with g = M_ER/|M_ER|, Omega = I: |M_ER| for each gauge; C = |M_ER|^2
        np.testing.assert_allclose(p.array("A_dir"), [[np.linalg.norm(M_ER)] * 2], rtol=1e-14)
        np.testing.assert_allclose(p.array("C"), [[M_ER @ M_ER]], rtol=1e-14)
        assert not p.errors()
    assert sets["a"].gain_of("crank") / sets["c"].gain_of("crank") == pytest.approx(1.6)
    assert sets["b"].gain_of("crank") / sets["c"].gain_of("crank") == pytest.approx(1.25)
    values = fmu_start_values(sets["b"])
    assert {"k_crank", "k_follower", "A_dir[1,1]", "A_dir[1,2]", "C[1,1]", "profile", "q_end"} == \
        set(values) & {"k_crank", "k_follower", "A_dir[1,1]", "A_dir[1,2]", "C[1,1]", "profile", "q_end",
                       "M_ER[1]", "A_dir[2,1]"}
    assert preset_start_values("b") == values


def test_overrides_and_tuned_preset_files(tmp_path, monkeypatch):
    p = parameter_set("b", k_follower=2.5, psi=1e-3)
    assert p.gain_of("follower") == 2.5 and p.psi == 1e-3
    assert p.gain_of("crank") == parameter_set("b").gain_of("crank")
    monkeypatch.setenv("DRC_COSIM_PRESETS", str(tmp_path))
    (tmp_path / "fast.json").write_text('{"base": "b", "gain_scale": 0.96, "psi": 1e-3, "I_cut": 0.2}')
    tuned = parameter_set("fast")
    assert tuned.psi == 1e-3 and tuned.I_cut == 0.2
    assert tuned.gain_of("crank") == pytest.approx(2.0 * parameter_set("b").gain_of("crank"))
    assert preset_start_values("fast")["psi"] == 1e-3
    assert parameter_set("fast", psi=2e-3).psi == 2e-3           # caller overrides the file
    with pytest.raises(ValueError, match="'slow' must be one of a, b, c, corrected, fast, tuned"):
        parameter_set("slow")
    (tmp_path / "bad.json").write_text('{"base": "z"}')
    with pytest.raises(ValueError, match="base"):
        parameter_set("bad")


def test_added_damping_matches_table_2_at_the_modal_scale_and_grows_linearly_with_gain():
    data = load_model_data()
    modal_scale = gain_scale_for(data)          # "b" adds zeta 0.03, as Table 2 implies
    assert modal_scale == pytest.approx(0.12, rel=0.05)   # the value the design docstring quotes
    p = parameter_set("b", data, gain_scale=modal_scale)
    assert added_damping_ratio(data, *p.array("gains")) == pytest.approx(0.03, rel=1e-9)
    p = parameter_set("b")
    assert added_damping_ratio(data, *p.array("gains")) == pytest.approx(0.03 * GAIN_SCALE / modal_scale)


def _residual_vibration(k_sign, data, gain_scale=GAIN_SCALE):
    """Mode 1 of the linkage under ideal tracking of q_plan(t - tau), DRC in the loop.

    Continuous time, independent of the controller's discretization:
    eta'' + 2 zeta w eta' + w^2 eta = -(phi^T M_ER) q'',  q = q_plan(l),  l = t - tau,
    q'' = alpha(l) l'^2 - beta(l) tau'',  tau' = -I_cut tau - K(beta) eps,  eps = C phi eta.
    """
    p = parameter_set("b", data, gain_scale=gain_scale)
    p = p.with_gains(k_crank=k_sign * p.gain_of("crank"), k_follower=k_sign * p.gain_of("follower"))
    c = DelayedReferenceControl(p)
    law, w, pm, cphi = c.motion, data["omega_1"], data["phi1_M_ER"], np.array(data["C_phi1"])
    zeta = 1.0 / (2 * w) + 4.5e-5 * w / 2
    m2, psi, i_cut = c.C[0][0], c.psi, c.I_cut
    # the gains act on eps = C phi eta only through a . C phi (plain floats: the rhs runs ~1e5 times)
    a_c = float(np.dot(c.A[0], cphi))

    def rhs(t, y):
        eta, deta, tau = y
        l = t - tau
        _, beta = law.at(l)
        alpha = law.acceleration_at(l)
        den = beta * beta * m2 + psi
        K = beta * a_c / den
        dK = alpha * a_c * (psi - beta * beta * m2) / den ** 2
        dtau = -i_cut * tau - K * eta
        # tau'' = -I_cut tau' - dK/dbeta alpha l' eps - K eps'   (dK holds alpha already)
        dl = 1.0 - dtau
        # no algebraic loop: tau'' and q'' need eta and eta' only, not eta''
        ddtau = -i_cut * dtau - dK * eta * dl - K * deta
        qdd = alpha * dl * dl - beta * ddtau
        return [deta, -2 * zeta * w * deta - w * w * eta - pm * qdd, dtau]

    t_end = 2.5
    sol = solve_ivp(rhs, (0.0, t_end), [0.0, 0.0, 0.0], max_step=1e-3, rtol=1e-8, atol=1e-12,
                    dense_output=True)
    t = np.linspace(1.4, t_end, 2000)
    return np.max(np.abs(cphi[0] * sol.sol(t)[0]))


def test_sign_rule_makes_the_drc_damp_the_first_mode():
    data = load_model_data()
    free = _residual_vibration(0.0, data)
    damped = _residual_vibration(1.0, data)
    anti = _residual_vibration(-1.0, data)
    assert damped < 0.8 * free < 0.8 * anti, (damped, free, anti)


def test_presets_say_only_what_the_mechanism_and_the_paper_fix():
    from drc_fmu.control.parameters import DRCParameters

    declared = DRCParameters()
    for name in PAPER_GAINS:
        p = parameter_set(name)
        for field in ("I_cut", "psi", "sample_period", "gauges", "actuators", "q_start", "q_end", "t_start",
                      "t_motion", "profile", "accel_fraction", "drc_enabled", "dq_enabled"):
            assert np.array_equal(np.asarray(getattr(p, field)), np.asarray(getattr(declared, field))), field


@pytest.mark.fmu
def test_a_changed_declared_default_reaches_the_api_the_fmu_and_its_documentation(tmp_path):
    """Edit the declaration's psi default in a copy of the package: preset "b", the built FMU's start
    value and its documentation page all follow, with nothing else edited."""
    import re
    import shutil
    import subprocess
    import sys
    import zipfile
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    for package in ("drc_fmu", "drc_cosim"):
        shutil.copytree(root / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__"))
    source = tmp_path / "drc_fmu" / "control" / "parameters.py"
    text, count = re.subn(r"psi: float = spec\(1e-4,", "psi: float = spec(3.5e-4,", source.read_text())
    assert count == 1
    source.write_text(text)
    script = ("from drc_fmu.control.design import parameter_set\n"
              "from drc_fmu.fmi.native_build import build\n"
              "print(parameter_set('b').psi)\n"
              f"print(build({str(tmp_path / 'fmus')!r}, quiet=True))\n")
    out = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True,
                         env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(tmp_path), "HOME": str(tmp_path)})
    assert out.returncode == 0, out.stderr
    psi, fmu = out.stdout.split()
    assert float(psi) == 3.5e-4
    with zipfile.ZipFile(fmu) as z:
        md, page = z.read("modelDescription.xml").decode(), z.read("documentation/index.html").decode()
    assert re.search(r'name="psi"[^>]*>\s*<Real start="0.00035"', md)
    assert "<td>psi</td>" in page and "<td>0.00035</td>" in page

"""The per-parameter cache of what a plant prepares (drc_fmu.plant.prepared).

A plant built from cached data must be the plant built from scratch bit for bit, and a parameter
set that differs in any field, however slightly (one ulp, the sign of a zero, the type of a value),
must not be served another set's data.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from drc_fmu.mechanics.fourbar import FourBarParams
from drc_fmu.plant import prepared
from drc_fmu.plant.model import Plant
from drc_fmu.plant.servo import ServoGains

MESH = (1, 2, 2)   # the cheapest mesh: the cache does not depend on it


def _run(plant: Plant, steps: int = 120) -> np.ndarray:
    """Outputs of `steps` 1 ms steps of a crank move, then a reset and 20 more (rows)."""
    rows = []
    for k in range(steps):
        rows.append(plant.step_vector(k * 1e-3, 1e-3, 0.3 * min(1.0, k / 80), 0.0).copy())
    plant.reset()
    for k in range(20):
        rows.append(plant.step_vector(k * 1e-3, 1e-3, 0.1, 0.05).copy())
    return np.array(rows)


def _state_equal(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(np.asarray(a[key]), np.asarray(b[key]), err_msg=key)


@pytest.mark.parametrize("kernel", [True, False])
def test_a_cached_plant_is_the_fresh_plant_bit_for_bit(kernel):
    params = FourBarParams(elements=MESH)
    prepared.clear()
    fresh = Plant(params=params, servo=ServoGains(), q0=0.2, kernel=kernel)
    fresh_state0 = fresh.get_state()
    fresh_run = _run(fresh, 60 if not kernel else 120)
    misses = {name: c.misses for name, c in prepared.CACHES.items()}
    cached = Plant(params=FourBarParams(elements=MESH), servo=ServoGains(), q0=0.2, kernel=kernel)
    assert cached.model is fresh.model                      # served, not rebuilt
    assert {name: c.misses for name, c in prepared.CACHES.items()} == misses
    _state_equal(cached.get_state(), fresh_state0)
    np.testing.assert_array_equal(_run(cached, 60 if not kernel else 120), fresh_run)
    _state_equal(cached.get_state(), fresh.get_state())


def test_the_cache_serves_what_the_model_computes():
    prepared.clear()
    plant = Plant(params=FourBarParams(elements=MESH), q0=0.4)
    u_static, holding = plant.model.static_equilibrium(0.4)
    x, cached_holding, acc = prepared.static_state(plant.model, 0.4, True)
    np.testing.assert_array_equal(x[:-1], u_static)
    assert cached_holding == holding and x[-1] == 0.4
    mass, force = plant.model.evaluate(0.4, 0.0, u_static, np.zeros(u_static.size))
    force[-1] += holding
    np.testing.assert_array_equal(acc, np.linalg.solve(mass, force))


@pytest.mark.parametrize("change", [
    {"EI": math.nextafter(20.16, math.inf)},            # one ulp
    {"payload_mass": -0.0},                              # the sign of a zero
    {"elements": (1, 2, 3)},
    {"geometric_stiffness": False},
    {"gravity": 9.80665},
])
def test_a_changed_parameter_is_a_new_entry(change):
    prepared.clear()
    base = Plant(params=FourBarParams(elements=MESH))
    params = dataclasses.replace(FourBarParams(elements=MESH), **change)
    other = Plant(params=params)
    assert other.model is not base.model
    assert other.model.params == params and prepared.value_key(other.model.params) == prepared.value_key(params)
    assert prepared.value_key(params) != prepared.value_key(base.params)
    fresh = prepared.MODELS.misses
    prepared.clear()
    rebuilt = Plant(params=params)
    assert prepared.MODELS.misses == 1 and fresh == 2
    np.testing.assert_array_equal(rebuilt.get_state()["x"], other.get_state()["x"])


def test_keys_tell_types_and_signed_zeros_apart():
    key = prepared.value_key
    assert key(ServoGains(encoder_lines=0)) != key(ServoGains(encoder_lines=False))
    assert key(FourBarParams(payload_mass=0.0)) != key(FourBarParams(payload_mass=-0.0))
    assert key(FourBarParams()) == key(FourBarParams())


def test_changed_gains_q0_or_step_are_not_served_from_the_cache():
    prepared.clear()
    a = Plant(params=FourBarParams(elements=MESH), q0=0.1)
    b = Plant(params=FourBarParams(elements=MESH), q0=math.nextafter(0.1, 1.0))
    assert a.model is b.model
    assert prepared.STATICS.misses == 2
    assert not np.array_equal(a.get_state()["x"], b.get_state()["x"])
    servo = Plant(params=FourBarParams(elements=MESH)).servo
    slow = Plant(params=FourBarParams(elements=MESH), servo=ServoGains(Kpv=9.0)).servo
    h = 1e-3
    assert servo.coefficients(h) is not slow.coefficients(h)
    assert servo.coefficients(h).t_e1 != slow.coefficients(h).t_e1      # the speed-error gain is Kpv's
    assert servo.coefficients(h) is not servo.coefficients(h / 2)


def test_what_the_cache_hands_out_cannot_alter_it():
    prepared.clear()
    plant = Plant(params=FourBarParams(elements=MESH))
    x, _, acc = prepared.static_state(plant.model, 0.0, True)
    x[:] = 1.0
    acc[:] = 1.0
    again, _, acc_again = prepared.static_state(plant.model, 0.0, True)
    assert not np.any(again[:-1] == 1.0) and not np.any(acc_again == 1.0)
    with pytest.raises(ValueError):
        plant.model._stack_m[0, 0] = 1.0                # the shared model is read-only
    plant.step_vector(0.0, 1e-3, 0.1, 0.0)               # a plant's own arrays stay writable
    other = Plant(params=FourBarParams(elements=MESH))
    np.testing.assert_array_equal(other.get_state()["x"], again)


def test_the_cache_is_bounded():
    prepared.clear()
    for k in range(prepared.MAX_ENTRIES + 3):
        prepared.four_bar(FourBarParams(elements=MESH, eta=1.0 + k / 8))
    assert len(prepared.MODELS.entries) == prepared.MAX_ENTRIES

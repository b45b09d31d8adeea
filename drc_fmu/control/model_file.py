"""A user's mechanism as a model file: the input of ``drc-cosim build-drc`` (docs/drc.md).

JSON (or ``.npz`` with the same keys as arrays; an object's entries as ``<key>.<name>``, e.g.
``parameters.I_cut``, ``modes.omega``)::

    {
      "gauges":    ["root", "mid", "tip"],          # n names: inputs strain_<gauge>, gains k_<gauge>
      "actuators": ["shoulder", "elbow"],           # r names (r = 1: the paper's signal names)
      "M_ER":  [[...r values...], ...],             # e x r inertial coupling of eq. (2) (e x 1 or e-vector for r = 1)
      "Omega": [...],                               # optional: e weights (diagonal of Omega), default 1
      "G_dir": [[...n values...], ...],             # optional: e x n gain direction of each gauge, or
      "G0":    [[...]],                             #   the full gain matrix (then the gains default to 1), or
      "g":     [...],                               #   one direction for every gauge (rank-one G0 = g k^T);
                                                    #   default for r = 1: g = M_ER / |M_ER|
      "gains": {"root": -2.0, "mid": 1.0, "tip": 0.5},   # or a list in gauge order; default 1
      "modes": {"omega": [...], "zeta": 0.01, "S": [[...e values...], ...]},
                                                    # optional modal model (mass-normalized modes, joints
                                                    # held): u'' + 2 zeta w u' + w^2 u = -M_ER q'', eps = S u
      "static_strain": [...],                       # optional: n static strains at rest (with "modes")
      "strain_maps": {"x_low": ..., "x_high": ..., "static": ..., "accel": ..., "speed2": ...},
                                                    # optional: the maps as tables (instead of "modes")
      "servo": {"omega": 188.5, "zeta": 0.9},       # optional: each joint's position loop (the design)
      "parameters": {"I_cut": 0.15, "psi": 1e-4, "q_start": [0, 0], "q_end": [0.5, -0.3], ...}
    }

Instead of M_ER (and Omega, G...), an already reduced model may give
``"A_dir"`` (r x n) and ``"C"`` (r x r) directly. r and n are inferred from the
names and checked against the arrays; ``parameters`` takes any
`DRCParameters` field (docs/drc.md lists them with units and ranges).
Keys starting with ``_`` are notes (a comment, data for another tool) and are
ignored; ``description`` becomes the FMU's model description.

The strain maps (`drc_fmu.control.strain_maps`) are baked into the FMU: from ``modes`` (constant:
a = -S diag(w^-2) M_ER, b = 0, s = ``static_strain``) or given as ``strain_maps``; without either
the dynamic strain is the raw strain (and the correction's double high-pass removes its mean).
Every error names the file, the key and what was expected.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from . import strain_maps
from .parameters import DRCParameters

KEYS = ("gauges", "actuators", "M_ER", "Omega", "G_dir", "G0", "g", "gains", "A_dir", "C", "modes",
        "static_strain", "strain_maps", "servo", "parameters", "description")


def _read(path: Path) -> dict:
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as data:
            raw = {key: data[key] for key in data.files}
        out = {}
        for key, value in raw.items():
            if key in ("gauges", "actuators"):
                out[key] = [str(x) for x in np.atleast_1d(value)]
            elif "." in key:            # parameters.<name>, modes.<name>, servo.<name>, strain_maps.<name>
                group, name = key.split(".", 1)
                out.setdefault(group, {})[name] = value.item() if value.ndim == 0 else value.tolist()
            else:
                out[key] = value.tolist()
        return out
    if path.suffix == ".json":
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
        except OSError as exc:
            raise ValueError(f"{path}: cannot read the model file ({exc.strerror})") from None
        if not isinstance(data, dict):
            raise ValueError(f"{path}: a model file is a JSON object, got {type(data).__name__}")
        return data
    raise ValueError(f"{path}: model files are .json or .npz (got {path.suffix!r})")


def _numbers(path, key, value, what="numbers") -> np.ndarray:
    """`value` as a float array, or ValueError naming the file, the key and the entry that is not a number."""
    try:
        out = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        bad = _first_bad(value)
        raise ValueError(f"{path}: {key} must be {what}; {bad!r} is not a number") from None
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{path}: {key} must be finite {what}; got {value!r}")
    return out


def _first_bad(value):
    if isinstance(value, (list, tuple)):
        for item in value:
            found = _first_bad(item)
            if found is not None:
                return found
        return None
    try:
        float(value)
        return None
    except (TypeError, ValueError):
        return value


def _names(path, key, data) -> tuple:
    if key not in data:
        raise ValueError(f"{path}: {key!r} (a list of names) is required")
    names = data[key]
    if isinstance(names, str) or not isinstance(names, (list, tuple)):
        raise ValueError(f"{path}: {key} must be a list of names, got {names!r}")
    if not names:
        what = "actuated joint" if key == "actuators" else "strain gauge"
        raise ValueError(f"{path}: {key} is an empty list: give at least one {what} name")
    seen, dup = set(), []
    for name in names:
        if name in seen and name not in dup:
            dup.append(name)
        seen.add(name)
    if dup:
        raise ValueError(f"{path}: {key} has duplicate names {', '.join(map(repr, dup))}: each needs its own "
                         "name (it names the FMU's variables)")
    return tuple(names)


def description_of(path) -> str | None:
    """The file's ``description`` (the FMU's model description), if it has one."""
    text = _read(Path(path)).get("description")
    return None if text is None else str(text)


def modal_model(path) -> dict | None:
    """The file's modal model and servo as arrays (``M_ER``, ``omega``, ``zeta``, ``S``, ``servo``), or None.

    What the design command (`drc_fmu.control.correction_design`) linearizes for a mechanism that
    is not the four-bar; the checks are `load_model`'s.
    """
    path = Path(path)
    data = _read(path)
    if "modes" not in data:
        return None
    params = load_model(path)
    modes = data["modes"]
    M = _numbers(path, "M_ER", data["M_ER"])
    M = M[:, None] if M.ndim == 1 else M
    omega = _numbers(path, "modes.omega", modes["omega"])
    zeta = np.broadcast_to(_numbers(path, "modes.zeta", modes.get("zeta", 0.0)), omega.shape).copy()
    servo = data.get("servo")
    return {"params": params, "M_ER": M, "omega": omega, "zeta": zeta,
            "S": _numbers(path, "modes.S", modes["S"]),
            "servo": None if servo is None else {k: float(_numbers(path, f"servo.{k}", servo[k]))
                                                 for k in ("omega", "zeta")}}


def _maps(path, data, n: int, r: int):
    """The strain maps of the file: from ``strain_maps``, or derived from ``modes`` (module docstring)."""
    if "strain_maps" in data and "modes" in data:
        raise ValueError(f"{path}: give the strain maps either as strain_maps or through modes, not both")
    if "strain_maps" in data:
        return strain_maps.from_dict(data["strain_maps"], n, r, where=f"{path}: strain_maps")
    if "modes" not in data:
        if "static_strain" in data:
            raise ValueError(f"{path}: static_strain needs modes (the modal model it belongs to)")
        return None
    modes = data["modes"]
    if not isinstance(modes, dict) or not {"omega", "S"} <= set(modes):
        raise ValueError(f"{path}: modes must be an object with omega (e natural frequencies [rad/s]), "
                         "zeta and S (n x e strain per modal coordinate)")
    unknown = sorted(set(modes) - {"omega", "zeta", "S"})
    if unknown:
        raise ValueError(f"{path}: modes has unknown keys {', '.join(unknown)}; keys are omega, zeta, S")
    if "M_ER" not in data:
        raise ValueError(f"{path}: modes needs M_ER (the modal participation of the joints)")
    M = _numbers(path, "M_ER", data["M_ER"])
    M = M[:, None] if M.ndim == 1 else M
    omega = _numbers(path, "modes.omega", modes["omega"])
    S = _numbers(path, "modes.S", modes["S"])
    e = M.shape[0]
    if omega.shape != (e,) or S.shape != (n, e):
        raise ValueError(f"{path}: modes.omega must have e = {e} entries and modes.S be n x e = {n} x {e}; "
                         f"got {omega.shape}, {S.shape}")
    if np.any(omega <= 0.0):
        raise ValueError(f"{path}: modes.omega = {omega.tolist()!r} rad/s: every frequency must be > 0")
    static = None
    if "static_strain" in data:
        static = _numbers(path, "static_strain", data["static_strain"])
        if static.shape != (n,):
            raise ValueError(f"{path}: static_strain must have n = {n} entries, got {static.shape}")
    return strain_maps.modal_maps(M, omega, S, static, source=f"modal model of {path.name}")


def load_model(path, **overrides) -> DRCParameters:
    """`DRCParameters` of the model file at `path` (format: module docstring).

    ``overrides`` (any `DRCParameters` field, e.g. ``plan="input"``) win over the file.

    Raises
    ------
    ValueError
        Naming the key, its shape and the expected shape, or the parameter and its range.
    """
    path = Path(path)
    data = _read(path)
    # keys starting with "_" are the file's own notes (comments, data for other tools)
    unknown = sorted(k for k in set(data) - set(KEYS) if not k.startswith("_"))
    if unknown:
        raise ValueError(f"{path}: unknown keys {', '.join(unknown)}; a model file has {', '.join(KEYS)} "
                         "(and notes under keys starting with '_')")
    gauges, actuators = _names(path, "gauges", data), _names(path, "actuators", data)
    n, r = len(gauges), len(actuators)
    gains = data.get("gains", [1.0] * n)
    if isinstance(gains, dict):
        missing = sorted(set(gauges) - set(gains)) + sorted(set(gains) - set(gauges))
        if missing:
            raise ValueError(f"{path}: gains must name each gauge ({', '.join(gauges)}) once; check "
                             f"{', '.join(missing)}")
        gains = [gains[g] for g in gauges]
    gains = _numbers(path, "gains", gains)
    if gains.shape != (n,):
        raise ValueError(f"{path}: gains has {gains.size} entries for n = {n} gauges")
    fields = dict(data.get("parameters", {}))
    fields.update(overrides)
    fields.update(gauges=gauges, actuators=actuators)
    for key in ("q_start", "q_end"):
        if key in fields and not isinstance(fields[key], str):
            value = _numbers(path, f"parameters.{key}", fields[key])
            fields[key] = float(value.ravel()[0]) if r == 1 and value.size == 1 else value
    bad = sorted(set(fields) - {f.name for f in dataclasses.fields(DRCParameters)})
    if bad:
        raise ValueError(f"{path}: parameters has unknown names {', '.join(bad)}")
    if "maps" in fields:
        raise ValueError(f"{path}: give the strain maps as strain_maps or through modes, not in parameters")
    fields["maps"] = _maps(path, data, n, r)

    if "M_ER" in data:
        M = _numbers(path, "M_ER", data["M_ER"])
        M = M[:, None] if M.ndim == 1 else M
        if M.ndim != 2 or M.shape[1] != r:
            raise ValueError(f"{path}: M_ER must be e x r = e x {r} (one column per actuator), got {M.shape}")
        if not np.any(M):
            raise ValueError(f"{path}: M_ER is zero everywhere: the joints' motion does not couple to the "
                             "elastic coordinates, so the DRC could never act (A_dir = C = 0)")
        e = M.shape[0]
        G_dir = None
        if "G0" in data:
            G_dir = _numbers(path, "G0", data["G0"])
            if "gains" not in data:
                gains = np.ones(n)
        elif "G_dir" in data:
            G_dir = _numbers(path, "G_dir", data["G_dir"])
        if G_dir is not None and G_dir.shape != (e, n):
            raise ValueError(f"{path}: G_dir / G0 must be e x n = {e} x {n}, got {G_dir.shape}")
        g = _numbers(path, "g", data["g"]) if "g" in data else None
        if g is not None and g.shape != (e,):
            raise ValueError(f"{path}: g must have e = {e} entries, got shape {g.shape}")
        if G_dir is None and g is None and r != 1:
            raise ValueError(f"{path}: with r = {r} actuators give G_dir (e x n), G0 or g: "
                             "the default g = M_ER / |M_ER| is for one actuator")
        Omega = data.get("Omega")
        if Omega is not None:
            Omega = _numbers(path, "Omega", Omega)
            if Omega.shape != (e,):
                raise ValueError(f"{path}: Omega (its diagonal) must have e = {e} entries, got {Omega.shape}")
            if np.any(Omega <= 0.0):
                raise ValueError(f"{path}: Omega entries must be in (0, inf): a positive-definite weighting")
        params = DRCParameters.from_model(M, gains, Omega=Omega, G_dir=G_dir, g=g, **fields)
    elif "A_dir" in data and "C" in data:
        A_dir, C = _numbers(path, "A_dir", data["A_dir"]), _numbers(path, "C", data["C"])
        if A_dir.shape != (r, n) or C.shape != (r, r):
            raise ValueError(f"{path}: A_dir must be r x n = {r} x {n} and C r x r; got {A_dir.shape}, {C.shape}")
        if not np.any(A_dir):
            raise ValueError(f"{path}: A_dir is zero everywhere: no gauge couples to a joint, so the DRC could "
                             "never act")
        params = DRCParameters(gains=gains, A_dir=A_dir, C=C, **fields)
    else:
        raise ValueError(f"{path}: give M_ER (e x r), or the reduced A_dir (r x n) and C (r x r)")
    problems = params.errors()
    if problems:
        raise ValueError(f"{path}: " + "; ".join(problems))
    return params

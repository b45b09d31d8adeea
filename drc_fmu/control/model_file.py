"""A user's mechanism as a model file: the input of ``drc-cosim build-drc`` (docs/drc.md).

JSON (or ``.npz`` with the same keys as arrays)::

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
      "parameters": {"I_cut": 0.15, "psi": 1e-4, "q_start": [0, 0], "q_end": [0.5, -0.3], ...}
    }

Instead of M_ER (and Omega, G...), an already reduced model may give
``"A_dir"`` (r x n) and ``"C"`` (r x r) directly. r and n are inferred from the
names and checked against the arrays; ``parameters`` takes any
`DRCParameters` field (docs/drc.md lists them with units and ranges).
Keys starting with ``_`` are notes (a comment, data for another tool) and are
ignored; ``description`` becomes the FMU's model description.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from .parameters import DRCParameters

KEYS = ("gauges", "actuators", "M_ER", "Omega", "G_dir", "G0", "g", "gains", "A_dir", "C", "parameters",
        "description")


def _read(path: Path) -> dict:
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as data:
            raw = {key: data[key] for key in data.files}
        out = {}
        for key, value in raw.items():
            if key in ("gauges", "actuators"):
                out[key] = [str(x) for x in np.atleast_1d(value)]
            elif key.startswith("parameters."):
                out.setdefault("parameters", {})[key.split(".", 1)[1]] = (
                    value.item() if value.ndim == 0 else value.tolist())
            else:
                out[key] = value.tolist()
        return out
    if path.suffix == ".json":
        data = json.loads(path.read_text())
        if not isinstance(data, dict):
            raise ValueError(f"{path}: a model file is a JSON object, got {type(data).__name__}")
        return data
    raise ValueError(f"{path}: model files are .json or .npz (got {path.suffix!r})")


def description_of(path) -> str | None:
    """The file's ``description`` (the FMU's model description), if it has one."""
    text = _read(Path(path)).get("description")
    return None if text is None else str(text)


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
    for key in ("gauges", "actuators"):
        if key not in data:
            raise ValueError(f"{path}: {key!r} (a list of names) is required")
    gauges, actuators = tuple(data["gauges"]), tuple(data["actuators"])
    n, r = len(gauges), len(actuators)
    gains = data.get("gains", [1.0] * n)
    if isinstance(gains, dict):
        missing = sorted(set(gauges) - set(gains)) + sorted(set(gains) - set(gauges))
        if missing:
            raise ValueError(f"{path}: gains must name each gauge ({', '.join(gauges)}) once; check "
                             f"{', '.join(missing)}")
        gains = [gains[g] for g in gauges]
    if len(gains) != n:
        raise ValueError(f"{path}: gains has {len(gains)} entries for n = {n} gauges")
    fields = dict(data.get("parameters", {}))
    fields.update(overrides)
    fields.update(gauges=gauges, actuators=actuators)
    for key in ("q_start", "q_end"):
        if key in fields and r == 1 and np.size(fields[key]) == 1:
            fields[key] = float(np.ravel(fields[key])[0])
    bad = sorted(set(fields) - {f.name for f in dataclasses.fields(DRCParameters)})
    if bad:
        raise ValueError(f"{path}: parameters has unknown names {', '.join(bad)}")

    if "M_ER" in data:
        M = np.asarray(data["M_ER"], dtype=float)
        M = M[:, None] if M.ndim == 1 else M
        if M.ndim != 2 or M.shape[1] != r:
            raise ValueError(f"{path}: M_ER must be e x r = e x {r} (one column per actuator), got {M.shape}")
        e = M.shape[0]
        G_dir = None
        if "G0" in data:
            G_dir = np.asarray(data["G0"], dtype=float)
            if "gains" not in data:
                gains = [1.0] * n
        elif "G_dir" in data:
            G_dir = np.asarray(data["G_dir"], dtype=float)
        if G_dir is not None and G_dir.shape != (e, n):
            raise ValueError(f"{path}: G_dir / G0 must be e x n = {e} x {n}, got {G_dir.shape}")
        g = np.asarray(data["g"], dtype=float) if "g" in data else None
        if g is not None and g.shape != (e,):
            raise ValueError(f"{path}: g must have e = {e} entries, got shape {g.shape}")
        if G_dir is None and g is None and r != 1:
            raise ValueError(f"{path}: with r = {r} actuators give G_dir (e x n), G0 or g: "
                             "the default g = M_ER / |M_ER| is for one actuator")
        Omega = data.get("Omega")
        if Omega is not None and np.shape(Omega) != (e,):
            raise ValueError(f"{path}: Omega (its diagonal) must have e = {e} entries, got {np.shape(Omega)}")
        if Omega is not None and np.any(np.asarray(Omega, dtype=float) <= 0.0):
            raise ValueError(f"{path}: Omega entries must be in (0, inf): a positive-definite weighting")
        params = DRCParameters.from_model(M, gains, Omega=Omega, G_dir=G_dir, g=g, **fields)
    elif "A_dir" in data and "C" in data:
        A_dir, C = np.asarray(data["A_dir"], dtype=float), np.asarray(data["C"], dtype=float)
        if A_dir.shape != (r, n) or C.shape != (r, r):
            raise ValueError(f"{path}: A_dir must be r x n = {r} x {n} and C r x r; got {A_dir.shape}, {C.shape}")
        params = DRCParameters(gains=np.asarray(gains, dtype=float), A_dir=A_dir, C=C, **fields)
    else:
        raise ValueError(f"{path}: give M_ER (e x r), or the reduced A_dir (r x n) and C (r x r)")
    problems = params.errors()
    if problems:
        raise ValueError(f"{path}: " + "; ".join(problems))
    return params

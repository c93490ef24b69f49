"""Reading a user's grasp from a JSON or TOML file (`kerrjax grasp FILE`).

Format (JSON shown; TOML has the same keys, contacts as `[[contacts]]` tables):

```
{
  "contacts": [
    {"position": [0, -1, 0], "normal": [0, 1, 0], "model": "soft"},
    {"position": [0, 1, 0], "frame": [[1, 0, 0], [0, 0, 1], [0, -1, 0]], "model": "soft"}
  ],
  "mu": 0.25,              # scalar or one per contact
  "mu_t": 0.5,             # torsional friction (soft fingers), scalar or one per contact
  "F": [0, 1, 1, 0, 0, 0], # external wrench (force; moment)
  "J": [[...], ...],       # optional hand Jacobian, n rows x n_joints columns
  "tau_min": -5, "tau_max": 5,   # required with J: scalars or one per joint
  "normal_max": 10,        # optional upper bound on normal forces
  "facets": null,          # optional: K-facet inscribed pyramid instead of eq. 7
  "distance": "paper"      # or "euclidean"
}
```

`frame` lists the columns `t_x, t_y, n` (each a 3-vector, n the inward normal); give either
`frame` or `normal` (then the tangents come from `kerrjax.contact_frame`).
"""

import json
import pathlib
import tomllib
from typing import Any

import numpy as np

from .contacts import CONTACT_MODELS, contact_frame, contact_models, num_components

__all__ = ["GraspFileError", "load_grasp"]

_KEYS = {
    "contacts",
    "mu",
    "mu_t",
    "F",
    "J",
    "tau_min",
    "tau_max",
    "normal_max",
    "facets",
    "distance",
}


class GraspFileError(ValueError):
    """A malformed grasp file; the message names the field and what was expected."""

    def __init__(self, field: str, expected: str, got=None):
        msg = f"`{field}` must be {expected}"
        if got is not None:
            msg += f", got {got!r}"
        super().__init__(msg)
        self.field = field


def _array(value, field, shape, what):
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise GraspFileError(field, what, value) from None
    if shape is not None and (
        arr.ndim != len(shape) or any(s is not None and s != t for s, t in zip(shape, arr.shape))
    ):
        raise GraspFileError(field, what, value)
    if not np.all(np.isfinite(arr)):
        raise GraspFileError(field, what + " with finite entries", value)
    return arr


def _scalar_or_list(data, key, k, default=None):
    if key not in data:
        if default is None:
            raise GraspFileError(key, f"a number or a list of {k} numbers (missing)")
        return np.full((k,), float(default))
    arr = _array(data[key], key, None, f"a number or a list of {k} numbers")
    if arr.ndim == 0:
        return np.full((k,), float(arr))
    if arr.shape != (k,):
        raise GraspFileError(key, f"a number or a list of {k} numbers", data[key])
    return arr


def load_grasp(path: str | pathlib.Path) -> dict[str, Any]:
    """Parse and validate a grasp file (the format of the module docstring).

    **Arguments:**

    - `path`: a `.json` or `.toml` file.

    **Returns:**

    A dict of plain NumPy arrays and names: `positions`, `frames`, `model`, `mu`, `mu_t`, `F`,
    `facets`, `distance`, and `J`, `tau_min`, `tau_max`, `normal_max` where given.

    **Raises:**

    `GraspFileError` (a `ValueError`) naming the offending field.
    """
    path = pathlib.Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise GraspFileError("FILE", "a readable UTF-8 JSON or TOML file", str(path)) from e
    try:
        data = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as e:
        raise GraspFileError(
            "FILE", f"valid {path.suffix.lstrip('.').upper() or 'JSON'} ({e})"
        ) from None
    if not isinstance(data, dict):
        raise GraspFileError("FILE", "a table/object at the top level")
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise GraspFileError(unknown[0], f"one of the known keys {sorted(_KEYS)}")
    contacts = data.get("contacts")
    if not isinstance(contacts, list) or not contacts:
        raise GraspFileError("contacts", "a non-empty list of contact tables", contacts)
    positions, frames, models = [], [], []
    for i, c in enumerate(contacts):
        f = f"contacts[{i}]"
        if not isinstance(c, dict):
            raise GraspFileError(f, "a table with position, normal or frame, model", c)
        if "position" not in c:
            raise GraspFileError(f"{f}.position", "a list of 3 numbers (missing)")
        positions.append(_array(c["position"], f"{f}.position", (3,), "a list of 3 numbers"))
        if "frame" in c:
            cols = _array(c["frame"], f"{f}.frame", (3, 3), "3 columns t_x, t_y, n of 3 numbers")
            R = cols.T
            if not np.allclose(R.T @ R, np.eye(3), atol=1e-6):
                raise GraspFileError(f"{f}.frame", "orthonormal columns t_x, t_y, n", c["frame"])
        elif "normal" in c:
            nrm = _array(c["normal"], f"{f}.normal", (3,), "a list of 3 numbers")
            if np.linalg.norm(nrm) == 0:
                raise GraspFileError(f"{f}.normal", "a nonzero vector", c["normal"])
            R = np.asarray(contact_frame(nrm))
        else:
            raise GraspFileError(f"{f}.normal", "a list of 3 numbers (or give frame)")
        frames.append(R)
        name = c.get("model", "soft")
        try:
            if not isinstance(name, str):
                raise ValueError(name)
            models.append(contact_models(name, 1)[0])
        except ValueError:
            raise GraspFileError(f"{f}.model", f"one of {sorted(CONTACT_MODELS)}", name) from None
    k = len(contacts)
    n = num_components(models)
    out: dict[str, Any] = dict(
        positions=np.stack(positions),
        frames=np.stack(frames),
        model=tuple(models),
        mu=_scalar_or_list(data, "mu", k),
        mu_t=_scalar_or_list(data, "mu_t", k, default=0.0),
    )
    for key in ("mu", "mu_t"):
        if isinstance(data.get(key), bool) or np.any(out[key] < 0):
            raise GraspFileError(key, "numbers >= 0", data[key])
    if "F" not in data:
        raise GraspFileError("F", "a list of 6 numbers (force; moment) (missing)")
    out["F"] = _array(data["F"], "F", (6,), "a list of 6 numbers (force; moment)")
    if "J" in data:
        J = _array(data["J"], "J", (n, None), f"a matrix with {n} rows (one per contact component)")
        out["J"] = J
        nj = J.shape[1]
        for key in ("tau_min", "tau_max"):
            if key not in data:
                raise GraspFileError(key, f"a number or {nj} numbers (required with J)")
            out[key] = _scalar_or_list(data, key, nj)
        if np.any(out["tau_min"] > out["tau_max"]):
            raise GraspFileError("tau_min", "values <= tau_max", data["tau_min"])
        if nj == 0:
            raise GraspFileError("J", "at least one joint column", data["J"])
    else:
        for key in ("tau_min", "tau_max"):
            if key in data:
                raise GraspFileError("J", f"a hand Jacobian (missing, but {key} is given)")
    if "normal_max" in data:
        out["normal_max"] = _scalar_or_list(data, "normal_max", k)
        if np.any(out["normal_max"] <= 0):
            raise GraspFileError("normal_max", "numbers > 0", data["normal_max"])
    facets = data.get("facets")
    if facets is not None and (
        not isinstance(facets, int) or isinstance(facets, bool) or facets < 3
    ):
        raise GraspFileError("facets", "an integer >= 3 or null", facets)
    out["facets"] = facets
    distance = data.get("distance", "paper")
    if distance not in ("paper", "euclidean"):
        raise GraspFileError("distance", "'paper' or 'euclidean'", distance)
    out["distance"] = distance
    return out

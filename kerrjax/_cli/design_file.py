"""Reading a grasp-design problem from a JSON or TOML file (`kerrjax design FILE`).

Format (TOML shown; JSON has the same keys, `tasks` a list of objects):

```
[object]                      # the object surface
surface = "ellipsoid"         # sphere | ellipsoid | superellipsoid | cylinder | torus
semi_axes = [1.0, 0.8, 0.6]   # its parameters (see _SURFACES)
lower = [-3.1, -1.2]          # optional: the box of surface parameters (u, v) that contacts
upper = [3.1, 1.2]            # stay in (default: the surface's domain)

[contacts]
count = 3                     # number of contacts
model = "soft"                # frictionless | point | soft, or one per contact
mu = 0.5                      # Coulomb friction, a number or one per contact
mu_t = 0.1                    # torsional friction (required with soft contacts)
f_max = 2.0                   # largest normal force, a number or one per contact
min_separation = 0.5          # optional: least distance between two contacts
facets = 4                    # optional: pyramid facets (JSON null: eq. 7's four planes)
cone = "pyramid"              # optional: or "exact"
distance = "euclidean"        # optional: or "paper"

[[tasks]]                     # optional: without tasks, the force-closure form (F = 0)
wrench = [0, 0, -1, 0, 0, 0]  # force; moment, object frame
name = "gravity"              # optional label

[hand]                        # optional: fingertip workspace balls that must hold the contacts
centers = [[...], ...]        # count x 3, palm frame
radii = [...]                 # count
rotation = [[1, 0, 0], ...]   # optional: the object's initial orientation in the palm (rows)
position = [0, 0, 0]          # optional: the object's initial position in the palm
optimize_pose = true          # optional (default true)

[optimizer]                   # optional
starts = 32
steps = 100
learning_rate = 0.05
seed = 0
penalty = 10.0
```

Every key is checked: unknown keys, strings or booleans where numbers belong, wrong lengths,
unknown names and out-of-range values raise `GraspFileError` naming the key, before anything is
computed. The file is read as `kerrjax grasp` reads its own (`grasp_file.read_table`: at most
1 MiB, nested at most 16 levels); at most `MAX_CONTACTS` contacts, `MAX_TASKS` tasks,
`MAX_FACETS` facets, `MAX_STARTS` starts and `MAX_STEPS` steps.
"""

import dataclasses
import math
import pathlib
from typing import Any

import numpy as np

from .._grasp.contacts import CONTACT_MODELS, contact_models
from .._grasp.grasp_file import MAX_CONTACTS, MAX_FACETS, GraspFileError, read_table

__all__ = ["MAX_STARTS", "MAX_STEPS", "MAX_TASKS", "DesignSpec", "load_design"]

#: The most task wrenches a design file may list.
MAX_TASKS = 1000
#: The most starts of the optimizer.
MAX_STARTS = 10_000
#: The most steps of the optimizer.
MAX_STEPS = 1_000_000

_TOP = {"object", "contacts", "tasks", "hand", "optimizer"}
_CONTACTS = {
    "count",
    "model",
    "mu",
    "mu_t",
    "f_max",
    "min_separation",
    "facets",
    "cone",
    "distance",
}
_TASK = {"wrench", "name"}
_HAND = {"centers", "radii", "rotation", "position", "optimize_pose"}
_OPTIMIZER = {"starts", "steps", "learning_rate", "seed", "penalty"}
#: Per surface kind: its parameters (name -> (shape, required)).
_SURFACES: dict[str, dict[str, tuple[tuple[int, ...], bool]]] = {
    "sphere": {"radius": ((), True)},
    "ellipsoid": {"semi_axes": ((3,), True)},
    "superellipsoid": {"semi_axes": ((3,), True), "eps1": ((), False), "eps2": ((), False)},
    "cylinder": {"radius": ((), True)},
    "torus": {"major": ((), True), "minor": ((), True)},
}
_OBJECT_COMMON = {"surface", "lower", "upper"}


@dataclasses.dataclass(frozen=True)
class DesignSpec:
    """A validated design problem: plain Python and NumPy values, ready for `design_grasp`."""

    surface_kind: str
    surface_params: dict[str, Any]
    lower: np.ndarray | None
    upper: np.ndarray | None
    count: int
    model: tuple[str, ...]
    mu: np.ndarray
    mu_t: np.ndarray | None
    f_max: np.ndarray
    min_separation: float
    facets: int | None
    cone: str
    distance: str
    tasks: np.ndarray | None
    task_names: tuple[str, ...]
    hand_centers: np.ndarray | None
    hand_radii: np.ndarray | None
    rotation: np.ndarray | None
    position: np.ndarray | None
    optimize_pose: bool
    starts: int
    steps: int
    learning_rate: float
    seed: int
    penalty: float


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _fits(value, shape) -> bool:
    if not shape:
        return _is_number(value)
    return (
        isinstance(value, list)
        and len(value) == shape[0]
        and all(_fits(v, shape[1:]) for v in value)
    )


def _floats(value, field: str, shape: tuple[int, ...], what: str) -> np.ndarray:
    """`value` as a float array of `shape`; numbers only (no strings, no booleans), finite."""
    if not _fits(value, shape):
        raise GraspFileError(field, what, value)
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise GraspFileError(field, what + " with finite entries", value)
    return arr


def _per_contact(table, key, field, k, *, minimum, strict, default=None) -> np.ndarray | None:
    """A number or a list of `k` numbers, each `>= minimum` (`> minimum` if `strict`)."""
    if key not in table:
        if default is None:
            return None
        return np.full((k,), float(default))
    bound = f"{'>' if strict else '>='} {minimum:g}"
    what = f"a number or a list of {k} numbers, each {bound}"
    value = table[key]
    arr = _floats(value, field, () if _is_number(value) else (k,), what)
    if np.any(arr <= minimum) if strict else np.any(arr < minimum):
        raise GraspFileError(field, what, value)
    return np.broadcast_to(arr, (k,)).copy()


def _number(table, key, field, *, minimum, strict, default=None) -> float | None:
    if key not in table:
        return default
    bound = f"{'>' if strict else '>='} {minimum:g}"
    value = table[key]
    if not _is_number(value) or not math.isfinite(value):
        raise GraspFileError(field, f"a number {bound}", value)
    if value <= minimum if strict else value < minimum:
        raise GraspFileError(field, f"a number {bound}", value)
    return float(value)


def _integer(table, key, field, *, minimum, default, maximum=None) -> int:
    value = table.get(key, default)
    what = f"an integer >= {minimum}"
    if maximum is not None:
        what = f"an integer from {minimum} to {maximum:,}"
    if (
        not isinstance(value, int)
        or isinstance(value, bool)
        or value < minimum
        or (maximum is not None and value > maximum)
    ):
        raise GraspFileError(field, what, value)
    return value


def _choice(table, key, field, options, default) -> str:
    value = table.get(key, default)
    if value not in options:
        raise GraspFileError(field, " or ".join(repr(o) for o in options), value)
    return value


def _table(data, key, known, *, required: bool) -> dict | None:
    """`data[key]` as a table whose keys are all in `known` (`GraspFileError` otherwise)."""
    if key not in data:
        if required:
            raise GraspFileError(key, f"a table with the keys {sorted(known)} (missing)")
        return None
    table = data[key]
    if not isinstance(table, dict):
        raise GraspFileError(key, f"a table with the keys {sorted(known)}", table)
    _known_keys(table, key, known)
    return table


def _known_keys(table: dict, where: str, known) -> None:
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise GraspFileError(f"{where}.{unknown[0]}", f"one of the known keys {sorted(known)}")


def _read(path: pathlib.Path) -> dict:
    data = read_table(path)  # size, encoding, syntax, nesting and integer range
    unknown = sorted(set(data) - _TOP)
    if unknown:
        raise GraspFileError(unknown[0], f"one of the known keys {sorted(_TOP)}")
    return data


def _object(data) -> tuple[str, dict, np.ndarray | None, np.ndarray | None]:
    obj = data.get("object")
    if not isinstance(obj, dict):
        what = "a table with `surface` and its parameters"
        raise GraspFileError("object", what + (" (missing)" if obj is None else ""), obj)
    kind = obj.get("surface")
    if kind not in _SURFACES:
        if "surface" not in obj:
            raise GraspFileError("object.surface", f"one of {sorted(_SURFACES)} (missing)")
        raise GraspFileError("object.surface", f"one of {sorted(_SURFACES)}", kind)
    spec = _SURFACES[kind]
    unknown = sorted(set(obj) - _OBJECT_COMMON - set(spec))
    if unknown:
        raise GraspFileError(
            f"object.{unknown[0]}",
            f"one of the keys of {'an' if kind[0] in 'aeiou' else 'a'} {kind}: "
            f"{sorted(_OBJECT_COMMON | set(spec))}",
        )
    params: dict[str, Any] = {}
    for key, (shape, required) in spec.items():
        field = f"object.{key}"
        what = "a number > 0" if not shape else f"a list of {shape[0]} numbers > 0"
        if key not in obj:
            if required:
                raise GraspFileError(field, what + f" (required for a {kind})")
            continue
        arr = _floats(obj[key], field, shape, what)
        if np.any(arr <= 0):
            raise GraspFileError(field, what, obj[key])
        params[key] = arr.tolist()
    if kind == "torus" and not params["minor"] < params["major"]:
        raise GraspFileError("object.minor", f"< object.major = {params['major']:g}", obj["minor"])
    bounds = []
    for key in ("lower", "upper"):
        field = f"object.{key}"
        bounds.append(
            _floats(obj[key], field, (2,), "a list of 2 numbers (u, v)") if key in obj else None
        )
    lo, hi = bounds
    if lo is not None and hi is not None and not np.all(lo < hi):
        raise GraspFileError("object.lower", "< object.upper in both entries", obj["lower"])
    return kind, params, lo, hi


def _contacts(data) -> dict[str, Any]:
    c = _table(data, "contacts", _CONTACTS, required=True)
    assert c is not None
    if "count" not in c:
        raise GraspFileError("contacts.count", f"an integer from 1 to {MAX_CONTACTS} (missing)")
    k = _integer(c, "count", "contacts.count", minimum=1, maximum=MAX_CONTACTS, default=None)
    name = c.get("model", "soft")
    what = f"one of {sorted(CONTACT_MODELS)} or a list of {k} of them"
    if not (
        isinstance(name, str)
        or (isinstance(name, list) and len(name) == k and all(isinstance(n, str) for n in name))
    ):
        raise GraspFileError("contacts.model", what, name)
    try:
        model = contact_models(name, k)
    except ValueError:
        raise GraspFileError("contacts.model", what, name) from None
    out: dict[str, Any] = dict(count=k, model=model)
    for key, strict in (("mu", False), ("mu_t", False), ("f_max", True)):
        field = f"contacts.{key}"
        out[key] = _per_contact(c, key, field, k, minimum=0.0, strict=strict)
        bound = "> 0" if strict else ">= 0"
        if out[key] is None and (key != "mu_t" or "soft" in model):
            why = " (missing; required with soft contacts)" if key == "mu_t" else " (missing)"
            raise GraspFileError(field, f"a number or a list of {k} numbers, each {bound}" + why)
    out["min_separation"] = _number(
        c, "min_separation", "contacts.min_separation", minimum=0.0, strict=False, default=0.0
    )
    facets = c.get("facets", 4)
    if facets is not None and (
        not isinstance(facets, int) or isinstance(facets, bool) or not 3 <= facets <= MAX_FACETS
    ):
        what = f"an integer from 3 to {MAX_FACETS:,} (JSON null: eq. 7)"
        raise GraspFileError("contacts.facets", what, facets)
    out["facets"] = facets
    out["cone"] = _choice(c, "cone", "contacts.cone", ("pyramid", "exact"), "pyramid")
    out["distance"] = _choice(
        c, "distance", "contacts.distance", ("euclidean", "paper"), "euclidean"
    )
    return out


def _tasks(data) -> tuple[np.ndarray | None, tuple[str, ...]]:
    if "tasks" not in data:
        return None, ()
    tasks = data["tasks"]
    what = f"a non-empty list of at most {MAX_TASKS:,} tables with a `wrench`"
    if not isinstance(tasks, list) or not tasks:
        raise GraspFileError("tasks", what, tasks)
    if len(tasks) > MAX_TASKS:
        raise GraspFileError("tasks", what, shown=f"a list of {len(tasks):,}")
    wrenches, names = [], []
    for i, t in enumerate(tasks):
        f = f"tasks[{i}]"
        if not isinstance(t, dict):
            raise GraspFileError(f, "a table with a `wrench` (and optionally a `name`)", t)
        _known_keys(t, f, _TASK)
        if "wrench" not in t:
            raise GraspFileError(f"{f}.wrench", "a list of 6 numbers (force; moment) (missing)")
        wrenches.append(
            _floats(t["wrench"], f"{f}.wrench", (6,), "a list of 6 numbers (force; moment)")
        )
        name = t.get("name", f"task {i}")
        if not isinstance(name, str):
            raise GraspFileError(f"{f}.name", "a string", name)
        names.append(name)
    return np.stack(wrenches), tuple(names)


def _hand(data, k: int) -> dict[str, Any]:
    h = _table(data, "hand", _HAND, required=False)
    none = dict(hand_centers=None, hand_radii=None, rotation=None, position=None)
    if h is None:
        return {**none, "optimize_pose": False}
    if k < 2:
        raise GraspFileError("hand", "left out with fewer than 2 contacts (a hand has >= 2)")
    for key in ("centers", "radii"):
        if key not in h:
            raise GraspFileError(f"hand.{key}", "given (required with a hand)")
    centers = _floats(
        h["centers"], "hand.centers", (k, 3), f"{k} rows of 3 numbers (one per contact)"
    )
    radii = _floats(h["radii"], "hand.radii", (k,), f"a list of {k} numbers >= 0")
    if np.any(radii < 0):
        raise GraspFileError("hand.radii", f"a list of {k} numbers >= 0", h["radii"])
    rotation = None
    if "rotation" in h:
        rotation = _floats(h["rotation"], "hand.rotation", (3, 3), "a 3 x 3 rotation (rows)")
        if not (
            np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-6) and np.linalg.det(rotation) > 0
        ):
            raise GraspFileError("hand.rotation", "a rotation (orthonormal, det +1)", h["rotation"])
    position = None
    if "position" in h:
        position = _floats(h["position"], "hand.position", (3,), "a list of 3 numbers")
    optimize = h.get("optimize_pose", True)
    if not isinstance(optimize, bool):
        raise GraspFileError("hand.optimize_pose", "true or false", optimize)
    return dict(
        hand_centers=centers,
        hand_radii=radii,
        rotation=rotation,
        position=position,
        optimize_pose=optimize,
    )


def _optimizer(data) -> dict[str, Any]:
    o = _table(data, "optimizer", _OPTIMIZER, required=False) or {}
    out: dict[str, Any] = dict(
        starts=_integer(o, "starts", "optimizer.starts", minimum=1, maximum=MAX_STARTS, default=32),
        steps=_integer(o, "steps", "optimizer.steps", minimum=1, maximum=MAX_STEPS, default=100),
        seed=_integer(o, "seed", "optimizer.seed", minimum=0, default=0),
    )
    for key, default in (("learning_rate", 0.05), ("penalty", 10.0)):
        out[key] = _number(o, key, f"optimizer.{key}", minimum=0.0, strict=True, default=default)
    return out


def load_design(path: str | pathlib.Path) -> DesignSpec:
    """Parse and validate a design file (the format of the module docstring).

    **Arguments:**

    - `path`: a `.json` or `.toml` file (any other suffix is read as JSON).

    **Returns:**

    A `DesignSpec` of plain Python and NumPy values.

    **Raises:**

    `GraspFileError` (a `ValueError`) naming the offending key, e.g. "`contacts.mu` must be a
    number or a list of 3 numbers, each >= 0, got -0.5".
    """
    data = _read(pathlib.Path(path))
    kind, params, lo, hi = _object(data)
    contacts = _contacts(data)
    tasks, names = _tasks(data)
    return DesignSpec(
        surface_kind=kind,
        surface_params=params,
        lower=lo,
        upper=hi,
        **contacts,
        tasks=tasks,
        task_names=names,
        **_hand(data, contacts["count"]),
        **_optimizer(data),
    )

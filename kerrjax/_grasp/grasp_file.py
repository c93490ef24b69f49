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

Every key is checked before anything is computed: unknown keys (also inside a contact), strings
or booleans where numbers belong, wrong lengths. `read_table` (shared with `kerrjax design`)
reads the file within the limits below, so that a huge or deeply nested file fails at once with
one line instead of a `RecursionError` or an exhausted memory.
"""

import json
import os
import pathlib
import re
import sys
import tomllib
from typing import Any

import numpy as np

from .contacts import CONTACT_MODELS, contact_frame, contact_models, num_components

__all__ = [
    "MAX_CONTACTS",
    "MAX_DEPTH",
    "MAX_FACETS",
    "MAX_FILE_BYTES",
    "GraspFileError",
    "load_grasp",
    "read_table",
]

#: The largest file `kerrjax grasp` and `kerrjax design` read: 1 MiB.
MAX_FILE_BYTES = 1 << 20
#: How deeply tables and lists may nest (the top-level table is level 1; the formats need 5).
MAX_DEPTH = 16
#: The most contacts a file may describe.
MAX_CONTACTS = 1000
#: The most facets of an inscribed friction pyramid.
MAX_FACETS = 1000
_INT64 = (-(2**63), 2**63)  # integers outside [lo, hi) are rejected (TOML's own range)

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
_CONTACT = {"position", "normal", "frame", "model"}
_NESTING = f"nested at most {MAX_DEPTH} levels deep (tables and lists)"
# A TOML key of more than MAX_DEPTH dotted parts (bare or quoted): tomllib takes a time quadratic
# in the number of parts (100,000 parts: minutes), so such a file is rejected before it is parsed
# (it would be nested too deeply anyway). Linear: possessive quantifiers, bare parts begin a word.
_PART = r"""(?:(?<![A-Za-z0-9_-])[A-Za-z0-9_-]++|"(?:[^"\\\n]|\\.)*+"|'[^'\n]*+')"""
_DOTTED_KEY = re.compile(rf"{_PART}(?:[ \t]*+\.[ \t]*+{_PART}){{{MAX_DEPTH},}}")


def _clip(text: str, limit: int = 120) -> str:
    """`text` on one line (non-printable characters escaped) and at most about `limit` long."""
    if not text.isprintable():
        text = text.encode("unicode_escape").decode("ascii")
    return text if len(text) <= limit else f"{text[: limit - 20]} ... {text[-15:]}"


class GraspFileError(ValueError):
    """A malformed grasp or design file; the message names the field and what was expected.

    `got` is shown as its (shortened) `repr`; `shown`, where given, is shown as it is instead.
    """

    def __init__(self, field: str, expected: str, got=None, *, shown: str | None = None):
        msg = f"`{_clip(field)}` must be {expected}"
        if shown is not None:
            msg += f", got {shown}"
        elif got is not None:
            msg += f", got {_clip(repr(got))}"
        super().__init__(msg)
        self.field = field


class _BigInt:
    """A JSON integer too long for Python to convert (over `sys.get_int_max_str_digits()`)."""

    def __init__(self, text: str):
        self.text = text

    def __repr__(self) -> str:
        return f"an integer of {len(self.text.lstrip('-'))} digits"


def _json_int(text: str):
    return _BigInt(text) if len(text) > 20 else int(text)  # 20: "-9223372036854775808"


def _no_repeats(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise GraspFileError("FILE", "JSON without a repeated key", shown=_clip(repr(key)))
        out[key] = value
    return out


def _check_tree(data: dict) -> None:
    """Depth and integer range of every value of a parsed file, without recursion."""
    stack: list[tuple[Any, str, int]] = [(data, "", 1)]
    while stack:
        value, where, depth = stack.pop()
        if isinstance(value, dict | list):
            if depth > MAX_DEPTH:
                raise GraspFileError("FILE", _NESTING)
            items = value.items() if isinstance(value, dict) else enumerate(value)
            for k, v in items:
                sub = f"{where}[{k}]" if isinstance(value, list) else f"{where}.{k}".lstrip(".")
                stack.append((v, sub, depth + 1))
        elif isinstance(value, _BigInt) or (
            isinstance(value, int)
            and not isinstance(value, bool)
            and not _INT64[0] <= value < _INT64[1]
        ):
            digits = len(str(abs(value))) if isinstance(value, int) else 0
            raise GraspFileError(
                where,
                "an integer from -2**63 to 2**63 - 1 (write other numbers with a decimal point "
                "or an exponent)",
                value,
                shown=f"an integer of {digits} digits" if digits > 20 else None,
            )


def read_table(path: str | pathlib.Path) -> dict[str, Any]:
    """The top-level table of a JSON or TOML file (TOML for a `.toml` suffix, else JSON).

    Reads at most `MAX_FILE_BYTES` of UTF-8 (a byte-order mark is skipped); rejects an empty
    file, invalid syntax, a repeated JSON key, nesting deeper than `MAX_DEPTH` and integers
    outside 64 bits, each with a `GraspFileError` for the field `FILE` (or the integer's key).
    """
    path = pathlib.Path(path)
    name = _clip(repr(str(path)))
    fmt = "TOML" if path.suffix.lower() == ".toml" else "JSON"
    try:
        if path.is_dir():
            raise GraspFileError("FILE", f"a {fmt} file, not a folder", shown=name)
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
            size = os.fstat(f.fileno()).st_size  # 0 for a pipe or /proc file: then unknown
    except GraspFileError:
        raise
    except FileNotFoundError:
        raise GraspFileError("FILE", f"an existing {fmt} file", shown=name) from None
    except ValueError:  # a NUL character in the path
        raise GraspFileError("FILE", f"the path of a {fmt} file", shown=name) from None
    except OSError as e:
        why = e.strerror or type(e).__name__
        raise GraspFileError("FILE", f"a readable {fmt} file ({why})", shown=name) from None
    if len(raw) > MAX_FILE_BYTES:
        limit = f"at most {MAX_FILE_BYTES:,} bytes (1 MiB) long"
        longer = (
            f"{name} of {size:,} bytes" if size > MAX_FILE_BYTES else f"{name}, which is longer"
        )
        raise GraspFileError("FILE", limit, shown=longer)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        bad = f"byte {raw[e.start]:#04x} at offset {e.start} is not UTF-8"
        raise GraspFileError("FILE", f"a readable UTF-8 {fmt} file ({bad})", shown=name) from None
    if not text.strip():
        raise GraspFileError("FILE", f"a non-empty {fmt} file", shown=f"{name}, which is empty")
    if fmt == "TOML" and _DOTTED_KEY.search(text):
        raise GraspFileError("FILE", _NESTING)
    try:
        if fmt == "TOML":
            data = tomllib.loads(text)
        else:
            data = json.loads(text, object_pairs_hook=_no_repeats, parse_int=_json_int)
    except GraspFileError:
        raise
    except RecursionError:
        raise GraspFileError("FILE", _NESTING) from None
    except ValueError as e:  # JSONDecodeError, TOMLDecodeError, an over-long integer
        why = str(e)
        if "integer string conversion" in why:
            why = f"an integer has more than {sys.get_int_max_str_digits()} digits"
        raise GraspFileError("FILE", f"valid {fmt} ({_clip(why, 200)})") from None
    if not isinstance(data, dict):
        kind = {list: "a list", str: "a string", bool: "a boolean", type(None): "null"}
        got = kind.get(type(data), "a number")
        raise GraspFileError("FILE", "a table/object at the top level", shown=got)
    _check_tree(data)
    return data


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _all_numbers(value) -> bool:
    """Whether `value` is a number or nested lists of numbers (no strings, no booleans)."""
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, list):
            stack.extend(v)
        elif not _is_number(v):
            return False
    return True


def _array(value, field, shape, what):
    if not _all_numbers(value):
        raise GraspFileError(field, what, value)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):  # ragged lists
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


def _contact(c, f: str) -> tuple[np.ndarray, np.ndarray, str, bool]:
    """`contacts[i]`: its position, its frame or normal (and which), its model."""
    if not isinstance(c, dict):
        raise GraspFileError(f, "a table with position, normal or frame, model", c)
    unknown = sorted(set(c) - _CONTACT)
    if unknown:
        raise GraspFileError(f"{f}.{unknown[0]}", f"one of the known keys {sorted(_CONTACT)}")
    if "position" not in c:
        raise GraspFileError(f"{f}.position", "a list of 3 numbers (missing)")
    position = _array(c["position"], f"{f}.position", (3,), "a list of 3 numbers")
    if "frame" in c and "normal" in c:
        raise GraspFileError(f"{f}.normal", "left out where `frame` is given", c["normal"])
    if "frame" in c:
        cols = _array(c["frame"], f"{f}.frame", (3, 3), "3 columns t_x, t_y, n of 3 numbers")
        R = cols.T
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6):
            raise GraspFileError(f"{f}.frame", "orthonormal columns t_x, t_y, n", c["frame"])
        axes, is_frame = R, True
    elif "normal" in c:
        axes = _array(c["normal"], f"{f}.normal", (3,), "a list of 3 numbers")
        if np.linalg.norm(axes) == 0:
            raise GraspFileError(f"{f}.normal", "a nonzero vector", c["normal"])
        is_frame = False
    else:
        raise GraspFileError(f"{f}.normal", "a list of 3 numbers (or give frame)")
    name = c.get("model", "soft")
    try:
        if not isinstance(name, str):
            raise ValueError(name)
        model = contact_models(name, 1)[0]
    except ValueError:
        raise GraspFileError(f"{f}.model", f"one of {sorted(CONTACT_MODELS)}", name) from None
    return position, axes, model, is_frame


def load_grasp(path: str | pathlib.Path) -> dict[str, Any]:
    """Parse and validate a grasp file (the format of the module docstring).

    **Arguments:**

    - `path`: a `.json` or `.toml` file, at most `MAX_FILE_BYTES` long, with at most
        `MAX_CONTACTS` contacts.

    **Returns:**

    A dict of plain NumPy arrays and names: `positions`, `frames`, `model`, `mu`, `mu_t`, `F`,
    `facets`, `distance`, and `J`, `tau_min`, `tau_max`, `normal_max` where given.

    **Raises:**

    `GraspFileError` (a `ValueError`) naming the offending field, before anything is computed
    (the tangents of contacts given by a `normal` are computed once every field is checked).
    """
    data = read_table(path)
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise GraspFileError(unknown[0], f"one of the known keys {sorted(_KEYS)}")
    contacts = data.get("contacts")
    what = f"a non-empty list of at most {MAX_CONTACTS:,} contact tables"
    if "contacts" not in data:
        raise GraspFileError("contacts", what + " (missing)")
    if not isinstance(contacts, list) or not contacts:
        raise GraspFileError("contacts", what, contacts)
    if len(contacts) > MAX_CONTACTS:
        raise GraspFileError("contacts", what, shown=f"a list of {len(contacts):,}")
    parsed = [_contact(c, f"contacts[{i}]") for i, c in enumerate(contacts)]
    models = [m for _, _, m, _ in parsed]
    k = len(contacts)
    n = num_components(models)
    out: dict[str, Any] = dict(
        model=tuple(models),
        mu=_scalar_or_list(data, "mu", k),
        mu_t=_scalar_or_list(data, "mu_t", k, default=0.0),
    )
    for key in ("mu", "mu_t"):
        if np.any(out[key] < 0):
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
        not isinstance(facets, int) or isinstance(facets, bool) or not 3 <= facets <= MAX_FACETS
    ):
        raise GraspFileError("facets", f"an integer from 3 to {MAX_FACETS:,} or null", facets)
    out["facets"] = facets
    distance = data.get("distance", "paper")
    if distance not in ("paper", "euclidean"):
        raise GraspFileError("distance", "'paper' or 'euclidean'", distance)
    out["distance"] = distance
    # every field is valid: now the tangents of the contacts given by a normal (JAX)
    out["positions"] = np.stack([p for p, _, _, _ in parsed])
    out["frames"] = np.stack(
        [a if is_frame else np.asarray(contact_frame(a)) for _, a, _, is_frame in parsed]
    )
    return out

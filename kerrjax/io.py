"""Saving and loading results: workspace boundaries (polylines, CSV or NPZ), workspace meshes
(PLY, STL, OBJ through trimesh: the optional `io` extra, `pip install "kerrjax[io]"`) and
rolling trajectories (NPZ). Not imported by `import kerrjax`: `import kerrjax.io`.

Formats, by the suffix of `path` (case-insensitive):

- polylines: `.csv`, one row per point, columns `polyline,label,x,y` (and `z` for 3-D
  polylines), floats written with `repr` (read back to the bit); `.npz`, one array per
  polyline (`polyline_0000`, `polyline_0001`, ...) and `labels`, an array of strings.
- meshes: `.ply` (the face labels as the face property `label`), `.stl` and `.obj` (the face
  labels in a sidecar CSV, `<path>.labels.csv`, one row per face). PLY and STL store
  coordinates as float32 (trimesh writes `float` properties; STL has nothing else); OBJ writes
  them with 17 decimals.
- trajectories: `.npz`, one named array per field of a `RollSolution`, its result code and
  message.
"""

import csv
import dataclasses
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._core.types import ArrayLike, Float, Int
from ._rolling import RollSolution
from ._workspace.extract import PlanarWorkspace
from ._workspace.fourbar import BoundaryPiece
from ._workspace.spatial import SpatialWorkspace

__all__ = [
    "load_mesh",
    "load_polylines",
    "load_trajectory",
    "save_mesh",
    "save_polylines",
    "save_trajectory",
]

_POLYLINE_SUFFIXES = (".csv", ".npz")
_MESH_SUFFIXES = (".ply", ".stl", ".obj")


def _suffix(path: str | os.PathLike, allowed: tuple[str, ...]) -> tuple[Path, str]:
    p = Path(path)
    s = p.suffix.lower()
    if s not in allowed:
        raise ValueError(
            f"`path` must end in one of {', '.join(allowed)} (case-insensitive), got {str(p)!r}"
        )
    return p, s


def _trimesh():
    try:
        import trimesh
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError('kerrjax.io meshes need trimesh (>= 4): pip install "kerrjax[io]"') from e
    return trimesh


# --- polylines -------------------------------------------------------------------------------


def _as_polylines(polylines, labels) -> tuple[list[np.ndarray], list[str]]:
    if isinstance(polylines, PlanarWorkspace):
        lines = [np.asarray(b, float) for b in polylines.boundary]
        names = ["boundary"] * len(lines)
        for piece in polylines.analytic or []:
            lines.append(np.asarray(piece.points, float))
            names.append(piece.label)
    elif isinstance(polylines, np.ndarray | Sequence) and all(
        isinstance(p, BoundaryPiece) for p in polylines
    ):
        lines = [np.asarray(p.points, float) for p in polylines]
        names = [p.label for p in polylines]
    else:
        arr = np.asarray(polylines, float) if not isinstance(polylines, list | tuple) else None
        if arr is not None and arr.ndim == 2:  # a single polyline
            lines = [arr]
        else:
            lines = [np.asarray(p, float) for p in polylines]
        names = [""] * len(lines)
    if labels is not None:
        labels = [str(x) for x in labels]
        if len(labels) != len(lines):
            raise ValueError(
                f"`labels` must have one label per polyline ({len(lines)}), got {len(labels)}"
            )
        names = labels
    dims = {p.shape[1] if p.ndim == 2 else -1 for p in lines}
    if not dims <= {2, 3} or len(dims) > 1:
        shapes = [tuple(p.shape) for p in lines][:6]
        raise ValueError(
            "`polylines` must be arrays of shape (m, 2) or all of shape (m, 3), got shapes "
            f"{shapes}"
        )
    return lines, names


def save_polylines(
    path: str | os.PathLike,
    polylines: PlanarWorkspace | Sequence[BoundaryPiece] | Sequence[ArrayLike] | ArrayLike,
    labels: Sequence[str] | None = None,
) -> Path:
    """Save polylines (workspace boundaries) as CSV or NPZ.

    **Arguments:**

    - `path`: the file, ending in `.csv` or `.npz`.
    - `polylines`: a `PlanarWorkspace` (its `boundary` polylines, labeled `"boundary"`, then its
        `analytic` pieces, if it was extracted with them, labeled `"S1"`, `"S2"` or `"S3"`); a
        list of boundary pieces as `analytic_boundary` returns them (labeled by their
        `label`); or polylines, each an array of shape `(m, 2)` or `(m, 3)` [length] (one
        array of shape `(m, d)` is one polyline), labeled `""`.
    - `labels`: one string per polyline, replacing the labels above.

    **Returns:**

    The `Path` written. CSV: a header `polyline,label,x,y[,z]` and one row per point (the
    polyline's index, its label, its coordinates, written exactly); a polyline of no point has
    no row (it is lost; NPZ keeps it). NPZ: the arrays `polyline_0000`, `polyline_0001`, ...
    (float64) and `labels` (strings). `load_polylines` reads both.

    **Raises:**

    `ValueError` naming the argument if `path` has another suffix, the polylines are not all
    of shape `(m, 2)` or all of shape `(m, 3)`, or `labels` does not have one label per
    polyline.
    """
    p, suffix = _suffix(path, _POLYLINE_SUFFIXES)
    lines, names = _as_polylines(polylines, labels)
    if suffix == ".npz":
        arrays: dict[str, Any] = {f"polyline_{i:04d}": a for i, a in enumerate(lines)}
        arrays["labels"] = np.array(names, dtype=str)
        with open(p, "wb") as f:
            np.savez(f, **arrays)
        return p
    dim = lines[0].shape[1] if lines else 2
    with open(p, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["polyline", "label", *"xyz"[:dim]])
        for i, (a, name) in enumerate(zip(lines, names)):
            for row in a:
                w.writerow([i, name, *(repr(float(v)) for v in row)])
    return p


def load_polylines(path: str | os.PathLike) -> tuple[list[np.ndarray], list[str]]:
    """Read polylines written by `save_polylines`.

    **Arguments:**

    - `path`: a `.csv` or `.npz` file.

    **Returns:**

    `(polylines, labels)`: a list of float64 arrays of shape `(m, 2)` or `(m, 3)` [length], in
    the order they were saved, and their labels (strings).

    **Raises:**

    `ValueError` naming `path` for another suffix.
    """
    p, suffix = _suffix(path, _POLYLINE_SUFFIXES)
    if suffix == ".npz":
        with np.load(p, allow_pickle=False) as z:
            keys = sorted(k for k in z.files if k.startswith("polyline_"))
            return [np.asarray(z[k]) for k in keys], [str(x) for x in z["labels"]]
    with open(p, newline="") as f:
        rows = list(csv.reader(f))
    dim = len(rows[0]) - 2 if rows else 2
    groups: dict[int, tuple[str, list[list[float]]]] = {}
    for row in rows[1:]:
        i = int(row[0])
        groups.setdefault(i, (row[1], []))[1].append([float(v) for v in row[2:]])
    order = sorted(groups)
    lines = [np.array(groups[i][1], float).reshape(-1, dim) for i in order]
    return lines, [groups[i][0] for i in order]


# --- meshes ----------------------------------------------------------------------------------


def _labels_path(p: Path) -> Path:
    return p.with_name(p.name + ".labels.csv")


def save_mesh(
    path: str | os.PathLike,
    verts: SpatialWorkspace | Float[ArrayLike, "nv 3"],
    faces: Int[ArrayLike, "nf 3"] | None = None,
    labels: Int[ArrayLike, " nf"] | None = None,
) -> list[Path]:
    """Save a triangle mesh (a spatial workspace boundary) as PLY, STL or OBJ, through trimesh.

    Needs the optional `io` extra (`pip install "kerrjax[io]"`, trimesh >= 4).

    **Arguments:**

    - `path`: the file, ending in `.ply`, `.stl` or `.obj`.
    - `verts`: the vertices, shape `(nv, 3)` [length], or a `SpatialWorkspace` (its `verts`
        and `faces`; `faces` must then be `None`).
    - `faces`: the triangles, integer vertex indices of shape `(nf, 3)` (counter-clockwise
        seen from outside, as marching cubes gives them).
    - `labels`: optional integer face labels, shape `(nf,)`, e.g. the surfaces S1-S7 of paper
        section 3 (1-7) at each face: `spatial_boundary_labels(verts[faces].mean(1), hand)[0]`.

    **Returns:**

    The list of `Path`s written: the mesh, then, for labels of an STL or OBJ mesh, the sidecar
    `<path>.labels.csv` (header `face,label`, one row per face, in the order of `faces`). A
    PLY mesh stores the labels as the face property `label` (int32). PLY and STL store
    coordinates as float32, OBJ with 17 decimals (to ~1e-17 absolute); STL keeps no shared
    vertices (trimesh merges them on reading). `load_mesh` reads the three back.

    **Raises:**

    `ValueError` naming the argument if `path` has another suffix, a shape is wrong, a face
    index is out of range, the mesh has no face (an empty workspace has nothing to save), or
    `faces` is given with a `SpatialWorkspace`. `ImportError` if trimesh is missing.
    """
    p, suffix = _suffix(path, _MESH_SUFFIXES)
    if isinstance(verts, SpatialWorkspace):
        if faces is not None:
            raise ValueError("`faces` must be None when `verts` is a SpatialWorkspace")
        v, f = np.asarray(verts.verts, float), np.asarray(verts.faces)
    else:
        if faces is None:
            raise ValueError("`faces` must be given when `verts` is an array")
        v, f = np.asarray(verts, float), np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"`verts` must have shape (nv, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"`faces` must be integers of shape (nf, 3), got {f.dtype} {f.shape}")
    if len(f) == 0:
        raise ValueError("`faces` must hold at least one triangle, got none")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError(
            f"`faces` must index `verts` (0 to {len(v) - 1}), got {f.min()}..{f.max()}"
        )
    lab = None
    if labels is not None:
        lab = np.asarray(labels)
        if lab.shape != (len(f),) or not np.issubdtype(lab.dtype, np.integer):
            raise ValueError(
                f"`labels` must be integers of shape ({len(f)},), got {lab.dtype} {lab.shape}"
            )
        lab = lab.astype(np.int32)
    trimesh = _trimesh()
    mesh = trimesh.Trimesh(vertices=v, faces=f, process=False)
    written = [p]
    if suffix == ".ply":
        if lab is not None:
            mesh.face_attributes["label"] = lab
        mesh.export(p, file_type="ply")
        return written
    if suffix == ".obj":
        mesh.export(p, file_type="obj", digits=17, include_normals=False, include_texture=False)
    else:
        mesh.export(p, file_type="stl")
    if lab is not None:
        side = _labels_path(p)
        with open(side, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["face", "label"])
            w.writerows(zip(range(len(lab)), lab.tolist()))
        written.append(side)
    return written


def load_mesh(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Read a mesh written by `save_mesh` (or any PLY, STL or OBJ triangle mesh), through
    trimesh.

    **Arguments:**

    - `path`: a `.ply`, `.stl` or `.obj` file.

    **Returns:**

    `(verts, faces, labels)`: float64 vertices `(nv, 3)` [length], integer faces `(nf, 3)`
    (PLY and OBJ: as saved; STL: vertices merged, faces in the saved order), and the face
    labels `(nf,)` (the PLY face property `label` or the sidecar `<path>.labels.csv`), or
    `None` where there are none.

    **Raises:**

    `ValueError` naming `path` for another suffix; `ImportError` if trimesh is missing.
    """
    p, suffix = _suffix(path, _MESH_SUFFIXES)
    trimesh = _trimesh()
    mesh = trimesh.load_mesh(p, file_type=suffix[1:], process=False)
    labels = None
    if suffix == ".stl":
        mesh.merge_vertices()
    if suffix == ".ply":
        face = mesh.metadata.get("_ply_raw", {}).get("face", {}).get("data")
        names = face.dtype.names if isinstance(face, np.ndarray) else face
        if face is not None and names is not None and "label" in names:
            labels = np.asarray(face["label"]).reshape(-1).astype(np.int32)
    elif _labels_path(p).exists():
        with open(_labels_path(p), newline="") as fh:
            rows = list(csv.reader(fh))[1:]
        labels = np.array([int(r[1]) for r in rows], np.int32)
    return np.asarray(mesh.vertices, float), np.asarray(mesh.faces), labels


# --- trajectories ----------------------------------------------------------------------------


def save_trajectory(
    path: str | os.PathLike, solution: RollSolution | Mapping[str, ArrayLike]
) -> Path:
    """Save a rolling trajectory (a `RollSolution`, or a batch of them from `roll_batch`) as NPZ.

    **Arguments:**

    - `path`: the file, ending in `.npz`.
    - `solution`: a `RollSolution` (from `roll`, `roll_batch` or `jax.vmap(roll)`), or a
        mapping of names to arrays (saved as they are).

    **Returns:**

    The `Path` written. For a `RollSolution`: one array per array field, named as the field
    (`ts`, `theta`, `tip_uv`, `obj_uv`, `contact_residual`, `normal_residual`,
    `eq30_residual`, `sigma_min`, `t_final`, `y_final`, `start_residual`; entries after an
    event are `inf`, as in the solution), `result` (the int32 result code, an index into
    `RollResults`; shape `()` or the batch shape), `result_name` and `result_message` (strings,
    same shape), and `stats_<name>` for each diffrax statistic. `load_trajectory` reads it
    back.

    **Raises:**

    `ValueError` naming `path` for another suffix.
    """
    p, _ = _suffix(path, (".npz",))
    arrays: dict[str, Any] = {}
    if isinstance(solution, RollSolution):
        for field in dataclasses.fields(solution):
            value = getattr(solution, field.name)
            if field.name == "result":
                enum = value._enumeration
                code = np.asarray(value._value, np.int32)
                names = {int(item._value): name for name, item in enum._name_to_item.items()}
                arrays["result"] = code
                arrays["result_name"] = np.vectorize(names.__getitem__, otypes=[str])(code)
                arrays["result_message"] = np.vectorize(
                    enum._index_to_message.__getitem__, otypes=[str]
                )(code)
            elif field.name == "stats":
                for k, s in value.items():
                    arrays[f"stats_{k}"] = np.asarray(s)
            else:
                arrays[field.name] = np.asarray(value)
    else:
        arrays = {str(k): np.asarray(v) for k, v in solution.items()}
    with open(p, "wb") as f:
        np.savez(f, **arrays)
    return p


def load_trajectory(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a trajectory written by `save_trajectory`.

    **Arguments:**

    - `path`: a `.npz` file.

    **Returns:**

    A dict of NumPy arrays, named as `save_trajectory` names them (`ts`, `theta`, ...,
    `result`, `result_name`, `result_message`, `stats_num_steps`, ...).

    **Raises:**

    `ValueError` naming `path` for another suffix.
    """
    p, _ = _suffix(path, (".npz",))
    with np.load(p, allow_pickle=False) as z:
        return {k: np.asarray(z[k]) for k in z.files}

"""`kerrjax.io` (issue 17, item 6): polylines (CSV/NPZ), meshes (PLY/STL/OBJ via trimesh) and
trajectories (NPZ): round trips, labels, suffix errors. Tiny inputs; nothing compiles."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from grasp_refs import SHAPE_ERRORS

import kerrjax as kj
import kerrjax.io as kio
from kerrjax._workspace.fourbar import BoundaryPiece

trimesh = pytest.importorskip("trimesh")

RNG = np.random.default_rng(0)
LINES2 = [RNG.normal(size=(5, 2)), RNG.normal(size=(3, 2)) * 1e-7, np.array([[1 / 3, 2 / 3]])]
LINES3 = [RNG.normal(size=(4, 3)), RNG.normal(size=(2, 3)) * 1e5]


def _workspace(analytic):
    """A PlanarWorkspace built by hand (its extraction would compile; only the fields that
    `save_polylines` reads matter)."""
    pieces = [BoundaryPiece("S1", LINES2[0]), BoundaryPiece("S3", LINES2[1])] if analytic else None
    z = np.zeros(0)
    return kj.PlanarWorkspace(
        area=1.0,
        perimeter=1.0,
        boundary=[LINES2[0], LINES2[2]],
        x=z,
        y=z,
        margin=np.zeros((0, 0)),
        grashof=None,
        analytic=pieces,
        inner_circles=None,
        result=kj.WorkspaceResults.successful,
    )


@pytest.mark.parametrize("suffix", [".csv", ".npz", ".CSV"])
@pytest.mark.parametrize("lines", [LINES2, LINES3], ids=["2d", "3d"])
def test_polylines_round_trip(tmp_path, suffix, lines):
    labels = ["a", "b, with a comma"] + ["c"] * (len(lines) - 2)
    path = kio.save_polylines(tmp_path / f"p{suffix}", lines, labels)
    got, got_labels = kio.load_polylines(path)
    assert got_labels == labels
    assert len(got) == len(lines)
    for a, b in zip(got, lines):
        assert a.dtype == np.float64 and a.shape == b.shape
        # npz: to the bit; csv: floats written by repr read back exactly too (asked: 1e-12)
        np.testing.assert_array_equal(a, b)


def test_polylines_from_workspace_and_pieces(tmp_path):
    for fmt in (".csv", ".npz"):
        got, labels = kio.load_polylines(kio.save_polylines(tmp_path / f"w{fmt}", _workspace(True)))
        assert labels == ["boundary", "boundary", "S1", "S3"]
        for a, b in zip(got, [LINES2[0], LINES2[2], LINES2[0], LINES2[1]]):
            np.testing.assert_array_equal(a, b)
        got, labels = kio.load_polylines(
            kio.save_polylines(tmp_path / f"v{fmt}", _workspace(False))
        )
        assert labels == ["boundary", "boundary"]
    pieces = [BoundaryPiece("S2", LINES2[1])]
    got, labels = kio.load_polylines(kio.save_polylines(tmp_path / "pc.npz", pieces))
    assert labels == ["S2"] and np.array_equal(got[0], LINES2[1])
    # one (m, d) array (a JAX array too) is one polyline; no labels: ""
    got, labels = kio.load_polylines(
        kio.save_polylines(tmp_path / "one.csv", jnp.asarray(LINES3[0]))
    )
    assert labels == [""] and np.array_equal(got[0], LINES3[0])
    # no polylines at all
    assert kio.load_polylines(kio.save_polylines(tmp_path / "none.csv", [])) == ([], [])
    assert kio.load_polylines(kio.save_polylines(tmp_path / "none.npz", [])) == ([], [])


def _sphere():
    m = trimesh.creation.icosphere(subdivisions=1, radius=1.3)
    return np.asarray(m.vertices) + 0.1, np.asarray(m.faces)


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".stl"])
def test_mesh_round_trip(tmp_path, suffix):
    v, f = _sphere()
    labels = np.arange(len(f)) % 7 + 1
    written = kio.save_mesh(tmp_path / f"m{suffix}", v, f, labels)
    assert written[0] == tmp_path / f"m{suffix}"
    assert len(written) == (1 if suffix == ".ply" else 2)
    # trimesh itself reads the same mesh, watertight as the source
    back = trimesh.load_mesh(written[0])
    assert back.is_watertight and len(back.faces) == len(f)
    gv, gf, gl = kio.load_mesh(written[0])
    np.testing.assert_array_equal(gl, labels)
    if suffix == ".stl":  # unindexed float32 triangles: the same triangles, in order
        np.testing.assert_allclose(gv[gf], v[f], rtol=0, atol=1e-6)
    else:
        np.testing.assert_array_equal(gf, f)
        tol = 1e-6 if suffix == ".ply" else 1e-15  # (PLY: float32)
        np.testing.assert_allclose(gv, v, rtol=0, atol=tol)
    # no labels: none stored, none read
    kio.save_mesh(tmp_path / f"n{suffix}", v, f)
    assert kio.load_mesh(tmp_path / f"n{suffix}")[2] is None


def test_mesh_from_spatial_workspace(tmp_path):
    v, f = _sphere()
    z = np.zeros(0)
    ws = kj.SpatialWorkspace(
        volume=1.0,
        verts=v,
        faces=f,
        x=z,
        y=z,
        z=z,
        margin=np.zeros((0, 0, 0)),
        member=np.zeros((0, 0, 0), bool),
        n_exact=0,
        result=kj.WorkspaceResults.successful,
    )
    (path,) = kio.save_mesh(tmp_path / "ws.obj", ws)
    gv, gf, _ = kio.load_mesh(path)
    np.testing.assert_array_equal(gf, f)
    np.testing.assert_allclose(gv, v, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="`faces`"):
        kio.save_mesh(tmp_path / "ws.obj", ws, f)


def _solution(result=kj.RollResults.singular):
    T, nj = 4, 3
    full = lambda *s: jnp.asarray(RNG.normal(size=s))  # noqa: E731
    return kj.RollSolution(
        ts=full(T).at[-1].set(jnp.inf),  # (after an event: inf)
        theta=full(T, nj),
        tip_uv=full(T, 2),
        obj_uv=full(T, 2),
        contact_residual=full(T),
        normal_residual=full(T),
        eq30_residual=full(T),
        sigma_min=full(T),
        t_final=full(),
        y_final=full(nj + 4),
        start_residual=full(),
        result=result,
        stats={"num_steps": jnp.asarray(7), "max_steps": jnp.asarray(100)},
    )


def _batch():
    """Three solutions stacked as roll_batch returns them (a leading axis on every leaf)."""
    R = kj.RollResults
    sols = [_solution(r) for r in (R.successful, R.singular, R.nonfinite)]
    return jax.tree.map(lambda *x: jnp.stack(x), *sols)


@pytest.mark.parametrize("batch", [(), (3,)])
def test_trajectory_round_trip(tmp_path, batch):
    sol = _batch() if batch else _solution()
    got = kio.load_trajectory(kio.save_trajectory(tmp_path / "t.npz", sol))
    for name in ("ts", "theta", "tip_uv", "obj_uv", "sigma_min", "t_final", "y_final"):
        np.testing.assert_array_equal(got[name], np.asarray(getattr(sol, name)))  # to the bit
        assert got[name].dtype == np.float64
    assert np.isinf(got["ts"][..., -1]).all()
    assert got["stats_num_steps"].shape == batch and (got["stats_num_steps"] == 7).all()
    if batch:
        np.testing.assert_array_equal(got["result"], [0, 4, 1])
        assert list(got["result_name"]) == ["successful", "singular", "nonfinite"]
        assert got["result_message"][0] == ""
    else:
        assert got["result"] == 4 and got["result_name"] == "singular"
        assert str(got["result_message"]) == kj.RollResults[kj.RollResults.singular]
    # a plain mapping is saved as it is
    got = kio.load_trajectory(kio.save_trajectory(tmp_path / "d.npz", {"q": np.arange(3.0)}))
    assert list(got) == ["q"] and np.array_equal(got["q"], np.arange(3.0))


def test_bad_suffixes_and_inputs(tmp_path):
    v, f = _sphere()
    cases = [
        ("`path`", lambda: kio.save_polylines(tmp_path / "p.txt", LINES2)),
        ("`path`", lambda: kio.load_polylines(tmp_path / "p")),
        ("`path`", lambda: kio.save_mesh(tmp_path / "m.off", v, f)),
        ("`path`", lambda: kio.load_mesh(tmp_path / "m.npz")),
        ("`path`", lambda: kio.save_trajectory(tmp_path / "t.csv", {"a": 1})),
        ("`path`", lambda: kio.load_trajectory(tmp_path / "t.json")),
        ("`labels`", lambda: kio.save_polylines(tmp_path / "p.csv", LINES2, ["a"])),
        ("`polylines`", lambda: kio.save_polylines(tmp_path / "p.csv", [LINES2[0], LINES3[0]])),
        ("`faces`", lambda: kio.save_mesh(tmp_path / "m.ply", v, f + len(v))),
        ("`faces`", lambda: kio.save_mesh(tmp_path / "m.ply", v, np.zeros((0, 3), int))),
        ("`faces`", lambda: kio.save_mesh(tmp_path / "m.ply", v)),
    ]
    for match, fn in cases:
        with pytest.raises(ValueError, match=match):
            fn()
    # shapes: kerrjax's ValueError, or the runtime type checker's error first
    with pytest.raises(SHAPE_ERRORS, match=r"`verts`|parameter 'verts'"):
        kio.save_mesh(tmp_path / "m.ply", v[:, :2], f)
    with pytest.raises(SHAPE_ERRORS, match=r"`labels`|parameter 'labels'"):
        kio.save_mesh(tmp_path / "m.ply", v, f, np.ones(len(f)))
    with pytest.raises(SHAPE_ERRORS, match=r"`labels`|parameter 'labels'"):
        kio.save_mesh(tmp_path / "m.ply", v, f, np.ones(3, int))
    assert not list(tmp_path.iterdir())  # nothing written by a failed call

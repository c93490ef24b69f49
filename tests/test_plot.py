"""`kerrjax.plot`: every public function draws into a given axes or a new figure, returns its
artists and never switches the matplotlib backend."""

import io
import types

import jax.numpy as jnp
import numpy as np
import pytest

import kerrjax as kj

matplotlib = pytest.importorskip("matplotlib")
plot = pytest.importorskip("kerrjax.plot")

from matplotlib.figure import Figure  # noqa: E402


@pytest.fixture(autouse=True)
def keep_backend(monkeypatch):
    """Fail on any backend switch during the test; check the backend after it; close figures."""
    plt = pytest.importorskip("matplotlib.pyplot")
    backend = matplotlib.get_backend()  # resolves an "auto" backend before the patches

    def refuse(*args, **kwargs):
        raise AssertionError(f"a kerrjax.plot function switched the backend: {args}")

    monkeypatch.setattr(matplotlib, "use", refuse)
    monkeypatch.setattr(plt, "switch_backend", refuse)
    yield
    assert matplotlib.get_backend() == backend
    plt.close("all")


def _axes_3d():
    return Figure().add_subplot(projection="3d")


def test_constraint_polygon_plot_and_figure_with_and_without_axes():
    ex = kj.paper_example()
    sol = kj.internal_forces(ex.W, ex.F, ex.A, ex.P, N=ex.N)
    AN, b = np.asarray(ex.A @ ex.N), np.asarray(ex.P - ex.A @ sol.C_p)
    live = np.linalg.norm(AN, axis=1) > 1e-12
    keys = {tuple(np.round(np.r_[g, h] / np.linalg.norm(g), 9)) for g, h in zip(AN[live], b[live])}
    ax = Figure().add_subplot()
    art = plot.constraint_polygon_plot(AN, b, sol.lam, labels=ex.labels, ax=ax)
    assert art.ax is ax and len(art.lines) == len(keys)
    assert all(a.axes is ax for a in [art.region, art.lam_star, *art.lines])
    assert art.legend is ax.get_legend()
    # the figure variant: the given axes' figure, or a new pyplot figure
    assert plot.constraint_polygon_figure(AN, b, ax=Figure().add_subplot()) is not None
    fig = plot.constraint_polygon_figure(AN, b, sol.lam, labels=ex.labels)
    assert len([ln for ln in fig.axes[0].get_lines() if ln.get_label() != "λ*"]) == len(keys)
    art = plot.constraint_polygon_plot(AN, b)
    assert art.lam_star is None and art.ax.figure is not ax.figure


def test_grasp_plot_with_and_without_axes():
    surface = kj.Sphere(1.0)
    positions, frames = (np.asarray(a) for a in kj.surface_contacts(surface, np.zeros((1, 2))))
    ax = _axes_3d()
    artists = plot.grasp_plot(positions, frames, mu=0.5, forces=np.array([0.1, 0, 1.0]), ax=ax)
    assert artists and all(a.axes is ax for a in artists)
    artists = plot.grasp_plot(positions, frames, mu=0.5)
    assert artists[0].axes.name == "3d"


def _fake_roll(T=5):
    """A short trajectory of a 3R finger: the arrays of a `RollSolution` (no solve: the plot
    only draws them), the object translating along x."""
    fk = kj.finger_3r((0.2, 1.0, 0.8))
    tip, obj = kj.Sphere(0.3), kj.Ellipsoid(jnp.array([0.5, 0.4, 0.3]))
    pose = (jnp.array([0.5, 0.2, 1.5]), jnp.eye(3))
    motion = kj.SmoothMotion.through(pose, v=jnp.array([0.2, 0.0, 0.0]))
    ts = np.linspace(0.0, 1.0, T)
    theta = np.stack([np.linspace(0.3, 0.5, T), np.full(T, 0.6), np.full(T, 1.2)], 1)
    tip_uv = np.stack([np.linspace(0.0, 0.5, T), np.zeros(T)], 1)
    obj_uv = np.stack([np.linspace(2.5, 3.0, T), np.full(T, -0.3)], 1)
    return fk, tip, obj, motion, (ts, theta, tip_uv, obj_uv)


def test_rolling_scene_plot_draws_links_surfaces_and_contact_paths():
    fk, tip, obj, motion, arrays = _fake_roll()
    ts, theta, tip_uv, obj_uv = arrays
    T = len(ts)
    sol = kj.RollSolution(  # a RollSolution is drawn directly
        ts=jnp.asarray(ts),
        theta=jnp.asarray(theta),
        tip_uv=jnp.asarray(tip_uv),
        obj_uv=jnp.asarray(obj_uv),
        contact_residual=jnp.zeros(T),
        normal_residual=jnp.zeros(T),
        eq30_residual=jnp.zeros(T),
        sigma_min=jnp.ones(T),
        t_final=jnp.asarray(ts[-1]),
        y_final=jnp.zeros(7),
        start_residual=jnp.zeros(()),
        result=kj.RollResults.successful,  # pyright: ignore[reportArgumentType]
        stats={},
    )
    ax = _axes_3d()
    art = plot.rolling_scene_plot(sol, fk, tip, obj, motion, frames=[0, 2, -1], ax=ax, resolution=8)
    assert art.ax is ax and art.frames.tolist() == [0, 2, T - 1]
    for drawn in (art.links, art.tip_surfaces, art.obj_surfaces, art.tip_paths, art.obj_paths):
        assert len(drawn) == 3 and all(a.axes is ax for a in drawn)
    path = np.stack(art.contact_path.get_data_3d(), 1)
    assert path.shape == (T, 3)
    # the contact point is the fingertip point in the palm frame: O_t + T_r tip(tip_uv)
    o, R = fk(jnp.asarray(theta[2]))  # frame 2 is saved time 2
    np.testing.assert_allclose(path[2], o + R @ tip(jnp.asarray(tip_uv[2])), atol=1e-12)
    # the links: base, shoulder (d1 = 0.2), elbow, wrist = the fingertip origin (no tool)
    links = np.stack(art.links[1].get_data_3d(), 1)
    np.testing.assert_allclose(links[[0, 1]], [[0, 0, 0], [0, 0, 0.2]], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(np.diff(links, axis=0), axis=1), [0.2, 1.0, 0.8])
    np.testing.assert_allclose(links[-1], o, atol=1e-12)
    # the object path at frame k is obj(obj_uv) carried by motion(ts[k])
    ob, B = motion(ts[-1])
    np.testing.assert_allclose(
        np.stack(art.obj_paths[-1].get_data_3d(), 1)[1], ob + B @ obj(jnp.asarray(obj_uv[1]))
    )
    assert {"finger", "contact point"} <= {t.get_text() for t in art.legend.get_texts()}


def test_rolling_scene_plot_without_axes_skips_stopped_times_and_checks_frames():
    fk, tip, obj, motion, (ts, theta, tip_uv, obj_uv) = _fake_roll()
    theta = theta.copy()
    theta[-1] = np.inf  # after a stopping event
    art = plot.rolling_scene_plot(
        {"ts": ts, "theta": theta, "tip_uv": tip_uv, "obj_uv": obj_uv},
        fk,
        tip,
        obj,
        motion,
        resolution=6,
    )
    assert art.ax.name == "3d" and art.frames.tolist() == [0, len(ts) - 2]
    assert len(art.contact_path.get_data_3d()[0]) == len(ts) - 1
    with pytest.raises(ValueError, match="non-finite"):
        plot.rolling_scene_plot((ts, theta, tip_uv, obj_uv), fk, tip, obj, motion, frames=[-1])
    with pytest.raises(ValueError, match="indices"):
        plot.rolling_scene_plot((ts, theta, tip_uv, obj_uv), fk, tip, obj, motion, frames=[9])
    with pytest.raises(ValueError, match="one trajectory"):
        plot.rolling_scene_plot((ts, theta[None], tip_uv, obj_uv), fk, tip, obj, motion)


def test_rolling_scene_links_of_a_poe_finger():
    # a planar 2R finger as a product of exponentials: joints at the origin and at (1, 0, 0)
    fk = kj.PoEFinger(np.tile([0.0, 0, 1], (2, 1)), [[0.0, 0, 0], [1, 0, 0]], [1.7, 0, 0])
    theta = np.array([0.4, -0.9])
    o = np.asarray(fk(jnp.asarray(theta))[0])
    links = plot._link_points(fk, theta, o)
    np.testing.assert_allclose(np.linalg.norm(np.diff(links, axis=0), axis=1), [1.0, 0.7])
    np.testing.assert_allclose(links[1], [np.cos(0.4), np.sin(0.4), 0.0], atol=1e-12)
    # any other finger: only its fingertip origin
    assert plot._link_points(lambda th: fk(th), theta, o).shape == (1, 3)


@pytest.fixture(scope="module")
def planar():
    c, r, k = np.array([[0.0, 0], [3, 0]]), np.array([2.0, 2.2]), np.array([[0.0, 0], [1, 0]])
    hand = kj.PlanarHand(c, r, k)  # a double rocker
    return hand, kj.planar_workspace(hand, resolution=32, analytic=True, analytic_samples=100)


def test_planar_workspace_plot_draws_one_line_per_boundary_piece(planar):
    hand, W = planar
    assert W.analytic
    ax = Figure().add_subplot()
    art = plot.planar_workspace_plot(W, hand, ax=ax)
    assert art.ax is ax
    assert len(art.boundary) == len(art.fills) == len(W.boundary)
    assert len(art.pieces) == len(W.analytic)
    assert [ln.get_label() for ln in art.pieces] == [p.label for p in W.analytic]
    assert {ln.get_label() for ln in art.pieces} <= {"S1", "S2", "S3"}
    for ln, p in zip(art.pieces, W.analytic, strict=True):
        np.testing.assert_allclose(ln.get_xydata(), p.points)
        assert ln.get_color() == plot.S_COLORS[p.label]
    assert len(art.disks) == 2
    legend = [t.get_text() for t in art.legend.get_texts()]
    assert sorted(s for s in legend if s.startswith("S")) == sorted({p.label for p in W.analytic})
    assert all(a.axes is ax for a in art.boundary + art.pieces + art.disks)


def test_planar_workspace_plot_without_axes_hand_or_analytic_pieces(planar):
    _, W = planar
    art = plot.planar_workspace_plot(types.SimpleNamespace(boundary=W.boundary, analytic=None))
    assert art.pieces == [] and art.disks == [] and len(art.boundary) == len(W.boundary)
    bad = types.SimpleNamespace(boundary=[], analytic=[types.SimpleNamespace(label="S9")])
    with pytest.raises(ValueError, match="S1, S2 or S3"):
        plot.planar_workspace_plot(bad, ax=Figure().add_subplot())


def test_spatial_workspace_plot_colours_every_face_by_its_label():
    ang = np.arange(3) * 2 * np.pi / 3
    ring = np.stack([np.cos(ang), np.sin(ang), 0 * ang], 1)
    hand = kj.SpatialHand(1.5 * ring, np.ones(3), ring)
    W = kj.spatial_workspace(hand, resolution=6)
    nf = len(W.faces)
    fig = Figure()
    ax = fig.add_subplot(projection="3d")
    art = plot.spatial_workspace_plot(W, hand, ax=ax)
    assert art.ax is ax and art.mesh.axes is ax
    fig.savefig(io.BytesIO(), format="png")  # the 3-D faces are projected when drawn
    assert len(art.mesh.get_paths()) == nf and len(art.mesh.get_facecolor()) == nf
    assert art.labels is not None and art.labels.shape == (nf,)
    assert set(art.labels.tolist()) <= set(range(1, 8))
    legend = [t.get_text() for t in art.legend.get_texts()]
    assert legend == [f"S{i}" for i in np.unique(art.labels)]
    # given labels, no axes: a new 3-D figure; colours follow the labels
    labels = np.arange(nf) % 7 + 1
    art = plot.spatial_workspace_plot(W, labels=labels)
    assert art.ax.name == "3d" and len(art.mesh.get_facecolor()) == nf
    drawn = art.mesh.get_facecolor()[:, :3]  # depth-sorted by matplotlib: compare as multisets
    want = np.array([matplotlib.colors.to_rgb(plot.S_COLORS[f"S{i}"]) for i in labels])
    np.testing.assert_allclose(
        np.unique(drawn, axis=0, return_counts=True)[1],
        np.unique(want, axis=0, return_counts=True)[1],
    )
    np.testing.assert_allclose(np.unique(drawn, axis=0), np.unique(want, axis=0))
    # no labels, no hand: one colour, no legend
    art = plot.spatial_workspace_plot(W, ax=_axes_3d())
    assert art.labels is None and art.legend is None
    with pytest.raises(ValueError, match="labels"):
        plot.spatial_workspace_plot(W, labels=np.full(nf, 8), ax=_axes_3d())


def test_rolling_scene_plot_compiles_once_for_many_frames():
    """A second picture of the same scene (an animation draws one per frame) compiles nothing:
    the geometry's program is cached across calls."""
    from compile_count import compilations

    fk, tip, obj, motion, sol = _fake_roll()
    plot.rolling_scene_plot(sol, fk, tip, obj, motion, frames=[0], resolution=6)
    with compilations() as seen:
        for k in (1, 2):
            plot.rolling_scene_plot(sol, fk, tip, obj, motion, frames=[k], resolution=6)
    assert seen == [], seen

"""Bad values for every public function of kerrjax (issue 19, items 1 and 8).

`CASES` is a table: one entry per public name of `kerrjax`, each with its bad-value cases. A case
is either `raises(match, fn)` (a concrete bad value: `ValueError` whose message names the
argument) or `code(result, fn)` (a traced bad value, under `jax.jit`: the function reports it by
its result code, or by NaN where it has no result field). Names with no value to check are in
`SKIP`, each with its reason. `test_every_public_name_is_listed` fails for a new public name that
is in neither: add it to `CASES` with its own cases (or to `SKIP`, saying why).

Kept fast (the CI suite is near its time limit): tiny inputs, checks that raise before anything
compiles, and only a few jitted cases, each compiling one small program.
"""

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from grasp_refs import SHAPE_ERRORS

import kerrjax as kj

# --- shared, cheap inputs --------------------------------------------------------------------

EX = kj.paper_example()
POS, FRAMES, MODEL = EX.positions, EX.frames, EX.model
W, F, A, P, J = EX.W, EX.F, EX.A, EX.P, EX.J
SKEWED = np.asarray(FRAMES).copy()
SKEWED[1, :, 0] *= 1.01  # a tangent 1 % too long: not orthonormal
NAN_FRAMES = np.asarray(FRAMES).copy()
NAN_FRAMES[0, 0, 0] = np.nan

C2 = np.array([[0.0, 0.0], [2.0, 0.0]])
U2 = np.array([[0.0, 0.0], [1.0, 0.0]])
PH = kj.PlanarHand(C2, np.array([1.0, 1.0]), U2)
C3 = 2.0 * np.eye(3)
SH = kj.SpatialHand(C3, np.array([1.0, 1.0, 1.0]), 0.3 * np.eye(3))
SH2 = kj.SpatialHand(C3[:2], np.array([1.0, 1.0]), 0.3 * np.eye(3)[:2])
XS, YS = np.linspace(-1.0, 3.0, 5), np.linspace(-1.0, 1.0, 3)
DISKS = [kj.disk_margin(C2[0], 1.0), kj.disk_margin(C2[1], 1.0)]
TWO_LINK = (np.zeros(2), np.array([1.0, 0.8]), np.array([-1.0, 1.0]), np.array([0.0, 2.0]))
KEY = jax.random.PRNGKey(0)
FK3 = kj.finger_3r((0.2, 1.0, 0.8))


@dataclasses.dataclass(frozen=True)
class Case:
    fn: Callable
    match: str | None = None  # a ValueError naming the argument
    result: object = None  # or a result code (an equinox enumeration item) / "nan"
    errors: tuple = (ValueError,)


def raises(match: str, fn: Callable, errors=(ValueError,)) -> Case:
    return Case(fn, match=match, errors=errors)


def shape(name: str, fn: Callable) -> Case:
    """A wrong shape or type: kerrjax's ValueError or, when the runtime type checker (on in this
    suite) sees it first, jaxtyping's TypeCheckError, naming the argument `name`."""
    return Case(fn, match=rf"`{name}`|parameter '{name}'", errors=SHAPE_ERRORS)


def code(result, fn: Callable) -> Case:
    return Case(fn, result=result)


# --- shared compiled functions (one compilation each) ----------------------------------------


@jax.jit
def _smoothed_result(temperature):
    return kj.smoothed_margin(W, F, A, P, temperature=temperature).result


@jax.jit
def _fc_result(mu):
    return kj.ferrari_canny(POS, FRAMES, MODEL, mu, mu_t=0.5).result


@jax.jit
def _area_traced(temperature):
    return kj.planar_workspace_area_smooth(PH, x=XS, y=YS, temperature=temperature)


def _frames(skewed_frames):
    return kj.grasp_matrix(POS, skewed_frames, MODEL)


CASES: dict[str, list[Case]] = {
    # --- section 3: workspaces ---
    "PlanarHand": [
        raises("radii", lambda: kj.PlanarHand(C2, np.array([-1.0, 1.0]), U2)),
        raises("radii", lambda: kj.PlanarHand(C2, np.array([np.nan, 1.0]), U2)),
        shape("radii", lambda: kj.PlanarHand(C2, np.array([1.0, 1.0, 1.0]), U2)),
    ],
    "SpatialHand": [
        raises("radii", lambda: kj.SpatialHand(C3, np.array([1.0, -0.5, 1.0]), np.eye(3))),
        raises("radii", lambda: kj.SpatialHand(C3, np.array([1.0, np.inf, 1.0]), np.eye(3))),
        raises("centers", lambda: kj.SpatialHand(C3[:1], np.array([1.0]), np.eye(3)[:1])),
    ],
    "planar_workspace_member": [shape("points", lambda: kj.planar_workspace_member(XS, PH))],
    "planar_workspace_margin": [shape("points", lambda: kj.planar_workspace_margin(XS, PH))],
    "planar_orientation_range": [shape("points", lambda: kj.planar_orientation_range(XS, PH))],
    "planar_workspace_sample": [raises("`n`", lambda: kj.planar_workspace_sample(KEY, PH, 0))],
    "spatial_workspace_sample": [
        raises("`n`", lambda: kj.spatial_workspace_sample(KEY, 0, SH)),
        raises("`tries`", lambda: kj.spatial_workspace_sample(KEY, 4, SH, tries=0)),
        shape("key", lambda: kj.spatial_workspace_sample(jnp.zeros(3, jnp.uint32), 4, SH)),
    ],
    "planar_workspace_area_smooth": [
        raises(
            "temperature", lambda: kj.planar_workspace_area_smooth(PH, x=XS, y=YS, temperature=0.0)
        ),
        raises(
            "temperature", lambda: kj.planar_workspace_area_smooth(PH, x=XS, y=YS, temperature=-1.0)
        ),
        raises(
            "temperature",
            lambda: kj.planar_workspace_area_smooth(PH, x=XS, y=YS, temperature=np.nan),
        ),
        raises("`x`", lambda: kj.planar_workspace_area_smooth(PH, x=XS[::-1], y=YS)),
        raises("`y`", lambda: kj.planar_workspace_area_smooth(PH, x=XS, y=YS[:1])),
        code("nan", lambda: _area_traced(-1.0)),
        code("nan", lambda: _area_traced(0.0)),
    ],
    "planar_workspace": [
        raises("padding", lambda: kj.planar_workspace(PH, padding=0)),
        raises("resolution", lambda: kj.planar_workspace(PH, resolution=0)),
        shape("resolution", lambda: kj.planar_workspace(PH, resolution=2.5)),  # pyright: ignore[reportArgumentType]
    ],
    "planar_dexterous_workspace": [
        raises("min_range", lambda: kj.planar_dexterous_workspace(PH, min_range=-1.0)),
        raises("resolution", lambda: kj.planar_dexterous_workspace(PH, resolution=0)),
        raises("padding", lambda: kj.planar_dexterous_workspace(PH, padding=-1)),
    ],
    "general_planar_workspace": [
        raises(
            "box",
            lambda: kj.general_planar_workspace(DISKS, U2, box=(np.ones(2), -np.ones(2))),
        ),
        raises(
            "box",
            lambda: kj.general_planar_workspace(DISKS, U2, box=(np.zeros(2), np.array([1.0, 0]))),
        ),
        raises(
            "resolution",
            lambda: kj.general_planar_workspace(
                DISKS, U2, box=(-np.ones(2), np.ones(2)), resolution=0
            ),
        ),
        raises(
            "n_angles",
            lambda: kj.general_planar_workspace(
                DISKS, U2, box=(-np.ones(2), np.ones(2)), n_angles=0
            ),
        ),
        shape("box", lambda: kj.general_planar_workspace(DISKS, U2, box=np.ones(2))),  # pyright: ignore[reportArgumentType]
    ],
    "general_planar_margin": [
        raises("n_angles", lambda: kj.general_planar_margin(XS[:2], DISKS, U2, n_angles=0)),
        raises("finger_margins", lambda: kj.general_planar_margin(XS[:2], [], U2[:0])),
        shape("contacts", lambda: kj.general_planar_margin(XS[:2], DISKS, np.zeros((3, 2)))),
    ],
    "general_planar_sample": [
        raises(
            "`n`",
            lambda: kj.general_planar_sample(KEY, 0, kj.disk_sampler(C2[0], 1.0), DISKS, U2),
        ),
    ],
    "disk_margin": [
        raises("radius", lambda: kj.disk_margin(np.zeros(2), -1.0)),
        raises("radius", lambda: kj.disk_margin(np.zeros(2), np.nan)),
        shape("center", lambda: kj.disk_margin(np.zeros(3), 1.0)),
    ],
    "disk_sampler": [raises("radius", lambda: kj.disk_sampler(np.zeros(2), -1.0))],
    "two_link_finger": [
        raises(
            "lengths", lambda: kj.two_link_finger(np.zeros(2), np.array([1.0, -0.5]), *TWO_LINK[2:])
        ),
        raises(
            "lengths", lambda: kj.two_link_finger(np.zeros(2), np.array([0.0, 1.0]), *TWO_LINK[2:])
        ),
        raises(
            "limits1", lambda: kj.two_link_finger(*TWO_LINK[:2], np.array([1.0, -1.0]), TWO_LINK[3])
        ),
        raises("limits2", lambda: kj.two_link_finger(*TWO_LINK[:3], np.array([0.0, 7.0]))),
    ],
    "fk_sampler": [
        raises("limits1", lambda: kj.fk_sampler(lambda t: t, np.array([1.0, -1.0]), TWO_LINK[3])),
        raises("limits2", lambda: kj.fk_sampler(lambda t: t, TWO_LINK[2], np.array([0.0, np.nan]))),
    ],
    "grashof": [
        raises("ground", lambda: kj.grashof(-1.0, 1.0, 1.0, 1.0)),
        raises("output", lambda: kj.grashof(1.0, 1.0, 1.0, np.nan)),
        raises("rtol", lambda: kj.grashof(1.0, 1.0, 1.0, 1.0, rtol=-1e-9)),
    ],
    "hand_grashof": [
        raises("radii", lambda: kj.hand_grashof(kj.PlanarHand(C2, np.array([1.0, -1.0]), U2)))
    ],
    "coupler_curve": [
        raises("`n`", lambda: kj.coupler_curve(PH, n=0)),
        raises("crank", lambda: kj.coupler_curve(PH, crank=2)),
    ],
    "coupler_sextic": [shape("points", lambda: kj.coupler_sextic(XS, PH))],
    "analytic_boundary": [
        raises("`n`", lambda: kj.analytic_boundary(PH, n=1)),
        raises("tol", lambda: kj.analytic_boundary(PH, tol=-1.0)),
    ],
    "spatial_workspace_margin": [shape("points", lambda: kj.spatial_workspace_margin(XS, SH))],
    "spatial_workspace_member": [shape("points", lambda: kj.spatial_workspace_member(XS, SH))],
    "spatial_shell_bounds": [shape("points", lambda: kj.spatial_shell_bounds(XS, SH))],
    "spatial_workspace_volume_smooth": [
        raises(
            "temperature",
            lambda: kj.spatial_workspace_volume_smooth(SH, x=XS, y=XS, z=XS, temperature=0.0),
        ),
        raises(
            "temperature",
            lambda: kj.spatial_workspace_volume_smooth(SH, x=XS, y=XS, z=XS, temperature=-0.1),
        ),
        raises("`z`", lambda: kj.spatial_workspace_volume_smooth(SH, x=XS, y=XS, z=XS[::-1])),
        raises("chunk", lambda: kj.spatial_workspace_volume_smooth(SH, x=XS, y=XS, z=XS, chunk=0)),
    ],
    "spatial_workspace": [
        raises("resolution", lambda: kj.spatial_workspace(SH, resolution=0)),
        raises("padding", lambda: kj.spatial_workspace(SH, padding=0)),
        raises("chunk", lambda: kj.spatial_workspace(SH, chunk=0)),
        # (a type-hint error where the suite checks hints, else a ValueError naming it)
        raises("progress", lambda: kj.spatial_workspace(SH, progress="yes"), SHAPE_ERRORS),
    ],
    "spatial_orientation_range": [
        raises("n_rotations", lambda: kj.spatial_orientation_range(C3, SH, n_rotations=0)),
        raises("n_angles", lambda: kj.spatial_orientation_range(C3, SH, n_angles=0)),
        shape("points", lambda: kj.spatial_orientation_range(XS, SH)),
    ],
    "spatial_dexterous_workspace": [
        raises("required", lambda: kj.spatial_dexterous_workspace(SH, required=-1.0)),
        raises("n_axes", lambda: kj.spatial_dexterous_workspace(SH, n_axes=0)),
        raises("progress", lambda: kj.spatial_dexterous_workspace(SH, progress=1), SHAPE_ERRORS),
    ],
    "spatial_boundary_labels": [
        raises("tol", lambda: kj.spatial_boundary_labels(C3, SH, tol=-1.0)),
        raises("hand", lambda: kj.spatial_boundary_labels(C3, SH2)),
    ],
    "pair_surface_meridian": [
        raises("pair", lambda: kj.pair_surface_meridian(SH, pair=(1, 1))),
        raises("`n`", lambda: kj.pair_surface_meridian(SH, n=1)),
    ],
    "s7_mechanism": [
        raises("`R`", lambda: kj.s7_mechanism(2.0 * np.eye(3), SH)),
        raises("`R`", lambda: kj.s7_mechanism(np.diag([1.0, 1.0, -1.0]), SH)),
        raises("hand", lambda: kj.s7_mechanism(np.eye(3), SH2)),
    ],
    "s7_surface": [
        raises("n_rotations", lambda: kj.s7_surface(SH, n_rotations=0)),
        raises("bisections", lambda: kj.s7_surface(SH, bisections=0)),
    ],
    "MarginOptimizer": [
        raises("n_starts", lambda: kj.MarginOptimizer(n_starts=0)),
        raises("n_starts", lambda: kj.MarginOptimizer(n_seeds=4, n_starts=8)),
    ],
    # --- section 1: grasp forces ---
    "grasp_matrix": [
        raises("frames", lambda: _frames(SKEWED)),
        raises("frames", lambda: _frames(NAN_FRAMES)),
        raises("frames", lambda: _frames(2.0 * np.asarray(FRAMES))),
        raises("model", lambda: kj.grasp_matrix(POS, FRAMES, "sticky")),
        shape("frames", lambda: kj.grasp_matrix(POS, FRAMES[:1])),
    ],
    "hand_jacobian": [
        raises(
            "frames", lambda: kj.hand_jacobian(POS, SKEWED, MODEL, EX.joint_points, EX.joint_axes)
        ),
    ],
    "null_space": [
        raises("rtol", lambda: kj.null_space(W, rtol=-1e-12)),
        raises("rtol", lambda: kj.null_space(W, rtol=np.nan)),
        raises("rtol", lambda: kj.null_space(W, rtol=1.0)),
        shape("W", lambda: kj.null_space(W[:5])),
    ],
    "particular_solution": [
        raises("rtol", lambda: kj.particular_solution(W, F, rtol=-1.0)),
        shape("F", lambda: kj.particular_solution(W, F[:5])),
    ],
    "friction_constraints": [
        raises("`mu`", lambda: kj.friction_constraints(MODEL, -0.1, 0.5)),
        raises("`mu`", lambda: kj.friction_constraints(MODEL, 1e12, 0.5)),
        raises("`mu`", lambda: kj.friction_constraints(MODEL, np.nan, 0.5)),
        raises("mu_t", lambda: kj.friction_constraints(MODEL, 0.25, -0.5)),
        raises("facets", lambda: kj.friction_constraints(MODEL, 0.25, 0.5, facets=2)),
        shape("facets", lambda: kj.friction_constraints(MODEL, 0.25, 0.5, facets=4.5)),  # pyright: ignore[reportArgumentType]
    ],
    "friction_cones": [
        raises("`mu`", lambda: kj.friction_cones(MODEL, -0.1)),
        raises("`mu`", lambda: kj.friction_cones(MODEL, 1e9)),
    ],
    "torque_constraints": [
        raises("tau_min", lambda: kj.torque_constraints(J, 5.0, -5.0)),
        raises("tau_min", lambda: kj.torque_constraints(J, np.nan, 5.0)),
        raises("tau_max", lambda: kj.torque_constraints(J, -1.0, [1.0, 2.0])),
    ],
    "normal_force_limits": [
        raises("c_max", lambda: kj.normal_force_limits(MODEL, -1.0)),
        raises("c_max", lambda: kj.normal_force_limits(MODEL, [1.0, 2.0, 3.0])),
    ],
    "stack_constraints": [
        raises("pairs", lambda: kj.stack_constraints()),
        Case(
            lambda: kj.stack_constraints((A, P), (A[:, :3], P)),
            match=r"pairs\[1\]|parameter 'pairs'",
            errors=SHAPE_ERRORS,
        ),
    ],
    "constraint_polygon": [
        shape("A", lambda: kj.constraint_polygon(W, F, A[:, :3], P)),
        shape("P", lambda: kj.constraint_polygon(W, F, A, P[:3])),
    ],
    "paper_example": [raises("`mu`", lambda: kj.paper_example(mu=-0.25))],
    "contact_frame": [shape("normal", lambda: kj.contact_frame(np.zeros(2)))],
    "surface_contacts": [
        shape("uv", lambda: kj.surface_contacts(kj.Sphere(1.0), np.zeros((2, 3)))),
    ],
    "internal_forces": [
        raises("tol", lambda: kj.internal_forces(W, F, A, P, tol=-1.0)),
        raises("`A`", lambda: kj.internal_forces(W, F, A[:0], P[:0])),
        raises("mu", lambda: kj.internal_forces(W, F, A, P, cones=kj.friction_cones(MODEL, -1.0))),
    ],
    "smoothed_margin": [
        raises("temperature", lambda: kj.smoothed_margin(W, F, A, P, temperature=0.0)),
        code(kj.GraspResults.invalid_temperature, lambda: _smoothed_result(0.0)),
        code(kj.GraspResults.invalid_temperature, lambda: _smoothed_result(-1.0)),
    ],
    "solve_lp": [
        shape("G", lambda: kj.solve_lp(jnp.ones(2), jnp.ones((3, 3)), jnp.ones(3))),
        shape(
            "method",
            lambda: kj.solve_lp(jnp.ones(2), jnp.ones((3, 2)), jnp.ones(3), method="x"),  # pyright: ignore[reportArgumentType]
        ),
    ],
    "solve_socp": [
        shape(
            "G",
            lambda: kj.solve_socp(jnp.ones(2), jnp.ones((3, 2)), jnp.ones(3), kj.Cones(linear=1)),
        ),
    ],
    "Cones": [
        raises("linear", lambda: kj.Cones(linear=-1)),
        raises("second_order", lambda: kj.Cones(second_order=(1,))),
    ],
    "ferrari_canny": [
        raises("`mu`", lambda: kj.ferrari_canny(POS, FRAMES, MODEL, -1.0, mu_t=0.5)),
        raises("mu_t", lambda: kj.ferrari_canny(POS, FRAMES, MODEL, 0.5, mu_t=-0.5)),
        code(kj.FerrariCannyResults.invalid_value, lambda: _fc_result(-1.0)),
    ],
    "ferrari_canny_exact": [
        raises("`mu`", lambda: kj.ferrari_canny_exact(POS, FRAMES, MODEL, -1.0, mu_t=0.5)),
    ],
    "grasp_quality": [
        raises("`mu`", lambda: kj.grasp_quality(POS, FRAMES, MODEL, mu=-1.0, mu_t=0.5, f_max=1.0)),
        raises("f_max", lambda: kj.grasp_quality(POS, FRAMES, MODEL, mu=1.0, mu_t=0.5, f_max=0.0)),
    ],
    "min_contact_force": [
        raises("`mu`", lambda: kj.min_contact_force(W, F, MODEL, -1.0, mu_t=0.5)),
        raises("`mu`", lambda: kj.min_contact_force(W, F, MODEL, 1e12, mu_t=0.5)),
        shape("F", lambda: kj.min_contact_force(W, F[:3], MODEL, 1.0, mu_t=0.5)),
    ],
    "force_closure": [
        raises("`mu`", lambda: kj.force_closure(POS, FRAMES, MODEL, -1.0, mu_t=0.5)),
        raises("frames", lambda: kj.force_closure(POS, SKEWED, MODEL, 0.5, mu_t=0.5)),
    ],
    "design_grasp": [
        raises(
            "`mu`",
            lambda: kj.design_grasp(
                kj.Sphere(1.0), "point", None, n_contacts=3, mu=-0.5, f_max=1.0, key=KEY
            ),
        ),
        raises(
            "progress",
            lambda: kj.design_grasp(
                kj.Sphere(1.0), "point", None, n_contacts=3, mu=0.5, f_max=1.0, key=KEY, progress=2
            ),
            SHAPE_ERRORS,
        ),
    ],
    # --- section 2: rolling contact ---
    "Sphere": [
        raises("Sphere.radius", lambda: kj.Sphere(-1.0)),
        raises("Sphere.radius", lambda: kj.Sphere(0.0)),
        raises(
            "Sphere.lower",
            lambda: kj.Sphere(1.0, lower=np.array([1.0, 0.5]), upper=np.array([0.0, 1.0])),
        ),
    ],
    "Ellipsoid": [
        raises("Ellipsoid.semi_axes", lambda: kj.Ellipsoid(np.array([1.0, -1.0, 1.0]))),
        raises("Ellipsoid.lower", lambda: kj.Ellipsoid(lower=np.array([0.0, np.nan]))),
    ],
    "Cylinder": [raises("Cylinder.radius", lambda: kj.Cylinder(-0.5))],
    "Torus": [
        raises("Torus.minor", lambda: kj.Torus(2.0, -0.5)),
        raises("Torus.major", lambda: kj.Torus(np.nan, 0.5)),
    ],
    "Superellipsoid": [
        raises("Superellipsoid.semi_axes", lambda: kj.Superellipsoid(np.array([1.0, 1.0, 0.0]))),
        raises("Superellipsoid.eps1", lambda: kj.Superellipsoid(eps1=-1.0)),
    ],
    "DHFinger": [
        raises(
            "DHFinger.lower", lambda: kj.DHFinger([1.0], [0.0], [0.0], lower=[1.0], upper=[0.0])
        ),
        raises("DHFinger.base_R", lambda: kj.DHFinger([1.0], [0.0], [0.0], base_R=2 * np.eye(3))),
        raises("DHFinger.tool_R", lambda: kj.DHFinger([1.0], [0.0], [0.0], tool_R=-np.eye(3))),
        raises("DHFinger.a", lambda: kj.DHFinger([np.nan], [0.0], [0.0])),
        raises("DHFinger.alpha", lambda: kj.DHFinger([1.0, 1.0], [0.0], [0.0, 0.0])),
    ],
    "PoEFinger": [
        raises(
            "PoEFinger.home_R",
            lambda: kj.PoEFinger([[0.0, 0, 1]], [[0.0, 0, 0]], np.ones(3), 2 * np.eye(3)),
        ),
        raises(
            "PoEFinger.lower",
            lambda: kj.PoEFinger([[0.0, 0, 1]], [[0.0, 0, 0]], np.ones(3), lower=[np.nan]),
        ),
        raises("non-zero", lambda: kj.PoEFinger([[0.0, 0, 0]], [[0.0, 0, 0]], np.ones(3))),
    ],
    "finger_3r": [
        raises(r"lengths\[1\]", lambda: kj.finger_3r((0.2, -1.0, 0.8))),
        raises("lengths", lambda: kj.finger_3r((0.2, 1.0))),
        raises("lower", lambda: kj.finger_3r(lower=[1.0, 1.0, 1.0], upper=[0.0, 0.0, 0.0])),
    ],
    "planar_finger": [
        raises("lengths", lambda: kj.planar_finger([1.0, -0.5])),
        raises("lengths", lambda: kj.planar_finger([[1.0]])),
    ],
    "finger_jacobians": [shape("theta", lambda: kj.finger_jacobians(FK3, np.zeros((3, 1))))],
    "surface_frame": [shape("u", lambda: kj.surface_frame(kj.Sphere(1.0), np.zeros(3)))],
    "surface_normal": [raises("`u`", lambda: kj.surface_normal(kj.Sphere(1.0))(np.zeros(3)))],
    "Hand": [
        raises(
            r"theta0\[0\]",
            lambda: kj.Hand([FK3], [kj.Sphere(0.1)], [np.zeros(2)], np.zeros((1, 2))),
        ),
        raises(
            "tip_uv0", lambda: kj.Hand([FK3], [kj.Sphere(0.1)], [np.zeros(3)], np.zeros((2, 2)))
        ),
        raises(
            "iterations",
            lambda: kj.Hand([FK3], [kj.Sphere(0.1)], [np.zeros(3)], np.zeros((1, 2)), iterations=0),
        ),
    ],
    "RollSteps": [
        raises("RollSteps.max_steps", lambda: kj.RollSteps(max_steps=0)),
        raises("RollSteps.rtol", lambda: kj.RollSteps(rtol=-1.0)),
    ],
    "RollEvents": [raises("RollEvents.singular_tol", lambda: kj.RollEvents(singular_tol=-1.0))],
    "RollConstraints": [
        raises("RollConstraints.project", lambda: kj.RollConstraints(project=-1)),
        raises("RollConstraints.length_scale", lambda: kj.RollConstraints(length_scale=0.0)),
    ],
    "Compaction": [
        raises("Compaction.min_width", lambda: kj.Compaction(min_width=0)),
        raises("Compaction.fractions", lambda: kj.Compaction(fractions=(2.0,))),
    ],
    # --- the shared core ---
    "skew": [shape("n", lambda: kj.skew(np.zeros(2)))],
    "vee": [shape("m", lambda: kj.vee(np.zeros((2, 2))))],
    "so3_exp": [shape("w", lambda: kj.so3_exp(np.zeros(2)))],
    "so3_log": [shape("r", lambda: kj.so3_log(np.zeros((2, 2))))],
    "rotation_angle": [
        Case(
            lambda: kj.rotation_angle(np.zeros((2, 2))),
            match=r"`m`|parameter 'r'",
            errors=SHAPE_ERRORS,
        )
    ],
}

#: Public names with no bad-value case here, and why.
SKIP: dict[str, str] = {
    # data: constants, result enumerations, result and solution modules (built by kerrjax)
    "CONTACT_MODELS": "a constant dict",
    "RESULTS": "a result enumeration",
    "GraspResults": "a result enumeration",
    "RollResults": "a result enumeration",
    "WorkspaceResults": "a result enumeration",
    "FerrariCannyResults": "a result enumeration",
    "GraspForces": "a result module, built by internal_forces",
    "SmoothedMargin": "a result module, built by smoothed_margin",
    "LPSolution": "a result module, built by solve_lp",
    "SOCPSolution": "a result module, built by solve_socp",
    "MinContactForce": "a result module, built by min_contact_force",
    "ForceClosure": "a result module, built by force_closure",
    "FerrariCanny": "a result module, built by ferrari_canny",
    "GraspQuality": "a result module, built by grasp_quality",
    "GraspDesign": "a result module, built by design_grasp",
    "PaperExample": "a data module, built by paper_example",
    "FrictionCones": "a data module, built (and checked) by friction_cones",
    "GrashofClass": "a result module, built by grashof",
    "PlanarWorkspace": "a result module, built by planar_workspace",
    "SpatialWorkspace": "a result module, built by spatial_workspace",
    "SpatialSamples": "a result module, built by spatial_workspace_sample",
    "DexterousWorkspace": "a result module, built by planar_dexterous_workspace",
    "SpatialDexterousWorkspace": "a result module, built by spatial_dexterous_workspace",
    "SurfaceFrame": "a result module, built by surface_frame",
    "RollSolution": "a result module, built by roll",
    "HandReach": "a result module, built by reach",
    "Eq30": "a result module, built by eq30",
    # functions without a value constraint of their own
    "Plane": "no fields",
    "flipped": "wraps any surface callable; no values",
    "chart_quality": "any 3 x 2 Jacobian is valid (a degenerate chart gives 0)",
    "normalize": "any array is valid (zero vectors are handled)",
    "compilation_cache_dir": "no arguments (environment variables: tests/test_cache.py)",
    "enable_compilation_cache": "an unusable directory is not an error (tests/test_cache.py)",
    "result_message": "takes a result item, no values",
    "sharded": "wraps a function; the mesh and axes are checked when it is called",
    # rolling: each compiles a solver (too slow for this file); their option modules
    # (RollSteps, RollEvents, RollConstraints, Compaction) and Hand are tested above
    "roll": "compiles the integrator: its options are tested through RollSteps etc.",
    "roll_batch": "compiles the integrator: its options are tested through RollSteps etc.",
    "solve_contact": "compiles a Newton solve; tested in tests/test_rolling*.py",
    "place_object": "compiles a Newton solve; tested in tests/test_rolling*.py",
    "contact_residuals": "its inputs are states; shapes tested in tests/test_rolling*.py",
    "contact_rates": "its inputs are states; shapes tested in tests/test_rolling*.py",
    "eq30": "its inputs are states; shapes tested in tests/test_rolling_eq30.py",
    "reach": "compiles a Newton solve per finger; tested in tests/test_hand.py",
    "SmoothMotion": "any coefficients describe a motion; R0 is not checked yet (see issue 19)",
}


def _public_names():
    names = getattr(kj, "__all__", None)
    if names is None:  # kerrjax has no __all__ (yet): its public, non-module attributes
        names = [
            n for n in dir(kj) if not n.startswith("_") and not isinstance(getattr(kj, n), type(np))
        ]
    return sorted(names)


def test_every_public_name_is_listed():
    names = set(_public_names())
    missing = sorted(names - set(CASES) - set(SKIP))
    assert not missing, f"add these public names to CASES (or SKIP, with a reason): {missing}"
    assert not (set(CASES) & set(SKIP)), "a name is both tested and skipped"
    stale = sorted((set(CASES) | set(SKIP)) - names)
    assert not stale, f"not public names of kerrjax: {stale}"
    assert all(CASES.values()), "every CASES entry needs at least one case"


_PARAMS = [
    pytest.param(case, id=f"{name}-{i}")
    for name, cases in CASES.items()
    for i, case in enumerate(cases)
]


@pytest.mark.parametrize("case", _PARAMS)
def test_bad_input(case: Case):
    if case.match is not None:
        with pytest.raises(case.errors, match=case.match):
            case.fn()
        return
    out = case.fn()
    if isinstance(case.result, str) and case.result == "nan":
        assert np.isnan(np.asarray(out)).all()
    else:
        assert out == case.result, f"got {kj.result_message(out)!r}"

"""Axisymmetric (swirl-free) geometry: scene, kinematics on the axis, schemes with L33,
exact checks against homogeneous uniaxial extension and the streamline reference."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from scipy import sparse

import orientflow as of
from orientflow.derivatives import derivative, derivative_matrix
from orientflow.divergence import _project
from orientflow.gradients import add_velocity_noise, divergence_free_projection
from orientflow.homogeneous import homogeneous_linearised
from orientflow.kinematics import Kinematics, kinematics_of
from orientflow.reference import reference_solution, solution_error
from orientflow.scenes import read_scene, save_scene
from orientflow.scenes.scene import Scene, SceneError
from orientflow.scenes.silo import cone_velocity, silo_velocity
from orientflow.schemes.spaces import PlanarSpace, choose_space

SCHEMES = ("explicit", "heun", "implicit", "crank_nicolson", "implicit_linear",
           "crank_nicolson_linear", "semi_lagrangian")


def _extension_scene(ny: int, rate: float = 0.2, v0: float = 5.0, nx: int = 9,
                     A0: np.ndarray | None = None) -> Scene:
    """Uniaxial extension along the axis: u = -rate r / 2, v = v0 + rate y (mm, mm/s)."""
    x = np.linspace(0.0, 16.0, nx)
    y = np.linspace(0.0, 60.0, ny)
    u = np.broadcast_to(-0.5 * rate * x, (ny, nx))
    v = np.broadcast_to((v0 + rate * y)[:, None], (ny, nx))
    if A0 is None:
        A0 = np.diag([0.3, 0.4, 0.3])  # regular on the axis: A_rr = A_theta_theta
    return Scene(x=x, y=y, u=u, v=v, r_g=0.6, A_inlet=np.broadcast_to(A0, (nx, 3, 3)),
                 geometry="axisymmetric", name="extension")


def _extension_exact(scene: Scene, rate: float, v0: float, lam: float, psi: float):
    L = np.diag([-0.5 * rate, rate, -0.5 * rate])
    t = np.log((v0 + rate * scene.y) / v0) / rate  # travel time from the inlet row
    return homogeneous_linearised(scene.A_inlet[0], L, lam, psi, t)


def test_geometry_is_validated_and_survives_the_file(tmp_path):
    silo = of.kinematic_silo(ny=30)
    assert silo.geometry == "axisymmetric" and silo.radius is silo.x
    path = save_scene(silo, tmp_path / "silo.h5")
    back = read_scene(path)
    assert back.geometry == "axisymmetric"
    np.testing.assert_array_equal(back.u, silo.u)
    # A file written before the attribute existed loads as planar.
    hopper = of.kinematic_hopper(nx=12, ny=10, window=None)
    old = save_scene(hopper, tmp_path / "old.h5")
    with h5py.File(old, "a") as f:
        del f.attrs["geometry"]
        f.attrs["format_version"] = 1
    assert read_scene(old).geometry == "planar" and read_scene(old).radius is None
    with pytest.raises(SceneError, match="geometry"):
        Scene(x=hopper.x, y=hopper.y, u=hopper.u, v=hopper.v, r_g=0.5,
              A_inlet=hopper.A_inlet, geometry="spherical")
    with pytest.raises(SceneError, match="radius .* must be >= 0"):
        Scene(x=hopper.x - 5.0, y=hopper.y, u=hopper.u, v=hopper.v, r_g=0.5,
              A_inlet=hopper.A_inlet, geometry="axisymmetric")
    with h5py.File(path, "a") as f:
        f.attrs["geometry"] = "spherical"
    with pytest.raises(SceneError, match="attribute 'geometry'"):
        read_scene(path)


def test_analytic_fields_are_incompressible_with_exact_gradients():
    r = np.linspace(0.0, 60.0, 9)[None, :]
    z = np.linspace(2.0, 150.0, 11)[:, None]
    h = 1e-5
    for velocity, args in ((silo_velocity, (65.0, 5.0, 2.0, 10.0)),
                           (cone_velocity, (0.5, 1.0, 1e4))):
        u, v, L = velocity(r, z, *args)
        up, vp, _ = velocity(r + h, z, *args)
        um, vm, _ = velocity(r - h, z, *args)  # r < 0 continues the field by symmetry
        width = 2 * h
        uz, vz, _ = velocity(r, z + h, *args)
        uzm, vzm, _ = velocity(r, z - h, *args)
        scale = np.abs(L).max()
        np.testing.assert_allclose(L[..., 0, 0], (up - um) / width, atol=1e-6 * scale)
        np.testing.assert_allclose(L[..., 1, 0], (vp - vm) / width, atol=1e-6 * scale)
        np.testing.assert_allclose(L[..., 0, 1], -(uz - uzm) / (2 * h), atol=1e-6 * scale)
        np.testing.assert_allclose(L[..., 1, 1], -(vz - vzm) / (2 * h), atol=1e-6 * scale)
        np.testing.assert_allclose(L[:, 1:, 2, 2], u[:, 1:] / r[:, 1:], atol=1e-12 * scale)
        np.testing.assert_allclose(L[:, 0, 2, 2], L[:, 0, 0, 0], rtol=1e-12)  # the axis limit
        assert np.abs(np.trace(L, axis1=-2, axis2=-1)).max() < 1e-12 * scale
        assert np.all(u[:, 0] == 0.0)
    u, _, _ = silo_velocity(np.array([65.0]), z, 65.0, 5.0, 2.0, 10.0)
    assert np.abs(u).max() < 1e-10  # dv/dr = 0 at the wall, so u = 0 there
    # The whole flow leaves through the orifice: sum of v over the cross-section.
    rr = np.linspace(0.0, 65.0, 20001)
    for height in (0.5, 80.0):
        _, v, _ = silo_velocity(rr, np.full_like(rr, height), 65.0, 5.0, 2.0, 10.0)
        flux = np.sum(0.5 * (rr[1:] * v[1:] + rr[:-1] * v[:-1]) * np.diff(rr)) * 2 * np.pi
        assert flux == pytest.approx(np.pi * 65.0**2 * 10.0, rel=1e-5)


def test_axis_uses_the_symmetry_condition_and_is_second_order():
    errors = []
    for refinement in (1, 2):
        spacing = 1.712 / refinement
        silo = of.kinematic_silo(nx=16 * refinement + 1, ny=30 * refinement + 1,
                                 spacing=spacing, height_above_orifice=30.0, window=None)
        L = kinematics_of(silo, gradient=None).L
        exact = silo.grad_exact
        # On the axis: the hoop rate is du/dr, dv/dr = 0 and du/dy = 0 exactly.
        np.testing.assert_array_equal(L[:, 0, 2, 2], L[:, 0, 0, 0])
        assert np.all(L[:, 0, 1, 0] == 0.0) and np.all(L[:, 0, 0, 1] == 0.0)
        np.testing.assert_allclose(L[:, 0, 0, 0], silo.u[:, 1] / spacing)
        errors.append([np.abs(L[::refinement, 0, a, b] - exact[::refinement, 0, a, b]).max()
                       for a, b in ((0, 0), (1, 1), (2, 2))])
        # Off the axis the hoop rate is u / r of the grid's u.
        np.testing.assert_allclose(L[:, 1:, 2, 2], silo.u[:, 1:] / silo.x[1:])
    orders = np.log2(np.array(errors[0]) / np.array(errors[1]))
    assert np.all(orders > 1.8), orders
    # A one-sided stencil at the axis would be first order in the hoop rate of a field odd
    # in r; the mirrored central stencil is exact for u linear in r.
    r = np.linspace(0.0, 10.0, 6)
    u = np.tile(-0.3 * r + 0.01 * r**3, (4, 1))
    L = Kinematics.from_velocity(u, np.ones_like(u), 2.0, 1.0, None, 0.0, radius=r).L
    assert L[0, 0, 2, 2] == pytest.approx(-0.3 + 0.01 * 4.0)
    assert derivative(u, 2.0, axis=1)[0, 0] != pytest.approx(L[0, 0, 0, 0])


def test_planar_space_accepts_L33_and_every_scheme_agrees_with_the_general_space():
    silo = of.kinematic_silo(nx=16, ny=40, height_above_orifice=40.0, window=None)
    assert isinstance(choose_space(kinematics_of(silo, exact=True), silo.A_inlet), PlanarSpace)
    for law in (of.Nadler(), of.LinearZeta()):
        for scheme in SCHEMES:
            substeps = 4 if scheme in ("explicit", "heun") else 1
            planar = of.solve(silo, law, scheme, exact_gradient=True, space="planar",
                              substeps=substeps)
            general = of.solve(silo, law, scheme, exact_gradient=True, space="general",
                               substeps=substeps)
            assert planar.diagnostics.space == "planar"
            np.testing.assert_allclose(planar.A, general.A, atol=1e-12, err_msg=scheme)
            # The hoop stretch acts: A33 differs from the same march without it.
            assert np.abs(planar.A[..., 2, 2] - silo.A_inlet[None, :, 2, 2]).max() > 1e-2


@pytest.mark.slow
def test_uniaxial_extension_on_the_axis_matches_the_exact_solution():
    rate, v0 = 0.2, 5.0
    law = of.Nadler()
    lam, psi = law(0.6, np.eye(3) / 3)
    errors = {}
    for ny in (31, 61, 121):
        scene = _extension_scene(ny, rate, v0)
        exact = _extension_exact(scene, rate, v0, float(lam), float(psi))
        # The finite differences of this linear field are exact, hoop rate included.
        np.testing.assert_allclose(kinematics_of(scene, gradient=None).L,
                                   np.broadcast_to(np.diag([-0.1, 0.2, -0.1]), (ny, 9, 3, 3)),
                                   atol=1e-14)
        for scheme in ("semi_lagrangian", "crank_nicolson_linear", "implicit"):
            solution = of.solve(scene, law, scheme, gradient=None)
            errors[scheme, ny] = np.abs(solution.A - exact[:, None]).max()
            A_axis = solution.A[:, 0]
            # Regular on the axis: A_rr = A_theta_theta stays, and A_rz stays 0.
            np.testing.assert_allclose(A_axis[:, 0, 0], A_axis[:, 2, 2], atol=1e-12)
            assert np.abs(A_axis[:, 0, 1]).max() < 1e-14
    for scheme in ("semi_lagrangian", "crank_nicolson_linear"):
        assert errors[scheme, 121] < 2e-4, errors
        order = np.log2(errors[scheme, 61] / errors[scheme, 121])
        assert order > 1.8, (scheme, order)
    assert errors["implicit", 121] < 3e-3
    # A generic (not axis-regular) inlet as a pure check of the local step.
    A0 = np.array([[0.5, 0.1, 0.0], [0.1, 0.2, 0.0], [0.0, 0.0, 0.3]])
    scene = _extension_scene(121, rate, v0, A0=A0)
    exact = _extension_exact(scene, rate, v0, float(lam), float(psi))
    solution = of.solve(scene, law, "semi_lagrangian", gradient=None)
    assert np.abs(solution.A - exact[:, None]).max() < 2e-4


def test_semi_lagrangian_converges_to_the_streamline_reference_on_the_silo(tmp_path):
    law = of.Nadler()
    errors = []
    for refinement in (1, 2):
        spacing = 3.424 / refinement
        silo = of.kinematic_silo(nx=8 * refinement + 1, ny=20 * refinement + 1,
                                 spacing=spacing, height_above_orifice=40.0,
                                 orifice_radius=7.5, window=None)
        nodes = np.zeros(silo.shape, bool)
        nodes[4 * refinement::4 * refinement, ::2 * refinement] = True
        reference = reference_solution(silo, law, nodes=nodes, cache_dir=tmp_path,
                                       rtol=1e-9, atol=1e-11)
        assert reference.computed.sum() == nodes.sum()
        assert np.all(reference.computed[:, 0] == nodes[:, 0])  # the axis streamline too
        solution = of.solve(silo, law, "semi_lagrangian", exact_gradient=True)
        errors.append(solution_error(solution.A, solution.valid, reference, nodes)
                      .mean_frobenius)
    assert errors[1] < 0.01
    assert np.log2(errors[0] / errors[1]) > 1.5, errors


def test_reference_of_the_conical_hopper_agrees_with_a_fine_march(tmp_path):
    cone = of.conical_hopper(nx=9, ny=25, spacing=2.0, outlet_radius=8.0)
    nodes = np.zeros(cone.shape, bool)
    nodes[6::6, ::2] = True
    reference = reference_solution(cone, of.Nadler(), nodes=nodes, cache_dir=False,
                                   rtol=1e-9, atol=1e-11)
    solution = of.solve(cone, of.Nadler(), "semi_lagrangian", exact_gradient=True)
    error = solution_error(solution.A, solution.valid, reference, nodes)
    assert error.n_nodes >= 10 and error.mean_frobenius < 5e-3


def test_axisymmetric_divergence_free_projection():
    silo = of.kinematic_silo(nx=17, ny=30, height_above_orifice=30.0, window=None)
    noisy = add_velocity_noise(silo, absolute=0.005, seed=3)
    radius = np.concatenate([-silo.x[:0:-1], silo.x])
    u = np.concatenate([-noisy.u[:, :0:-1], noisy.u], axis=1)
    v = np.concatenate([noisy.v[:, :0:-1], noisy.v], axis=1)
    u[:, silo.shape[1] - 1] = 0.0  # odd
    u_p, v_p = divergence_free_projection(u, v, silo.dx, silo.dy, radius)
    # It solves on the half grid; the same projection on the whole mirrored grid:
    axis = sparse.diags((radius == 0.0).astype(float))
    hoop = sparse.diags(np.where(radius == 0.0, 0.0, 1.0 / np.where(radius == 0.0, 1.0,
                                                                    radius)))
    Dx = derivative_matrix(radius.size, silo.dx)
    u_full, v_full = _project(u, v, (Dx + hoop + axis @ Dx).tocsr(),
                              derivative_matrix(silo.shape[0], silo.dy), None)
    np.testing.assert_allclose(u_p, u_full, atol=1e-10)
    np.testing.assert_allclose(v_p, v_full, atol=1e-10)
    L = Kinematics.from_velocity(u_p, v_p, silo.dx, silo.dy, None, 0.0,
                                 radius=radius).L
    divergence = np.trace(L, axis1=-2, axis2=-1)
    assert np.abs(divergence).max() < 1e-8 * np.abs(L).max()
    # And the estimator path through the scene keeps the field mirror-symmetric.
    kinematics = kinematics_of(noisy)
    assert kinematics.settings.get("divergence_free") == "yes"
    assert np.all(kinematics.u[:, 0] == 0.0)
    np.testing.assert_array_equal(kinematics.L[:, 0, 2, 2], kinematics.L[:, 0, 0, 0])


def test_a_window_off_the_axis_uses_one_sided_stencils_and_u_over_r():
    silo = of.kinematic_silo(nx=20, ny=30, height_above_orifice=30.0, window=None)
    annulus = silo.subgrid(columns=slice(3, None), name="annulus")
    assert annulus.geometry == "axisymmetric" and annulus.x[0] > 0
    L = kinematics_of(annulus, gradient=None).L
    np.testing.assert_allclose(L[..., 2, 2], annulus.u / annulus.x)
    np.testing.assert_allclose(L[..., 0, 0], derivative(annulus.u, annulus.dx, axis=1))
    solution = of.solve(annulus, of.Nadler(), "semi_lagrangian", gradient=None)
    assert solution.diagnostics.space == "planar" and solution.valid.any()


@pytest.mark.slow
def test_compiled_kernels_carry_the_hoop_rate():
    """The numba kernels (when numba is installed) march the silo as the numpy path does."""
    from orientflow.schemes import kernels

    if not kernels.enabled():
        pytest.skip("numba is not installed: only the numpy path exists")
    silo = of.kinematic_silo(nx=16, ny=40, height_above_orifice=40.0, window=None)
    for scheme, substeps in (("semi_lagrangian", 1), ("explicit", 4)):
        with kernels.forced(False):
            numpy_path = of.solve(silo, of.Nadler(), scheme, exact_gradient=True,
                                  substeps=substeps)
        with kernels.forced(True):
            compiled = of.solve(silo, of.Nadler(), scheme, exact_gradient=True,
                                substeps=substeps)
        general = of.solve(silo, of.Nadler(), scheme, exact_gradient=True, substeps=substeps,
                           space="general")
        np.testing.assert_allclose(compiled.A, numpy_path.A, atol=1e-12, err_msg=scheme)
        np.testing.assert_allclose(compiled.A, general.A, atol=1e-12, err_msg=scheme)

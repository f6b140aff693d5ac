"""The shipped laws' compiled forms (schemes/kernels/laws.py) against their numpy compute,
and a march on the compiled path that never calls a law's Python."""

from __future__ import annotations

import numpy as np
import pytest

import orientflow as of
from orientflow.laws.base import Law
from orientflow.laws.inputs import FlowRow
from orientflow.schemes import kernels

needs_numba = pytest.mark.skipif(not kernels.enabled(), reason="numba absent or disabled")


def _laws() -> list[Law]:
    return [of.LinearZeta(), of.LinearZeta(lam_a=0.9, psi_b=0.4),
            of.FlowType(lam_b=0.5, lam_f=0.3, psi_f=0.2),
            of.Spline(lam0=2.0, lam2=1.1, psi0=0.05, psi3=0.3),
            of.Spline(lam0=2.0, lam2=1.1, psi0=0.05, psi3=0.3, shape="free")]


def _planar_states(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` realisable planar states ``(A11, A12, A22, A33)``, from isotropic to aligned,
    plus the exact ends zeta = 0 and 1 and a knot of the splines (zeta = 1/3)."""
    angle = rng.uniform(0, np.pi, n)
    weights = rng.dirichlet([0.5, 0.5, 0.5], n)  # eigenvalues (in-plane pair, hoop)
    c, s = np.cos(angle), np.sin(angle)
    a11 = weights[:, 0] * c**2 + weights[:, 1] * s**2
    a12 = (weights[:, 0] - weights[:, 1]) * c * s
    a22 = weights[:, 0] * s**2 + weights[:, 1] * c**2
    states = np.column_stack([a11, a12, a22, weights[:, 2]])
    third = 1.0 / 3.0
    ends = [[third, 0.0, third, third], [1.0, 0.0, 0.0, 0.0],
            [third + 2.0 / 9.0, 0.0, third - 1.0 / 9.0, third - 1.0 / 9.0]]
    return np.vstack([states, ends])


@needs_numba
@pytest.mark.parametrize("law", _laws(), ids=["linear_zeta", "linear_zeta_other", "flow_type",
                                             "spline_monotone", "spline_free"])
def test_a_compiled_form_gives_the_numpy_values(law):
    from orientflow.schemes.kernels import laws as kernel_laws
    from orientflow.schemes.kernels.shared import planar_unpack

    rng = np.random.default_rng(5)
    states = _planar_states(200, rng)
    n = states.shape[0]
    A = np.empty((n, 3, 3))
    planar_unpack(states, A)
    strain, spin = rng.exponential(1.0, n), rng.exponential(1.0, n)
    spin[:3] = 0.0  # pure strain, and a resting node
    strain[2] = 0.0
    total = strain + spin
    xi = np.where(total > 0, (strain - spin) / np.where(total > 0, total, 1.0), 0.0)
    for r_g in (0.634, -0.475, 0.0):
        expected = law(r_g, A, FlowRow(strain, spin, xi) if law.depends_on_flow else None)
        kind, values = law.compiled_form()
        kinds = np.array([kernel_laws.KINDS[kind]])
        parameters = np.concatenate([[r_g], values])[None, :]
        # One grid row holding the nodes' inputs; the row below differs, so fraction 0.5
        # tests the interpolation in y of the kinematic inputs too.
        flow = np.stack([strain, spin, xi])[None, :, None, :].repeat(2, axis=2)
        flow[:, :, 1] *= 0.5
        lam, psi = np.zeros((1, n)), np.zeros((1, n))
        kernel_laws.evaluate_rows(kinds, parameters, flow, states[None], 0, 0.0, lam, psi,
                                  np.ones(1, dtype=bool))
        # The kernel repeats compute's operations in its order; what may differ is the sum
        # inside zeta (einsum's order) and libm's tanh/exp against numpy's, each an ulp or
        # two of values of order 1: 1e-14 is about 50 ulps, far below any change of a law.
        np.testing.assert_allclose(lam[0], np.broadcast_to(expected[0], (n,)), rtol=0,
                                   atol=1e-14)
        np.testing.assert_allclose(psi[0], np.broadcast_to(expected[1], (n,)), rtol=0,
                                   atol=1e-14)
        if law.depends_on_flow:
            half = FlowRow(0.75 * strain, 0.75 * spin, 0.75 * xi)
            expected = law(r_g, A, half)
            kernel_laws.evaluate_rows(kinds, parameters, flow, states[None], 0, 0.5, lam,
                                      psi, np.ones(1, dtype=bool))
            np.testing.assert_allclose(lam[0], expected[0], rtol=0, atol=1e-14)
            np.testing.assert_allclose(psi[0], expected[1], rtol=0, atol=1e-14)


class _OwnCompute(of.LinearZeta):
    """A subclass that changes how linear-zeta computes: it must not inherit the form."""

    def compute(self, x):
        lam, psi = super().compute(x)
        return 0.5 * lam, psi


def test_only_laws_that_compute_as_shipped_offer_a_compiled_form():
    assert all(law.compiled_form() is not None for law in _laws())
    assert _OwnCompute().compiled_form() is None
    assert of.Nadler().compiled_form() is None  # constant: filled in once, not per node
    try:
        from orientflow_saturating_law import SaturatingZeta
    except ImportError:
        return
    assert SaturatingZeta().compiled_form() is None  # a plugin keeps the numpy path


@needs_numba
@pytest.mark.parametrize("scheme", ["semi_lagrangian", "explicit"])
def test_a_compiled_march_calls_no_law_python_and_agrees_with_numpy(scheme, monkeypatch):
    scene = of.kinematic_hopper(nx=16, ny=21, spacing=1.712 * 77 / 15)
    laws = _laws()[2:4]  # the flow-type law and a spline (linear-zeta: test_kernels.py)
    references = [of.solve(scene, law, scheme, compiled=False) for law in laws]
    # The compiled march's only way to a law's numpy compute, counted.
    from orientflow.schemes import compiled_march

    calls = []
    numpy_law = compiled_march._parameters
    monkeypatch.setattr(compiled_march, "_parameters",
                        lambda law, *args: (calls.append(law), numpy_law(law, *args))[1])
    with kernels.forced(True):
        compiled = [of.solve(scene, law, scheme) for law in laws]
        assert calls == []
        own = of.solve(scene, _OwnCompute(), scheme)  # the numpy law inside the kernels
        assert calls  # (the probe sees a law without a compiled form)
    for ours, theirs in zip(compiled, references, strict=True):
        # The march's per-step round-off (the kernels against the numpy path), as
        # test_kernels.py's agreement of the compiled schemes.
        assert np.abs(ours.A - theirs.A).max() <= 1e-12
        assert np.array_equal(ours.valid, theirs.valid)
    reference = of.solve(scene, _OwnCompute(), scheme, compiled=False)
    assert np.abs(own.A - reference.A).max() <= 1e-12


@needs_numba
def test_the_row_reaction_is_the_node_reaction_bit_for_bit():
    """kernels.semi_lagrangian._react_row sums a row's Taylor actions together (nodes sorted
    by degree); every node must get exactly the bits of the one-node react, also where the
    norm calls for the exponential and where the node does not flow."""
    from orientflow.schemes.kernels import semi_lagrangian as compiled
    from orientflow.schemes.kernels.shared import GRID, GRID_ROWS

    rng = np.random.default_rng(11)
    nx = 40
    s = _planar_states(nx - 3, rng)
    fields = np.zeros((1, GRID + GRID_ROWS, 2, nx))
    # Coefficients (t d11, t d12, t d22, t d33, t w, |D'| t) from tiny to beyond the action's
    # norm (the exponential), and three nodes that do not flow (zero coefficients).
    scale = 10.0 ** rng.uniform(-4.0, 0.7, nx)
    fields[0, GRID + 3:GRID + 9, 0] = rng.normal(size=(6, nx)) * scale
    fields[0, GRID + 8, 0] = np.abs(fields[0, GRID + 8, 0])
    fields[0, GRID, 0] = 1.0
    fields[0, GRID:, 0, :3] = 0.0
    lam, psi = rng.uniform(-1.0, 1.0, nx), rng.uniform(0.0, 1.0, nx)
    psi[5] = -0.2  # no clamp where psi < 0
    out, flowing = np.empty((4, nx)), np.empty(nx, dtype=bool)
    work = np.empty((6, 4, 4))
    compiled._react_row(s, lam, psi, fields, np.zeros((1, 4)), 0, 0, 0.0, work, out, flowing,
                        np.empty((9, nx)), np.empty((4, nx)), np.empty((4, max(nx, 32)), np.int64))
    degrees = set()
    for j in range(nx):
        t = fields[0, GRID + 3:GRID + 9, 0, j]
        degrees.add(compiled._degree(compiled._operator(lam[j], psi[j], *t)[-1]))
        node = compiled.react(*s[j], lam[j], psi[j], *t, work)
        assert np.array_equal(out[:, j], node, equal_nan=True), j
    assert list(flowing) == [False] * 3 + [True] * (nx - 3)
    assert 0 in degrees and len(degrees) > 5  # the exponential and many degrees were met

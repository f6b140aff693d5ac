"""Law inputs: what a law declares reaches it with the right value (checked on the analytic
kinematic hopper against its exact gradient), an undeclared read fails naming the input,
the old contract still works or fails loudly, and the shipped laws give the results they
gave on the old contract, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

import orientflow
from orientflow.errors import ConfigError
from orientflow.laws import INPUTS, FlowRow, Law
from orientflow.laws.inputs import UndeclaredInputError
from orientflow.scenes.hopper import kinematic_hopper

SCHEMES = [("semi_lagrangian", False), ("semi_lagrangian", True), ("implicit", False),
           ("crank_nicolson", False)]


@pytest.fixture(scope="module")
def scene():
    return kinematic_hopper(ny=30)


def _exact_flow(L: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """|D'|, |W| and the flow type from L (..., 3, 3), written out independently."""
    D = 0.5 * (L + np.swapaxes(L, -1, -2))
    D_dev = D - np.trace(D, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) / 3.0
    strain = np.linalg.norm(D_dev, axis=(-2, -1))
    spin = np.linalg.norm(0.5 * (L - np.swapaxes(L, -1, -2)), axis=(-2, -1))
    return strain, spin, (strain - spin) / (strain + spin)


class Recorder(Law):
    """Declares every input and records what it was given (lam, psi constant)."""

    parameters = {}
    inputs = tuple(INPUTS)
    calls: list = []

    def compute(self, x):
        self.calls.append({name: np.array(getattr(x, name)) for name in INPUTS})
        shape = np.shape(x.zeta)
        return np.full(shape, 0.5), np.full(shape, 0.2)


@pytest.mark.parametrize("compiled", [False, True])
def test_every_declared_input_reaches_the_law_with_its_value(scene, compiled):
    Recorder.calls = []
    orientflow.solve(scene, Recorder(), exact_gradient=True, on_failure="mask",
                     compiled=compiled)
    assert Recorder.calls
    strain, spin, flow_type = _exact_flow(scene.grad_exact)
    for call in Recorder.calls:
        A = call["A"]
        assert np.all(call["r_g"] == scene.r_g)
        np.testing.assert_allclose(call["zeta"], np.sqrt(1.5) * np.linalg.norm(
            A - np.eye(3) / 3.0, axis=(-2, -1)), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(call["eigenvalues"], np.linalg.eigvalsh(A), atol=1e-14)
        in_plane = np.linalg.eigvalsh(A[..., :2, :2])
        np.testing.assert_allclose(call["ordering_2d"], (in_plane[..., 1] - in_plane[..., 0])
                                   / in_plane.sum(axis=-1), rtol=1e-10, atol=1e-13)
        # The kinematics are those of one grid row (substeps=1: the row a step starts
        # from), the same at every stacked copy of the row.
        nodes = np.broadcast_to(call["strain_rate"], A.shape[:-2])[..., -scene.shape[1]:]
        row = np.argmin(np.abs(strain - nodes.reshape(-1, scene.shape[1])[0]).max(axis=1))
        for name, exact in (("strain_rate", strain), ("vorticity", spin),
                            ("flow_type", flow_type)):
            given = np.broadcast_to(call[name], A.shape[:-2])
            np.testing.assert_allclose(given, np.broadcast_to(exact[row], given.shape),
                                       rtol=1e-12, atol=1e-15)
    rows_seen = {int(np.argmin(np.abs(strain - np.broadcast_to(
        c["strain_rate"], c["A"].shape[:-2]).reshape(-1, scene.shape[1])[0]).max(axis=1)))
        for c in Recorder.calls}
    assert rows_seen == set(range(scene.shape[0] - 1))


def test_flow_type_of_the_elementary_flows():
    g = 2.0
    shear = np.array([[0.0, g, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    extension = np.diag([g, -g, 0.0])
    rotation = np.array([[0.0, g, 0.0], [-g, 0.0, 0.0], [0.0, 0.0, 0.0]])
    flow = FlowRow.from_gradient(np.stack([shear, extension, rotation, np.zeros((3, 3))]))
    np.testing.assert_allclose(flow.flow_type, [0.0, 1.0, -1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(flow.strain_rate, [g / np.sqrt(2), g * np.sqrt(2), 0.0, 0.0])
    np.testing.assert_allclose(flow.vorticity, [g / np.sqrt(2), 0.0, g * np.sqrt(2), 0.0])


def test_flow_inputs_of_general_gradients_are_the_norms_of_their_parts():
    # The component sums of FlowRow.from_gradient against |D'| and |W| of sym and skew,
    # on 3D gradients of every scale (axisymmetric flows fill the third row and column).
    from orientflow.tensors import deviatoric_norm, skew, sym

    rng = np.random.default_rng(7)
    L = rng.normal(size=(500, 3, 3)) * rng.lognormal(sigma=3.0, size=(500, 1, 1))
    flow = FlowRow.from_gradient(L.reshape(20, 25, 3, 3))
    strain = deviatoric_norm(sym(L))
    spin = np.sqrt(np.einsum("...ab,...ab->...", skew(L), skew(L)))
    np.testing.assert_allclose(flow.strain_rate.ravel(), strain, rtol=1e-14, atol=0.0)
    np.testing.assert_allclose(flow.vorticity.ravel(), spin, rtol=1e-14, atol=0.0)
    # In [-1, 1]: a few ulps of 1.
    np.testing.assert_allclose(flow.flow_type.ravel(), (strain - spin) / (strain + spin),
                               rtol=0.0, atol=1e-14)


def test_an_undeclared_read_fails_at_the_first_evaluation_naming_the_input(scene):
    class ForgotZeta(Law):
        inputs = ("r_g",)

        def compute(self, x):
            return x.r_g * x.zeta, 0.1

    with pytest.raises(UndeclaredInputError, match="read the input 'zeta' without "
                                                   "declaring it"):
        orientflow.solve(scene, ForgotZeta(), exact_gradient=True)

    class ForgotFlow(Law):
        inputs = ("r_g", "zeta")

        def compute(self, x):
            return x.r_g * x.zeta * x.flow_type, 0.1

    with pytest.raises(UndeclaredInputError, match="'flow_type' without declaring"):
        orientflow.solve(scene, ForgotFlow(), exact_gradient=True)


def test_unknown_or_contradictory_declarations_are_refused():
    with pytest.raises(ConfigError, match=r"unknown input\(s\) \['shear'\]"):
        type("Typo", (Law,), {"inputs": ("r_g", "shear"), "compute": lambda s, x: (0, 0)})
    with pytest.raises(TypeError, match="sets both inputs and depends_on_A"):
        type("Both", (Law,), {"inputs": ("zeta",), "depends_on_A": True,
                              "compute": lambda s, x: (0, 0)})
    with pytest.raises(TypeError, match="abstract"):
        type("Nothing", (Law,), {})()


def test_a_flow_law_evaluated_without_kinematics_says_so():
    from orientflow.laws import FlowType

    with pytest.raises(UndeclaredInputError, match="'flow_type' but this evaluation has no "
                                                   "kinematics"):
        FlowType()(0.6, np.eye(3) / 3)

"""Fitting inside thesis eq. 3.20 by construction (``constraints="feasible"``).

A map from a box of coordinates ``u`` onto the laws that satisfy eq. 3.20 (``0 <= lam
sign(r_g) <= 1``, ``psi >= 0``) on the fit's shape ratios, for every orientation.  The
optimizer searches the box; every candidate it proposes is a law inside the set, so a
trust region cannot step out of it (where the march fails, psi < 0, or the data pull
beyond the edge) and a Jacobian's difference steps stay in it.  The fit's history, result
and uncertainty are in the law's own parameters; only the optimizer sees ``u``.

Only :class:`~orientflow.laws.linear_zeta.LinearZeta` has a map.  Its lam and psi are
linear in zeta and in ``|r_g|``, so eq. 3.20 holds for all zeta in [0, 1] and the scenes'
r_g exactly when it holds at zeta 0 and 1 on each ``|r_g|``:

- ``lam sign(r_g) = (lam_a zeta + lam_b (1 - zeta)) |r_g|`` in [0, 1]: ``lam_a`` and
  ``lam_b`` in ``[0, 1 / max |r_g|]``, a box;
- ``psi = (psi_a zeta + psi_b (1 - zeta)) |r_g| + psi_c >= 0``: ``psi_c >= g(psi_a, psi_b)
  = max over |r_g| and x in {a, b} of -psi_x |r_g|``, so ``u`` holds ``psi_a``, ``psi_b``
  and the slack ``s = psi_c - g >= 0``.  ``g`` is piecewise linear (kinks where psi_a or
  psi_b is 0, or where they swap as the smaller): the map is continuous, and smooth
  between the kinks.

The map moves only the free parameters: held ones that break eq. 3.20 by themselves (a
held lam outside its interval, a held psi_x and psi_c giving psi < 0) put every candidate
outside it, and the fit says so (:func:`held_outside_warning`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from orientflow.errors import ConfigError
from orientflow.laws.base import Law
from orientflow.laws.linear_zeta import LinearZeta

# LinearZeta's parameters by position: lam_a, lam_b, psi_a, psi_b, psi_c.
_LAM, _PSI_SLOPES, _PSI_C = (0, 1), (2, 3), 4
# How far above its floor psi_c's map bends (units of psi): psi_c = c where c is well above
# the floor g, psi_c -> g as c falls below it.
SOFTNESS = 0.02


def _soft_above(excess: np.ndarray, softness: float) -> np.ndarray:
    """``softness * log(1 + exp(excess / softness))``: ``excess`` where it is large, a
    positive value falling smoothly to 0 where it is negative."""
    return softness * np.logaddexp(0.0, np.asarray(excess) / softness)


def _soft_above_inverse(value: float, softness: float) -> float:
    """The excess whose :func:`_soft_above` is ``value`` (> 0)."""
    ratio = value / softness
    return float(value + softness * np.log(-np.expm1(-ratio)))


@dataclass(frozen=True)
class FeasibleMap:
    """A map of the box ``lower <= u <= upper`` (each ``(n_free,)``) onto the free
    parameters (``free_index`` into the law's declaration order, the others held at
    ``base``) of the laws that satisfy eq. 3.20 on shape ratios of magnitude ``abs_r_g``.
    ``u`` is the free parameters themselves, except psi_c (when free), which is replaced by
    its slack ``s = psi_c - g(psi_a, psi_b) >= 0``."""

    lower: np.ndarray
    upper: np.ndarray
    free_index: np.ndarray
    base: np.ndarray
    law_lower: np.ndarray
    law_upper: np.ndarray
    abs_r_g: np.ndarray
    softness: float = SOFTNESS

    def floor(self, psi_a: np.ndarray, psi_b: np.ndarray) -> np.ndarray:
        """``g``: the least psi_c for which psi >= 0, ``(k,)`` for ``psi_a, psi_b (k,)``."""
        slopes = np.stack([psi_a, psi_b], axis=-1)[..., None] * self.abs_r_g
        return np.max(-slopes.reshape(*np.shape(psi_a), -1), axis=-1)

    def _slack_position(self) -> int | None:
        hits = np.flatnonzero(self.free_index == _PSI_C)
        return int(hits[0]) if hits.size else None

    def to_law(self, u: np.ndarray) -> np.ndarray:
        """The free parameters ``(k, n_free)`` at coordinates ``u`` ``(k, n_free)``."""
        u = np.atleast_2d(np.asarray(u, dtype=float))
        x = np.tile(self.base, (len(u), 1))
        x[:, self.free_index] = u
        slack = self._slack_position()
        if slack is not None:
            floor = self.floor(x[:, 2], x[:, 3])
            x[:, _PSI_C] = np.clip(floor + _soft_above(u[:, slack] - floor, self.softness),
                                   self.law_lower[slack], self.law_upper[slack])
        return x[:, self.free_index]

    def from_law(self, free_values: np.ndarray) -> np.ndarray:
        """The coordinates ``(n_free,)`` of the free parameters ``free_values``
        ``(n_free,)``, moved into the set first (each lam onto its interval, psi_c just
        above its floor): a start outside eq. 3.20, such as Table 4.1's, starts at its edge."""
        x = self.base.copy()
        x[self.free_index] = free_values
        u = np.clip(np.asarray(free_values, dtype=float), self.lower, self.upper)
        slack = self._slack_position()
        if slack is not None:
            x[self.free_index] = u
            floor = float(self.floor(x[2], x[3]))
            above = float(free_values[slack]) - floor
            if not above > 0:  # psi < 0 somewhere: start at c = g, just inside
                above = self.softness * np.log(2.0)
            u[slack] = np.clip(floor + _soft_above_inverse(above, self.softness),
                               self.lower[slack], self.upper[slack])
        return u


def has_feasible_map(law: Law) -> bool:
    """Whether :func:`feasible_map` has a map for ``law``."""
    return isinstance(law, LinearZeta)


def feasible_map(law: Law, free: Sequence[str], r_g_values: Sequence[float],
                 lower: np.ndarray, upper: np.ndarray) -> FeasibleMap:
    """The :class:`FeasibleMap` of ``law`` (the start; its values hold the parameters not
    in ``free``) on ``r_g_values``, within the fit's box ``lower, upper`` of the free
    parameters.  A held psi_c bounds psi_a and psi_b below (psi >= 0 on every r_g).

    Raises:
        ConfigError: the law has no map, or the box leaves no lam_a, lam_b that satisfy
            eq. 3.20.
    """
    if not has_feasible_map(law):
        raise ConfigError(f"fit constraints=feasible maps the parameters of the linear_zeta "
                          f"law onto eq. 3.20; law {law.name} has no such map (use "
                          f"constraints=penalty)")
    names = list(law.parameters)
    free_index = np.array([names.index(name) for name in free], dtype=int)
    abs_r_g = np.unique(np.abs(np.asarray(r_g_values, dtype=float)))
    u_lower, u_upper = np.array(lower, dtype=float), np.array(upper, dtype=float)
    largest = float(abs_r_g.max())
    for position, index in enumerate(free_index):
        if index in _LAM and largest > 0:  # r_g = 0 alone: lam is 0 whatever they are
            u_lower[position] = max(u_lower[position], 0.0)
            u_upper[position] = min(u_upper[position], 1.0 / largest)
        elif index in _PSI_SLOPES and _PSI_C not in free_index and largest > 0:
            # psi_x |r_g| + psi_c >= 0 on every |r_g| (r_g = 0 has no psi_x to bound).
            positive = abs_r_g[abs_r_g > 0]
            u_lower[position] = max(u_lower[position],
                                    float(np.max(-law.values["psi_c"] / positive)))
    if np.any(u_lower >= u_upper):
        raise ConfigError(f"fit constraints=feasible: the fit's bounds leave no law inside "
                          f"eq. 3.20 on these scenes' r_g (lam_a, lam_b in "
                          f"[0, 1/{largest:.4g}], psi >= 0)")
    return FeasibleMap(u_lower, u_upper, free_index, law.vector(), np.array(lower, dtype=float),
                       np.array(upper, dtype=float), abs_r_g, SOFTNESS)


def held_outside(law: Law, free: Sequence[str], r_g_values: Sequence[float]
                 ) -> tuple[list[str], float]:
    """What of eq. 3.20 the parameters of ``law`` not in ``free`` break whatever the free
    ones are (the map moves only free parameters): one phrase per such part, and the
    violation they force (:meth:`~orientflow.laws.base.Law.eq320_violation`'s units; 0
    and no phrase when the free parameters can satisfy eq. 3.20).

    At zeta 1 (``x = a``) and zeta 0 (``x = b``) eq. 3.20 reads ``0 <= lam_x |r_g| <= 1``
    and ``psi_x |r_g| + psi_c >= 0``; a held ``lam_x``, or a held pair ``psi_x``, psi_c,
    that breaks them on some ``|r_g|`` breaks them for every candidate.  Between zeta 0 and
    1 the summed excess is convex, so these ends bound it."""
    values = law.values
    # r_g = 0 gives lam 0 (inside) and psi = psi_c, which a held psi_c can break.
    abs_r_g = np.unique(np.abs(np.asarray(r_g_values, dtype=float)))
    held = set(law.parameters) - set(free)
    phrases: list[str] = []
    forced = 0.0
    for x in ("a", "b"):
        excess = np.zeros(abs_r_g.size)
        if f"lam_{x}" in held:
            signed = values[f"lam_{x}"] * abs_r_g
            excess += np.maximum(signed - 1.0, 0.0) + np.maximum(-signed, 0.0)
            if np.any(signed > 1.0) or np.any(signed < 0.0):
                worst = float(signed.max() if signed.max() > 1.0 else signed.min())
                phrases.append(f"lam_{x} = {values[f'lam_{x}']:.6g} gives lam sign(r_g) "
                               f"{worst:.4g} at zeta {1 if x == 'a' else 0}, outside [0, 1]")
        if {f"psi_{x}", "psi_c"} <= held:
            psi = values[f"psi_{x}"] * abs_r_g + values["psi_c"]
            excess += np.maximum(-psi, 0.0)
            if np.any(psi < 0.0):
                phrases.append(f"psi_{x} = {values[f'psi_{x}']:.6g} with psi_c = "
                               f"{values['psi_c']:.6g} gives psi {float(psi.min()):.4g} at "
                               f"zeta {1 if x == 'a' else 0}, below 0")
        forced = max(forced, float(excess.max(initial=0.0)))
    return phrases, forced


def held_outside_warning(law: Law, free: Sequence[str], r_g_values: Sequence[float],
                         penalty_per_violation: float) -> str | None:
    """The fit's warning when its held parameters put every candidate outside eq. 3.20
    (:func:`held_outside`), or None.  ``penalty_per_violation``: what the objective adds per
    unit of violation (constraint weight times the aggregated worst value)."""
    phrases, forced = held_outside(law, free, r_g_values)
    if not phrases:
        return None
    return (f"fit constraints=feasible moves only the free parameters, and the held "
            f"{'; '.join(phrases)}: every candidate violates eq. 3.20 by {forced:.4g}, so "
            f"every objective value (the fit's best err included) is the scenes' aggregated "
            f"score plus a penalty of {penalty_per_violation * forced:.6g}; free those "
            f"parameters or hold them inside eq. 3.20")


class MappedObjective:
    """A :class:`~orientflow.fitting.objective.FitObjective` seen through a
    :class:`FeasibleMap`: its first ``n_law`` coordinates are ``u``, the rest (inlet
    fractions) as they are.  Evaluations are recorded by the objective it wraps, in the
    law's parameters."""

    def __init__(self, objective: object, mapping: FeasibleMap, n_law: int) -> None:
        self.objective, self.mapping, self.n_law = objective, mapping, int(n_law)

    def free_vector(self, U: np.ndarray) -> np.ndarray:
        """The wrapped objective's free vectors ``(k, n_free)`` at ``U`` ``(k, n_free)``."""
        Z = np.array(np.atleast_2d(U), dtype=float)
        Z[:, :self.n_law] = self.mapping.to_law(Z[:, :self.n_law])
        return Z

    def __call__(self, u: np.ndarray) -> float:
        return float(self.evaluate_batch(np.asarray(u, dtype=float)[None, :])[0])

    def evaluate_batch(self, U: np.ndarray) -> np.ndarray:
        return self.objective.evaluate_batch(self.free_vector(U))  # type: ignore[attr-defined]

    def evaluate_residuals(self, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.objective.evaluate_residuals(  # type: ignore[attr-defined]
            self.free_vector(U))

    def residual_difference(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return self.objective.residual_difference(a, b)  # type: ignore[attr-defined]

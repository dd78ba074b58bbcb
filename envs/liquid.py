"""Where the liquid is: particle positions -> fractions in the glass, in the cup, outside.

A particle is *in* a container when, expressed in the container body's frame (origin at
the centre of its bottom face, +z along its axis), it lies within the inner radius and
between the floor and the rim. The cup comes first: a particle inside the cup's volume is
in the cup wherever the cup is, even when the cup stands in the glass; a particle is in
the glass only when it is inside the glass and not inside the cup. So a full cup set in
(or dropped into) the glass has poured nothing.

Every particle in neither container is *outside*: in flight, resting on a rim or on the
cup's outside, on the table or the floor. Of those, the ones below the glass rim's height
in the world are *spilled* (landed, or falling past the glass: they cannot reach the
glass any more); the rest are above the rim (poured and still falling, or stuck on the
held cup).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Fractions", "fractions_of", "inside_container", "liquid_fractions", "liquid_masks"]


@dataclass(frozen=True)
class Fractions:
    """Fractions of the particles, each in [0, 1].

    ``in_glass + in_container + outside == 1``; ``spilled`` is the part of ``outside``
    below the glass rim's height.
    """

    in_glass: float
    in_container: float
    spilled: float
    #: In neither container (in flight, on a rim, on the cup's outside, on the table).
    outside: float = 0.0

    @property
    def above_rim(self) -> float:
        """Outside both containers and above the glass rim's height: in flight, or resting on
        a rim or on the held cup."""
        return max(0.0, self.outside - self.spilled)

    @property
    def left_cup(self) -> float:
        """No longer in the cup (in the glass or outside)."""
        return 1.0 - self.in_container


def inside_container(
    points: np.ndarray,
    body_pos: np.ndarray,
    body_mat: np.ndarray,
    inner_radius: float,
    height: float,
) -> np.ndarray:
    """Mask (N,) of the points (N, 3) inside an open cylinder body.

    Args:
        body_pos: (3,) world position of the body's bottom centre, m.
        body_mat: (3, 3) world rotation of the body.
        inner_radius, height: the inner radius and the rim height, m.
    """
    local = (np.asarray(points) - body_pos) @ np.asarray(body_mat)  # rows: R^T (p - x)
    rho = np.hypot(local[:, 0], local[:, 1])
    return (rho < inner_radius) & (local[:, 2] > 0.0) & (local[:, 2] < height)


def liquid_masks(
    points: np.ndarray,
    cup_pos: np.ndarray,
    cup_mat: np.ndarray,
    glass_pos: np.ndarray,
    glass_mat: np.ndarray,
    cup_inner_radius: float,
    cup_height: float,
    glass_inner_radius: float,
    glass_height: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Masks (N,) of the particles (N, 3): in the cup, in the glass, outside, spilled."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0:
        raise ValueError("liquid_fractions needs at least one particle")
    in_cup = inside_container(points, cup_pos, cup_mat, cup_inner_radius, cup_height)
    in_glass = inside_container(points, glass_pos, glass_mat, glass_inner_radius, glass_height) & ~in_cup
    outside = ~in_glass & ~in_cup
    rim_z = glass_pos[2] + np.asarray(glass_mat)[2, 2] * glass_height
    spilled = outside & (points[:, 2] < rim_z)
    return in_cup, in_glass, outside, spilled


def fractions_of(masks: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]) -> Fractions:
    """The :class:`Fractions` of the masks of :func:`liquid_masks`."""
    in_cup, in_glass, outside, spilled = masks
    n = len(in_cup)
    return Fractions(
        in_glass=float(in_glass.sum()) / n,
        in_container=float(in_cup.sum()) / n,
        spilled=float(spilled.sum()) / n,
        outside=float(outside.sum()) / n,
    )


def liquid_fractions(*args, **kwargs) -> Fractions:
    """Fractions of the particles (N, 3) in the glass, in the cup, outside and spilled
    (the arguments of :func:`liquid_masks`)."""
    return fractions_of(liquid_masks(*args, **kwargs))

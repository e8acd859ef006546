"""The one object type every tool shares: a watertight mesh in metres plus what the world needs.

Conventions (the object frame):
- metres; +Z is the object's natural "up" (a bottle standing, a bowl open side up, a hammer
  lying flat on the table as it rests);
- the origin is the mesh's centre of mass (uniform density), so PyBullet bodies built from it
  need no inertial offset;
- the mesh is watertight, with consistent outward normals.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

CATEGORIES: tuple[str, ...] = ("apple", "bottle", "bowl", "box", "can", "hammer")


@dataclass(frozen=True)
class ObjectModel:
    """One graspable object.

    Attributes:
        category: one of ``CATEGORIES``.
        name: unique id within its source, e.g. ``"bottle-0007"`` or the file stem.
        label: a short noun phrase a person would use, e.g. ``"pringles can"``, ``"wooden block"``,
            ``"claw hammer"``, ``"bottle"``.
        mesh: watertight triangle mesh, metres, object frame (see module docstring).
        color_name: colour words for prompts, e.g. ``"navy blue"``.
        rgba: (4,) float colour in [0, 1] used for rendering.
        material: ``"plastic" | "glass" | "metal" | "wood" | "cardboard" | "organic" | "ceramic"``.
        density: kg/m^3 (mass = density * mesh volume; keep masses about 0.05-1 kg).
        friction: lateral friction coefficient, 0.4-0.8 by material.
        source: where it came from: ``"procedural:<category>:<seed>"`` or a file path.
        parts: optional convex pieces (each a watertight trimesh, same frame) for collision; empty
            means the world decomposes the mesh itself.
    """

    category: str
    name: str
    label: str
    mesh: trimesh.Trimesh
    color_name: str
    rgba: tuple[float, float, float, float]
    material: str
    density: float
    friction: float
    source: str
    parts: tuple[trimesh.Trimesh, ...] = field(default=())

    @property
    def mass(self) -> float:
        """Mass in kg from the mesh volume and the density."""
        return float(abs(self.mesh.volume) * self.density)

    @property
    def extents(self) -> np.ndarray:
        """(3,) float axis-aligned size in metres in the object frame."""
        return np.asarray(self.mesh.extents, dtype=float)

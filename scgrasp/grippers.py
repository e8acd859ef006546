"""Parallel-jaw grippers and the project's one grasp convention.

Grasp frame (every service, every message):
- origin: the tool centre point (TCP), midway between the two finger pads, where the object's
  grasped part should sit;
- +Z: the approach direction, from the palm towards the fingertips;
- +X: the closing direction, the line along which the fingers move;
- +Y = Z x X.
The gripper's base (its mounting flange / hand link) lies ``tcp_offset`` metres behind the TCP,
along -Z. ``width`` is the opening between the pads in metres, never above ``max_width``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in the grasp frame: centre (3,) and full size (3,), metres."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]


@dataclass(frozen=True)
class GripperSpec:
    """Geometry of a parallel-jaw gripper in the grasp frame.

    Attributes:
        name: registry key.
        max_width: largest opening between the pads, metres.
        tcp_offset: distance from the gripper base to the TCP along +Z, metres.
        finger_size: (3,) size of one finger's collision box (x thickness, y depth, z length).
        finger_tip_depth: how far the fingertips reach past the TCP along +Z, metres.
        palm_size: (3,) size of the palm box, which ends where the fingers start.
        hand_yaw: rotation about +Z from the grasp frame to the hand link's own frame, radians
            (the Panda's fingers slide along its hand link's y axis, so pi/2 there).
    """

    name: str
    max_width: float
    tcp_offset: float
    finger_size: tuple[float, float, float]
    finger_tip_depth: float
    palm_size: tuple[float, float, float]
    hand_yaw: float = 0.0

    def collision_boxes(self, width: float) -> list[Box]:
        """The palm and both fingers opened to ``width`` as boxes in the grasp frame."""
        fx, fy, fz = self.finger_size
        z_tip = self.finger_tip_depth
        z_mid = z_tip - fz / 2.0
        half = width / 2.0 + fx / 2.0
        px, py, pz = self.palm_size
        palm_z = z_tip - fz - pz / 2.0
        return [
            Box((half, 0.0, z_mid), (fx, fy, fz)),
            Box((-half, 0.0, z_mid), (fx, fy, fz)),
            Box((0.0, 0.0, palm_z), (px, py, pz)),
        ]

    def base_pose(self, grasp_pose: np.ndarray) -> np.ndarray:
        """(4, 4) pose of the gripper base for a (4, 4) grasp (TCP) pose, both in one frame."""
        offset = np.eye(4)
        offset[2, 3] = -self.tcp_offset
        return grasp_pose @ offset


# Franka Hand as modelled in pybullet_data's panda.urdf: pad gap 77.8 mm at full open (the
# URDF's 2 x 40 mm minus pad geometry), TCP at panda_grasptarget, 105 mm past panda_hand.
FRANKA = GripperSpec(
    name="franka",
    max_width=0.078,
    tcp_offset=0.105,
    finger_size=(0.02, 0.02, 0.050),
    finger_tip_depth=0.011,
    palm_size=(0.21, 0.065, 0.06),
    hand_yaw=np.pi / 2.0,
)

# Robotiq 2F-85 (the paper's gripper): 85 mm stroke, pads about 150 mm past the coupling.
ROBOTIQ_2F85 = GripperSpec(
    name="robotiq_2f85",
    max_width=0.085,
    tcp_offset=0.150,
    finger_size=(0.012, 0.022, 0.045),
    finger_tip_depth=0.012,
    palm_size=(0.08, 0.045, 0.09),
)

GRIPPERS: dict[str, GripperSpec] = {g.name: g for g in (FRANKA, ROBOTIQ_2F85)}


def get_gripper(name: str) -> GripperSpec:
    """The gripper called ``name``; KeyError naming the known ones otherwise."""
    try:
        return GRIPPERS[name]
    except KeyError as e:
        raise KeyError(f"unknown gripper {name!r}; known: {sorted(GRIPPERS)}") from e

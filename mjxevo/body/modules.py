"""Module catalogue (SPEC §1.1): kinds, slots, sizes, masses and attachment offsets.

All lengths in metres, masses in kg, in the module's local frame: +x away from the parent, +y left,
+z up when rotation = 0.
"""

from __future__ import annotations

import enum
import math


class ModuleType(enum.IntEnum):
    """Module kinds. The values are also the CPPN type indices (0 is "empty")."""

    CORE = 0
    BRICK = 1
    HINGE = 2


# Child slots (slot index -> name). The slot index is what `Body.finalize` orders ids by.
CORE_SLOTS = ("front", "right", "back", "left")
BRICK_SLOTS = ("front", "right", "left")
HINGE_SLOTS = ("attachment",)

SLOT_NAMES: dict[ModuleType, tuple[str, ...]] = {
    ModuleType.CORE: CORE_SLOTS,
    ModuleType.BRICK: BRICK_SLOTS,
    ModuleType.HINGE: HINGE_SLOTS,
}

# Yaw of each slot direction about the module's local z (front 0, left +pi/2, back pi, right -pi/2),
# as integer quarter turns, indexed by slot index.
SLOT_QUARTER_TURNS: dict[ModuleType, tuple[int, ...]] = {
    ModuleType.CORE: (0, 3, 2, 1),  # front, right, back, left
    ModuleType.BRICK: (0, 3, 1),  # front, right, left
    ModuleType.HINGE: (0,),
}

# Actor traversal order (joint/DoF order, SPEC §1.2), as slot indices.
ACTOR_SLOT_ORDER: dict[ModuleType, tuple[int, ...]] = {
    ModuleType.CORE: (0, 2, 3, 1),  # front, back, left, right
    ModuleType.BRICK: (0, 2, 1),  # front, left, right
    ModuleType.HINGE: (0,),
}

# Decoder slot visiting order with the integer turn k about the parent's `up` (SPEC §2.6),
# as (slot index, k).
DECODER_SLOT_ORDER: dict[ModuleType, tuple[tuple[int, int], ...]] = {
    ModuleType.CORE: ((0, 0), (3, 1), (2, 2), (1, 3)),  # front, left, back, right
    ModuleType.BRICK: ((0, 0), (2, 1), (1, 3)),  # front, left, right
    ModuleType.HINGE: ((0, 0),),
}

# --- geometry -------------------------------------------------------------------------------------
CORE_SIZE = (0.089, 0.089, 0.0603)
CORE_MASS = 0.250
CORE_CHILD_OFFSET = 0.0445

BRICK_SIZE = (0.06288625, 0.06288625, 0.0603)
BRICK_MASS = 0.030
BRICK_HALF = 0.031443125  # attachment -> centre, and centre -> child attachment

HINGE_FRAME_SIZE = (0.018, 0.053, 0.0165891)
HINGE_FRAME_OFFSET = 0.009  # attachment -> frame box centre
HINGE_FRAME_MASS = 0.011
HINGE_SERVO1_SIZE = (0.0583, 0.0512, 0.020)
HINGE_SERVO1_MASS = 0.058
HINGE_SERVO2_SIZE = (0.002, 0.053, 0.053)
HINGE_SERVO2_OFFSET = 0.03015  # servo origin -> servo2 centre
HINGE_SERVO2_MASS = 0.020
HINGE_SERVO_OFFSET = 0.052525  # attachment -> servo origin
HINGE_CHILD_OFFSET = 0.03115  # servo origin -> child attachment
HINGE_JOINT_OFFSET = 0.04525 / 2 + 0.0119  # attachment -> joint = 0.034525

HINGE_RANGE = 1.047197551
HINGE_EFFORT = 0.948013269
HINGE_VELOCITY = 6.338968228

# Actuator gains (SPEC §1.4): the code's kp = 1.0 (upstream revolve2 used 5.0), kv = 0.05.
ACTUATOR_KP = 1.0
ACTUATOR_KV = 0.05

ROTATION_ANGLES = (0.0, math.pi / 2)  # rotation index o -> roll angle about local +x

MAX_PARTS = 10  # counting the core (SPEC §2.6)

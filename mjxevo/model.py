"""Body -> physics model (SPEC §1.1-1.8): module frames, rigid bodies, inertials, AABB, MJCF.

Everything is first computed as plain numpy data in the *robot frame* (the core's frame: +x front,
+y left, +z up), then written as MJCF. The MJCF reproduces what the published URDF -> MuJoCo ->
dm_control pipeline compiled to (SPEC §1.3), not the pipeline itself.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from mjxevo.body import modules as cat
from mjxevo.body.modules import ModuleType
from mjxevo.body.tree import Body, rot_x, rot_z
from mjxevo.config import Physics, Semantics

_X = np.array([1.0, 0.0, 0.0])

ROOT_NAME = "origin"


# --- module frames ---------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class ModuleFrame:
    """A module's attachment point and orientation in the robot frame (SPEC §1.1)."""

    attachment: np.ndarray  # (3,)
    orientation: np.ndarray  # (3, 3), columns = the module's local axes


def module_frames(body: Body) -> list[ModuleFrame]:
    """Frames of all modules, indexed like `body.modules`.

    child orientation = parent_orientation · Rz(slot yaw) · Rx(child.rotation); for a hinge's child the
    parent frame is the servo frame, which (at joint angle 0) has the hinge's own orientation.
    """
    frames: list[ModuleFrame | None] = [None] * body.num_modules
    frames[0] = ModuleFrame(np.zeros(3), np.eye(3))
    for i in body.actor_order():  # pre-order: parents before children
        m = body.modules[i]
        f = frames[i]
        assert f is not None
        for slot, c in enumerate(m.children):
            if c < 0:
                continue
            child = body.modules[c]
            r_child = f.orientation @ rot_z(cat.SLOT_QUARTER_TURNS[m.type][slot]) @ rot_x(child.rotation)
            if m.type == ModuleType.CORE:
                attach = r_child @ (cat.CORE_CHILD_OFFSET * _X)
            elif m.type == ModuleType.BRICK:
                centre = f.attachment + f.orientation @ (cat.BRICK_HALF * _X)
                attach = centre + r_child @ (cat.BRICK_HALF * _X)
            else:
                servo = f.attachment + f.orientation @ (cat.HINGE_SERVO_OFFSET * _X)
                attach = servo + f.orientation @ (cat.HINGE_CHILD_OFFSET * _X)
            frames[c] = ModuleFrame(attach, r_child)
    assert all(fr is not None for fr in frames)
    return frames  # type: ignore[return-value]


# --- boxes and rigid bodies ------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Box:
    """A collision box in the robot frame.

    Attributes:
      size: full side lengths (3,).
      centre: (3,).
      rotation: (3, 3) box orientation.
      mass: the catalogue's specified mass (kg).
      module: index into `body.modules`.
      part: "core", "brick", "frame", "servo1" or "servo2".
    """

    size: np.ndarray
    centre: np.ndarray
    rotation: np.ndarray
    mass: float
    module: int
    part: str

    @property
    def name(self) -> str:
        return f"m{self.module}_{self.part}"


@dataclasses.dataclass(frozen=True)
class RigidBody:
    """One rigid body of the actor (SPEC §1.2).

    Attributes:
      boxes: its collision boxes (robot frame).
      parent: index of the parent rigid body, -1 for the root.
      hinge: module index of the hinge whose servo starts this body, -1 for the root.
      joint_position: the hinge joint in the robot frame (zero for the root); also the body origin.
      joint_orientation: (3, 3) the joint frame (identity for the root); the joint axis is its column 1.
    """

    boxes: tuple[Box, ...]
    parent: int
    hinge: int
    joint_position: np.ndarray
    joint_orientation: np.ndarray

    @property
    def joint_axis(self) -> np.ndarray:
        return self.joint_orientation[:, 1]


def _module_boxes(body: Body, i: int, frame: ModuleFrame) -> tuple[list[Box], list[Box]]:
    """(boxes staying in the parent rigid body, boxes of the module's own servo body)."""
    m = body.modules[i]
    r, a = frame.orientation, frame.attachment

    def box(size: tuple[float, ...], offset: float, mass: float, part: str) -> Box:
        return Box(np.array(size), a + r @ (offset * _X), r, mass, i, part)

    if m.type == ModuleType.CORE:
        return [Box(np.array(cat.CORE_SIZE), np.zeros(3), np.eye(3), cat.CORE_MASS, i, "core")], []
    if m.type == ModuleType.BRICK:
        return [box(cat.BRICK_SIZE, cat.BRICK_HALF, cat.BRICK_MASS, "brick")], []
    frame_box = box(cat.HINGE_FRAME_SIZE, cat.HINGE_FRAME_OFFSET, cat.HINGE_FRAME_MASS, "frame")
    servo1 = box(cat.HINGE_SERVO1_SIZE, cat.HINGE_SERVO_OFFSET, cat.HINGE_SERVO1_MASS, "servo1")
    servo2 = box(
        cat.HINGE_SERVO2_SIZE,
        cat.HINGE_SERVO_OFFSET + cat.HINGE_SERVO2_OFFSET,
        cat.HINGE_SERVO2_MASS,
        "servo2",
    )
    return [frame_box], [servo1, servo2]


def rigid_bodies(body: Body) -> list[RigidBody]:
    """Root first, then one body per hinge in DoF order (so rigid body k+1 carries DoF k)."""
    frames = module_frames(body)
    dofs = body.dof_modules
    owner = [0] * body.num_modules  # rigid body that the module's *own* parent-side boxes go to
    servo_body = {h: k + 1 for k, h in enumerate(dofs)}
    boxes: list[list[Box]] = [[] for _ in range(len(dofs) + 1)]
    parents = [-1] * (len(dofs) + 1)
    for i in body.actor_order():
        m = body.modules[i]
        if m.parent >= 0:
            p = body.modules[m.parent]
            owner[i] = servo_body[m.parent] if p.type == ModuleType.HINGE else owner[m.parent]
        stay, own = _module_boxes(body, i, frames[i])
        boxes[owner[i]].extend(stay)
        if m.type == ModuleType.HINGE:
            boxes[servo_body[i]].extend(own)
            parents[servo_body[i]] = owner[i]
    result = [RigidBody(tuple(boxes[0]), -1, -1, np.zeros(3), np.eye(3))]
    for k, h in enumerate(dofs):
        f = frames[h]
        joint = f.attachment + f.orientation @ (cat.HINGE_JOINT_OFFSET * _X)
        result.append(RigidBody(tuple(boxes[k + 1]), parents[k + 1], h, joint, f.orientation))
    return result


def all_boxes(body: Body) -> list[Box]:
    return [b for rb in rigid_bodies(body) for b in rb.boxes]


# --- bounding box and spawn height (SPEC §1.8) -----------------------------------------------------
_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)


def aabb(body: Body) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) over all collision-box corners in the robot frame, initialised with the origin."""
    lo, hi = np.zeros(3), np.zeros(3)
    for b in all_boxes(body):
        corners = b.centre + (_CORNERS * (b.size / 2)) @ b.rotation.T
        lo = np.minimum(lo, corners.min(axis=0))
        hi = np.maximum(hi, corners.max(axis=0))
    return lo, hi


def spawn_height(body: Body) -> float:
    """z0 = -z_min: the lowest corner touches the ground."""
    return float(-aabb(body)[0][2])


# --- inertials of non-root bodies (SPEC §1.3) -----------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Inertial:
    """Mass, COM and inertia tensor about the COM, in a rigid body's joint frame."""

    mass: float
    com: np.ndarray  # (3,)
    inertia: np.ndarray  # (3, 3)


def box_inertia(size: np.ndarray, mass: float) -> np.ndarray:
    a, b, c = np.asarray(size, dtype=float)
    return np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) * (mass / 12.0)


def inertial(rb: RigidBody) -> Inertial:
    """As the published URDF wrote it: specified masses, mass-weighted COM, box inertias rotated by the
    box orientation (correctly: SPEC row 17) plus a diagonal-only point-mass parallel-axis term."""
    rj, pj = rb.joint_orientation, rb.joint_position
    masses = np.array([b.mass for b in rb.boxes])
    centres = np.array([rj.T @ (b.centre - pj) for b in rb.boxes])
    mass = float(masses.sum())
    com = (masses[:, None] * centres).sum(axis=0) / mass
    inertia = np.zeros((3, 3))
    for b, c in zip(rb.boxes, centres):
        r = rj.T @ b.rotation
        inertia += r @ box_inertia(b.size, b.mass) @ r.T
        dx, dy, dz = c - com
        inertia += b.mass * np.diag([dy * dy + dz * dz, dx * dx + dz * dz, dx * dx + dy * dy])
    return Inertial(mass, com, inertia)


# --- MJCF ------------------------------------------------------------------------------------------
def _fmt(values: np.ndarray | tuple[float, ...] | list[float]) -> str:
    # repr round-trips float64 exactly; -0.0 is written as 0
    return " ".join(repr(float(v)) if v != 0 else "0" for v in np.asarray(values, dtype=float).ravel())


def _quat(r: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a rotation matrix; exact for the signed permutation matrices used here."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r, dtype=float).ravel())
    q[np.abs(q) < 1e-15] = 0.0
    return q


def yaw_quat(yaw_deg: float) -> np.ndarray:
    """(w, x, y, z) of a yaw about world z; 180 deg gives exactly (0, 0, 0, 1) (SPEC §1.8)."""
    deg = float(yaw_deg) % 360.0
    exact = {0.0: (1.0, 0.0, 0.0, 0.0), 180.0: (0.0, 0.0, 0.0, 1.0)}
    if deg in exact:
        return np.array(exact[deg], dtype=float)
    h = math.radians(deg) / 2
    return np.array([math.cos(h), 0.0, 0.0, math.sin(h)])


# Self-collision off: robot geoms have contype 2, conaffinity 1, the floor keeps the defaults (1, 1).
# Robot-robot: (2 & 1) | (2 & 1) = 0, no contact; robot-floor: (2 & 1) | (1 & 1) = 1, contact.
ROBOT_CONTYPE_NO_SELF = 2
ROBOT_CONAFFINITY_NO_SELF = 1


def option_xml(physics: Physics) -> str:
    o = physics
    return (
        f'  <option timestep="{o.timestep!r}" integrator="{o.integrator}" solver="{o.solver}" '
        f'iterations="{o.iterations}" ls_iterations="{o.ls_iterations}" tolerance="{o.tolerance!r}" '
        f'cone="{o.cone}" gravity="0 0 -9.81"/>'
    )


def header_xml(name: str, physics: Physics, inertiafromgeom: str) -> list[str]:
    """The opening of a robot or template MJCF: compiler, options, world with the floor."""
    return [
        f'<mujoco model="{name}">',
        f'  <compiler angle="radian" inertiafromgeom="{inertiafromgeom}"/>',
        option_xml(physics),
        "  <worldbody>",
        '    <geom name="floor" type="plane" size="10 10 1"/>',
    ]


def custom_xml(physics: Physics) -> list[str]:
    """MJX's contact caps as MJCF custom numerics (C MuJoCo ignores them)."""
    caps = [(n, getattr(physics, n)) for n in ("max_contact_points", "max_geom_pairs")]
    if all(v is None for _, v in caps):
        return []
    return ["  <custom>", *(f'    <numeric name="{n}" data="{v}"/>' for n, v in caps if v is not None), "  </custom>"]


def mjcf(body: Body, semantics: Semantics, physics: Physics) -> str:
    """The exact MJCF of a body for a semantics profile and physics settings.

    Names: root body "origin" with free joint "root"; servo bodies "servo<k>", joints "hinge<k>",
    actuators "pos<k>" (position, kp 1) and "vel<k>" (velocity, kv 0.05) by DoF index k; geoms
    "m<module index>_<part>"; the floor "floor". ctrl[2k] = position target, ctrl[2k+1] = 0.
    """
    rbs = rigid_bodies(body)
    dofs = body.dof_modules
    specified_root = semantics.root_mass == "specified"
    if semantics.root_mass not in ("density", "specified"):
        raise ValueError(f"unknown root_mass {semantics.root_mass!r}")
    if physics.self_collision:
        contact = 'contype="1" conaffinity="1"'
    else:
        contact = f'contype="{ROBOT_CONTYPE_NO_SELF}" conaffinity="{ROBOT_CONAFFINITY_NO_SELF}"'
    force = semantics.actuator_force_limit
    joint_force = "" if force is None else f' actuatorfrcrange="{_fmt([-force, force])}"'
    children: list[list[int]] = [[] for _ in rbs]
    for k, rb in enumerate(rbs[1:], start=1):
        children[rb.parent].append(k)  # ascending k = DoF order, so MuJoCo's body order = DoF order

    lines: list[str] = []

    def geoms(k: int, indent: str) -> None:
        rb = rbs[k]
        for b in rb.boxes:
            pos = rb.joint_orientation.T @ (b.centre - rb.joint_position)
            quat = _quat(rb.joint_orientation.T @ b.rotation)
            mass = f' mass="{_fmt([b.mass])}"' if (k == 0 and specified_root) else ""
            lines.append(
                f'{indent}<geom name="{b.name}" type="box" size="{_fmt(b.size / 2)}" pos="{_fmt(pos)}" '
                f'quat="{_fmt(quat)}"{mass} friction="0.7 0.1 0.1" {contact} condim="3"/>'
            )

    def emit(k: int, indent: str) -> None:
        rb = rbs[k]
        parent = rbs[rb.parent]
        pos = parent.joint_orientation.T @ (rb.joint_position - parent.joint_position)
        quat = _quat(parent.joint_orientation.T @ rb.joint_orientation)
        d = k - 1
        lines.append(f'{indent}<body name="servo{d}" pos="{_fmt(pos)}" quat="{_fmt(quat)}">')
        inn = inertial(rb)
        full = inn.inertia[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
        lines.append(
            f'{indent}  <inertial pos="{_fmt(inn.com)}" mass="{_fmt([inn.mass])}" fullinertia="{_fmt(full)}"/>'
        )
        lines.append(
            f'{indent}  <joint name="hinge{d}" type="hinge" axis="0 1 0" limited="true" '
            f'range="{_fmt([-cat.HINGE_RANGE, cat.HINGE_RANGE])}"{joint_force}/>'
        )
        geoms(k, indent + "  ")
        for c in children[k]:
            emit(c, indent + "  ")
        lines.append(f"{indent}</body>")

    lines += header_xml("robot", physics, "auto")
    lines.append(
        f'    <body name="{ROOT_NAME}" pos="0 0 {_fmt([spawn_height(body)])}" '
        f'quat="{_fmt(yaw_quat(semantics.initial_yaw_deg))}">'
    )
    lines.append('      <freejoint name="root"/>')
    geoms(0, "      ")
    for c in children[0]:
        emit(c, "      ")
    lines.append("    </body>")
    lines.append("  </worldbody>")
    if dofs:
        lines.append("  <actuator>")
        for d in range(len(dofs)):
            lines.append(f'    <position name="pos{d}" joint="hinge{d}" kp="{cat.ACTUATOR_KP!r}"/>')
            lines.append(f'    <velocity name="vel{d}" joint="hinge{d}" kv="{cat.ACTUATOR_KV!r}"/>')
        lines.append("  </actuator>")
    lines += custom_xml(physics)
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"

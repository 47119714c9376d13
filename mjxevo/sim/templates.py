"""Fixed-shape template models: robots of different bodies in one compiled MJX program (SPEC §10).

A template is a hinge tree (`hinge_trees`) with a fixed number of box-geom slots per rigid body. A robot
is placed into the smallest template that contains its hinge tree: its exact MJCF is compiled by C
MuJoCo (which yields every derived constant), and those arrays are scattered into the template's slots.
Unused slots are inert: bodies have zero mass and inertia, their hinge has armature 1 and no actuator
gain; geoms are tiny, sit inside a real box of their body, and have margin -1e3, so every contact
involving them has includemargin <= -1e3 and is never active (MJX sums the two margins).

Static flags (sameframe, simple, limited, contype/conaffinity, option flags) come from the template
alone, which is compiled with generic poses so that no flag depends on a robot's values.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence

import mujoco
import numpy as np

from mjxevo.body.modules import ACTUATOR_KP, ACTUATOR_KV, HINGE_RANGE
from mjxevo.body.tree import Body
from mjxevo.config import Physics, Semantics
from mjxevo.model import custom_xml, header_xml, mjcf
from mjxevo.sim import hinge_trees as ht

PAD_MARGIN = -1.0e3
PAD_HALF_SIZE = 1.0e-4
PAD_ARMATURE = 1.0


@dataclasses.dataclass(frozen=True)
class Template:
    """A template tree and its geom slots per node (pre-order)."""

    tree: ht.Tree
    geom_slots: tuple[int, ...]

    @property
    def num_hinges(self) -> int:
        return ht.num_hinges(self.tree)

    @property
    def num_geoms(self) -> int:
        return sum(self.geom_slots)

    @functools.cached_property
    def parents(self) -> list[int]:
        return ht.preorder_parents(self.tree)


# --- the library ----------------------------------------------------------------------------------
def _node_children(t: ht.Tree) -> list[int]:
    out: list[int] = []

    def visit(n: ht.Tree) -> None:
        out.append(len(n))
        for c in n:
            visit(c)

    visit(t)
    return out


def _node_bricks(t: ht.Tree) -> list[int]:
    """Bricks each node needs to carry its child hinges (a brick uses a slot and adds three)."""
    out: list[int] = []

    def visit(n: ht.Tree, base: int) -> None:
        out.append(max(0, math.ceil((len(n) - base) / 2)))
        for c in n:
            visit(c, ht.HINGE_SLOTS)

    visit(t, ht.CORE_SLOTS)
    return out


def max_boxes(t: ht.Tree, max_modules: int = ht.MAX_NON_CORE_MODULES) -> list[int]:
    """Most boxes any robot with hinge tree t can have on each rigid body (pre-order): its own boxes
    (core 1; servo 2), one frame box per child hinge, the bricks it needs, plus every brick the module
    budget leaves free."""
    free = max_modules - ht.num_hinges(t) - ht.min_bricks(t)
    return [
        (1 if k == 0 else 2) + c + b + free
        for k, (c, b) in enumerate(zip(_node_children(t), _node_bricks(t)))
    ]


def widen_slots(slots: list[int], tree: ht.Tree, boxes: Sequence[int], template_tree: ht.Tree) -> None:
    """Raise a template's geom `slots` (per pre-order node, in place) to hold `boxes` (per pre-order
    node of `tree`, which must embed in `template_tree`)."""
    for u, v in enumerate(ht.embedding(tree, template_tree)):
        slots[v] = max(slots[v], boxes[u])


def tiered_cover(trees: Sequence[ht.Tree], max_hinges: int, slack: float) -> list[ht.Tree]:
    """Greedy cover in which a tree of h hinges only joins templates of at most
    min(max_hinges, h + max(1, ceil(slack * h))) hinges, so padding per robot stays bounded."""

    def cap(t: ht.Tree) -> int:
        h = ht.num_hinges(t)
        return max(h, min(max_hinges, h + max(1, math.ceil(slack * h))))

    uncovered = sorted(set(trees), key=lambda t: (-ht.size(t), t))
    templates: list[ht.Tree] = []
    while uncovered:
        template, limit = uncovered[0], cap(uncovered[0])
        while True:
            best = None
            for t in uncovered:
                if ht.embeds(t, template):
                    continue
                merged = ht.supertree(template, t)
                lim = min(limit, cap(t))
                if ht.num_hinges(merged) > lim:
                    continue
                gained = sum(1 for u in uncovered if ht.embeds(u, merged) and ht.num_hinges(merged) <= cap(u))
                key = (ht.size(merged) - ht.size(template), -gained, merged)
                if best is None or key < best[0]:
                    best = (key, merged, lim)
            if best is None:
                break
            _, template, limit = best
        templates.append(template)
        uncovered = [u for u in uncovered if not (ht.embeds(u, template) and ht.num_hinges(template) <= cap(u))]
    return sorted(set(templates), key=lambda t: (ht.size(t), t))


def node_boxes(body: Body) -> tuple[ht.Tree, list[int], list[int]]:
    """(hinge tree, robot rigid body per pre-order node, boxes on each node's rigid body)."""
    from mjxevo.model import rigid_bodies

    tree, order = ht.hinge_tree(body)
    rbs = rigid_bodies(body)
    return tree, order, [len(rbs[0 if rb == -1 else rb + 1].boxes) for rb in order]


def _fits(tree: ht.Tree, boxes: Sequence[int], template: Template) -> bool:
    if not ht.embeds(tree, template.tree):
        return False
    return all(boxes[u] <= template.geom_slots[v] for u, v in enumerate(ht.embedding(tree, template.tree)))


@dataclasses.dataclass(frozen=True)
class TemplateLibrary:
    """Templates in lookup order: first the *tight* ones (geom slots from a deterministic sample of
    drifted random bodies), then the *wide* ones (the same trees with the worst-case slots over every
    brick placement), so that every body of <= 10 modules fits some template while typical bodies pay
    little geom padding. Each group is sorted by size."""

    templates: tuple[Template, ...]
    max_hinges: int
    slack: float
    num_tight: int = 0

    @staticmethod
    @functools.lru_cache(maxsize=8)
    def build(max_hinges: int = 12, slack: float = 0.34, sample_size: int = 3000, sample_seed: int = 0) -> TemplateLibrary:
        """Deterministic: the same arguments give the same library."""
        trees = ht.enumerate_hinge_trees()
        tpl_trees = tiered_cover(trees, max_hinges, slack)
        bare = [Template(t, ()) for t in tpl_trees]
        wide = {t: [1] * ht.size(t) for t in tpl_trees}
        for t in trees:  # worst case over the trees each template serves
            tpl = bare[_smallest(t, bare)].tree
            widen_slots(wide[tpl], t, max_boxes(t), tpl)
        tight = {t: [1] * ht.size(t) for t in tpl_trees}
        seen = set()
        for tree, boxes in _sample_boxes(sample_size, sample_seed):
            tpl = bare[_smallest(tree, bare)].tree
            seen.add(tpl)
            widen_slots(tight[tpl], tree, boxes, tpl)
        tight_t = [Template(t, tuple(tight[t])) for t in tpl_trees if t in seen and tight[t] != wide[t]]
        wide_t = [Template(t, tuple(wide[t])) for t in tpl_trees]
        return TemplateLibrary(tuple(tight_t + wide_t), max_hinges, slack, len(tight_t))

    def index(self, tree: ht.Tree, boxes: Sequence[int] | None = None) -> int:
        """The smallest template (fewest hinges, then geoms) that contains the tree and, given the
        boxes per pre-order node, has the geom slots for them."""
        return self.fitting(tree, boxes)[0]

    def fitting(self, tree: ht.Tree, boxes: Sequence[int] | None = None) -> list[int]:
        """Every template that holds the tree (and the boxes), smallest first (see `index`)."""
        keys = [
            self.size_key(i)
            for i, tpl in enumerate(self.templates)
            if (boxes is None and ht.embeds(tree, tpl.tree)) or (boxes is not None and _fits(tree, boxes, tpl))
        ]
        if not keys:
            raise ValueError(f"no template holds this body (hinge tree of {ht.num_hinges(tree)} hinges, boxes {list(boxes or [])})")
        return [i for *_, i in sorted(keys)]

    def size_key(self, i: int) -> tuple[int, int, int]:
        """Order of template size: hinges, then geoms, then index."""
        tpl = self.templates[i]
        return tpl.num_hinges, tpl.num_geoms, i

    def index_of(self, body: Body) -> int:
        tree, _, boxes = node_boxes(body)
        return self.index(tree, boxes)


def merge_groups(fits: Sequence[Sequence[int]], episodes: Sequence[int], merge_below: int, size_key,
                 rest_below: int = 1) -> list[int]:
    """Template per body such that few templates are used when groups are small.

    Every body starts in its smallest template (`fits[i][0]`; `fits[i]` lists the templates holding
    body i, smallest first). While some group has fewer than `merge_below` episodes, the smallest such
    group moves whole into the smallest template already in use that holds all its bodies; else, if
    fewer than `rest_below` of its bodies would stay, each body moves into the smallest template of
    a group of at least `merge_below` episodes that holds it, the others staying; else the group
    moves into the unused template that also takes the most episodes of other small groups. On a GPU
    a group is one sequential chain of physics steps, so at small batch sizes fewer, larger groups
    finish sooner despite the padding; `merge_below=0` keeps every body in its smallest template.
    The partial move: in a study-sized round one body of 87 that the 19-hinge template cannot hold
    kept the other 86 in a chain of their own. The bodies that stay must be few enough to leave the
    GPU (`Engine.cpu_below`), since a chain costs about as much for a few bodies as for many.
    """
    choice = [f[0] for f in fits]
    holds = [set(f) for f in fits]
    final: set[int] = set()
    while True:
        groups: dict[int, list[int]] = {}
        for i, t in enumerate(choice):
            groups.setdefault(t, []).append(i)
        size = {t: sum(episodes[i] for i in m) for t, m in groups.items()}
        small = sorted((size[t], size_key(t)) for t in groups if size[t] < merge_below and t not in final)
        if not small:
            return choice
        g = small[0][1][2]
        common = set.intersection(*(holds[i] for i in groups[g])) - {g}
        used = sorted((size_key(t) for t in common if t in groups))
        if used:
            for i in groups[g]:
                choice[i] = used[0][2]
            continue
        large = sorted(size_key(t) for t in groups if size[t] >= merge_below)
        into = {i: next((k[2] for k in large if k[2] in holds[i]), None) for i in groups[g]}
        if any(t is not None for t in into.values()) and sum(t is None for t in into.values()) < rest_below:
            for i, t in into.items():
                if t is not None:
                    choice[i] = t
            continue
        best = None
        for t in common:
            absorbed = [o for o in groups if o != g and size[o] < merge_below and all(t in holds[i] for i in groups[o])]
            gain = sum(size[o] for o in absorbed)
            key = (-gain, size_key(t))
            if gain and (best is None or key < best[0]):
                best = (key, t, absorbed)
        if best is None:
            final.add(g)
            continue
        _, t, absorbed = best
        for o in [g, *absorbed]:
            for i in groups[o]:
                choice[i] = t


def _sample_boxes(n: int, seed: int) -> list[tuple[ht.Tree, list[int]]]:
    from mjxevo.body import develop
    from mjxevo.body import genotype as G

    rng = np.random.default_rng(seed)
    db = G.innovation_database()
    out = []
    for _ in range(n):
        body = develop(G.random_drifted_genome(rng, db, 30))
        if body.num_hinges:
            tree, _, boxes = node_boxes(body)
            out.append((tree, boxes))
    return out


def _smallest(tree: ht.Tree, templates: Sequence[Template]) -> int:
    for i, tpl in enumerate(templates):
        if ht.embeds(tree, tpl.tree):
            return i
    raise ValueError(f"no template contains this hinge tree of {ht.num_hinges(tree)} hinges")


# --- template skeleton model ------------------------------------------------------------------------
def template_mjcf(template: Template, semantics: Semantics, physics: Physics) -> str:
    """The template's MJCF with generic (non-identity, non-zero) poses: only its structure is used."""
    contact = 'contype="1" conaffinity="1"' if physics.self_collision else 'contype="2" conaffinity="1"'
    limited = semantics.actuator_force_limit is not None
    force = f' actuatorfrcrange="-{semantics.actuator_force_limit!r} {semantics.actuator_force_limit!r}"' if limited else ""
    kids: dict[int, list[int]] = {}
    for n, p in enumerate(template.parents):
        kids.setdefault(p, []).append(n)
    lines: list[str] = []
    generic_quat = "0.9 0.1 0.2 0.3"

    def body(n: int, indent: str) -> None:
        lines.append(f'{indent}<body name="node{n}" pos="0.011 0.012 0.013" quat="{generic_quat}">')
        if n == 0:
            lines.append(f"{indent}  <freejoint/>")
        else:
            lines.append(
                f'{indent}  <joint name="hinge{n}" type="hinge" axis="0 1 0" limited="true" '
                f'range="{-HINGE_RANGE!r} {HINGE_RANGE!r}"{force}/>'
            )
        lines.append(
            f'{indent}  <inertial pos="0.001 0.002 0.003" mass="0.1" '
            f'fullinertia="2e-4 3e-4 4e-4 1e-6 2e-6 3e-6"/>'
        )
        for g in range(template.geom_slots[n]):
            lines.append(
                f'{indent}  <geom name="n{n}g{g}" type="box" size="0.01 0.012 0.014" pos="0.001 0.002 0.003" '
                f'quat="{generic_quat}" friction="0.7 0.1 0.1" {contact} condim="3"/>'
            )
        for c in kids.get(n, []):
            body(c, indent + "  ")
        lines.append(f"{indent}</body>")

    lines += header_xml("template", physics, "false")
    body(0, "    ")
    lines.append("  </worldbody>")
    if template.num_hinges:
        lines.append("  <actuator>")
        for n in range(1, ht.size(template.tree)):
            lines.append(f'    <position joint="hinge{n}" kp="{ACTUATOR_KP!r}"/>')
            lines.append(f'    <velocity joint="hinge{n}" kv="{ACTUATOR_KV!r}"/>')
        lines.append("  </actuator>")
    lines += custom_xml(physics)
    lines.append("</mujoco>")
    return "\n".join(lines)


# Per-robot model fields (all jax.Array leaves of mjx.Model): what differs between robots of a template.
BODY_FIELDS = ("body_pos", "body_quat", "body_ipos", "body_iquat", "body_mass", "body_inertia", "body_invweight0", "body_subtreemass")
JOINT_FIELDS = ("jnt_pos", "jnt_axis", "jnt_range", "jnt_actfrcrange")
DOF_FIELDS = ("dof_armature", "dof_damping", "dof_invweight0", "dof_M0")
GEOM_FIELDS = ("geom_size", "geom_pos", "geom_quat", "geom_friction", "geom_margin", "geom_rbound", "geom_aabb")
ACTUATOR_FIELDS = ("actuator_gainprm", "actuator_biasprm")
ROBOT_FIELDS = BODY_FIELDS + JOINT_FIELDS + DOF_FIELDS + GEOM_FIELDS + ACTUATOR_FIELDS + ("qpos0",)


@dataclasses.dataclass(frozen=True)
class Placement:
    """One robot in its template: model fields (numpy, template-shaped) and index maps.

    Attributes:
      template: index into the library.
      fields: ROBOT_FIELDS -> array shaped like the template model's field.
      dof_joint: (H,) template joint id of the robot's DoF k (H = template hinges; -1 past the robot's).
      dof_actuator: (H,) template position-actuator id of DoF k (-1 past the robot's).
      num_dofs: the robot's hinge count.
    """

    template: int
    fields: dict[str, np.ndarray]
    dof_joint: np.ndarray
    dof_actuator: np.ndarray
    num_dofs: int


def place(
    body: Body,
    library: TemplateLibrary,
    template_model: Sequence[mujoco.MjModel],
    semantics: Semantics,
    physics: Physics,
    xml: str | None = None,
    template: int | None = None,
) -> Placement:
    """Scatter the body's exact compiled model (from `xml`, default its MJCF) into template `template`
    (default: the smallest containing it); `template_model[i]` is template i compiled by C MuJoCo."""
    tree, order, boxes = node_boxes(body)
    ti = library.index(tree, boxes) if template is None else template
    if template is not None and not _fits(tree, boxes, library.templates[ti]):
        raise ValueError(f"template {ti} does not hold this body (hinge tree of {ht.num_hinges(tree)} hinges, boxes {boxes})")
    tpl = library.templates[ti]
    tm = template_model[ti]
    em = mujoco.MjModel.from_xml_string(xml if xml is not None else mjcf(body, semantics, physics))
    emb = ht.embedding(tree, tpl.tree)
    f = {name: np.array(getattr(tm, name), copy=True) for name in ROBOT_FIELDS}

    # Inert defaults for everything; used slots are overwritten below.
    f["body_mass"][1:] = 0.0
    f["body_inertia"][1:] = 0.0
    f["body_pos"][1:] = 0.0
    f["body_quat"][1:] = (1.0, 0.0, 0.0, 0.0)
    f["body_ipos"][1:] = 0.0
    f["body_iquat"][1:] = (1.0, 0.0, 0.0, 0.0)
    f["body_subtreemass"][1:] = 0.0
    f["dof_armature"][6:] = PAD_ARMATURE
    f["dof_damping"][:] = 0.0
    f["dof_invweight0"][6:] = 1.0 / PAD_ARMATURE
    f["dof_M0"][6:] = PAD_ARMATURE
    f["geom_size"][1:] = PAD_HALF_SIZE
    f["geom_pos"][1:] = 0.0
    f["geom_quat"][1:] = (1.0, 0.0, 0.0, 0.0)
    f["geom_margin"][1:] = PAD_MARGIN
    f["geom_rbound"][1:] = PAD_HALF_SIZE * math.sqrt(3)
    f["geom_aabb"][1:] = np.tile([0, 0, 0, PAD_HALF_SIZE, PAD_HALF_SIZE, PAD_HALF_SIZE], 1)
    f["actuator_gainprm"][:] = 0.0
    f["actuator_biasprm"][:] = 0.0
    f["jnt_pos"][1:] = 0.0
    f["jnt_axis"][1:] = (0.0, 1.0, 0.0)

    H = tpl.num_hinges
    dof_joint = np.full(H, -1, dtype=np.int32)
    dof_actuator = np.full(H, -1, dtype=np.int32)
    for u, rb in enumerate(order):
        tb = 1 + emb[u]  # template body id (world is 0)
        eb = 1 if rb == -1 else 2 + rb  # exact body id: world, origin, then servo bodies in DoF order
        for name in BODY_FIELDS:
            f[name][tb] = getattr(em, name)[eb]
        ng = int(em.body_geomnum[eb])
        if ng > tpl.geom_slots[emb[u]]:
            raise AssertionError(f"template {ti} node {emb[u]} has {tpl.geom_slots[emb[u]]} geom slots, body needs {ng}")
        eg, tg = int(em.body_geomadr[eb]), int(tm.body_geomadr[tb])
        for name in GEOM_FIELDS:
            f[name][tg : tg + ng] = getattr(em, name)[eg : eg + ng]
        # Padding geoms of a used body sit at the centre of its first real box.
        f["geom_pos"][tg + ng : tg + tpl.geom_slots[emb[u]]] = em.geom_pos[eg]
        if rb == -1:
            f["qpos0"][:7] = em.qpos0[:7]
            f["dof_armature"][:6] = em.dof_armature[:6]
            f["dof_invweight0"][:6] = em.dof_invweight0[:6]
            f["dof_M0"][:6] = em.dof_M0[:6]
            continue
        tj, ej = int(tm.body_jntadr[tb]), 1 + rb
        for name in JOINT_FIELDS:
            f[name][tj] = getattr(em, name)[ej]
        td, ed = int(tm.jnt_dofadr[tj]), int(em.jnt_dofadr[ej])
        for name in DOF_FIELDS:
            f[name][td] = getattr(em, name)[ed]
        ta = 2 * (emb[u] - 1)  # template actuators: position, velocity per hinge node in pre-order
        for name in ACTUATOR_FIELDS:
            f[name][ta : ta + 2] = getattr(em, name)[2 * rb : 2 * rb + 2]
        dof_joint[rb] = tj
        dof_actuator[rb] = ta
    # Unused bodies sit at their parent's origin (a core centre or a joint point, both inside a real box
    # of the parent), so their tiny geoms never reach deeper than that box.
    return Placement(ti, f, dof_joint, dof_actuator, body.num_hinges)

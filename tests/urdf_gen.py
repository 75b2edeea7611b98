"""Random URDF trees for cross-checking nop's dynamics against Pinocchio.

``random_urdf(rng)`` writes a fixed-base kinematic tree as URDF text:

* branching: every new link hangs off a randomly chosen existing link;
* a mix of revolute, continuous and prismatic joints plus fixed joints, among
  them a chain of two fixed joints whose last child carries further joints (so
  fixed-joint merging must compose placements and re-parent subtrees);
* random joint origins (xyz components in [-0.5, 0.5], rpy over the full
  range [-pi, pi]) and random unit axes that are never axis-aligned;
* random inertials: origin xyz and rpy, mass in [0.2, 3] and a positive-definite
  rotational inertia satisfying the triangle inequality (random principal
  moments that satisfy it, turned by a random rotation);
* ``<limit>`` on every non-fixed joint (no lower/upper on continuous joints);
* links and joints written in shuffled order (URDF does not fix the order).

Every movable joint has mass in its subtree, so the joint-space inertia matrix
is positive definite and ABA is well defined.

Numbers are written with 17 significant digits, so the parsed values are
exactly the generated floats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MOVABLE_TYPES = ("revolute", "continuous", "prismatic")


@dataclass(frozen=True)
class JointSpec:
    """What the generator wrote for one movable joint."""

    name: str
    type: str  # "revolute" | "continuous" | "prismatic"
    parent: str
    child: str
    lower: float  # -inf for continuous
    upper: float  # +inf for continuous
    effort: float
    velocity: float


def _f(x: float) -> str:
    return format(float(x), ".17g")


def _vec(v) -> str:
    return " ".join(_f(x) for x in v)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniformly random rotation matrix (from a random unit quaternion)."""
    w, x, y, z = rng.normal(size=4)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _random_axis(rng: np.random.Generator) -> np.ndarray:
    """Random unit vector, at least ~18 degrees away from every coordinate axis."""
    while True:
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        if np.max(np.abs(a)) < 0.95:
            return a


def _random_inertia(rng: np.random.Generator, mass: float) -> np.ndarray:
    """Random physically valid rotational inertia about the centre of mass.

    Principal moments are built from the second moments s_i = int x_i^2 dm > 0
    of a body: I_1 = s_2 + s_3, I_2 = s_1 + s_3, I_3 = s_1 + s_2, which satisfy
    the (strict) triangle inequality I_i + I_j > I_k. Then a random rotation.
    """
    s = mass * 10.0 ** rng.uniform(-3.0, -1.0, size=3)  # anisotropic on purpose
    principal = np.array([s[1] + s[2], s[0] + s[2], s[0] + s[1]])
    r = _random_rotation(rng)
    inertia = r @ np.diag(principal) @ r.T
    return 0.5 * (inertia + inertia.T)


def _rpy(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-math.pi, math.pi, size=3)


def _origin_xyz(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-0.5, 0.5, size=3)


def random_urdf(
    rng: np.random.Generator,
    n_movable: int = 7,
    n_fixed: int = 3,
    *,
    joint_types: tuple[str, ...] = MOVABLE_TYPES,
    massless_prob: float = 0.0,
    shuffle: bool = True,
    name: str = "random_tree",
    return_joints: bool = False,
) -> str | tuple[str, list[JointSpec]]:
    """Write a random fixed-base URDF tree and return its text.

    Parameters
    ----------
    rng : numpy Generator driving every random choice (same seed, same URDF).
    n_movable : number of revolute / continuous / prismatic joints (>= 1).
    n_fixed : number of fixed joints. With n_fixed >= 2, two of them form a
        chain (fixed -> fixed -> movable joint on the last fixed child); with
        n_fixed == 1 the fixed joint's child carries a movable joint. Either
        way some fixed joint's child has children. Other fixed joints hang off
        random links (often leaves, whose mass is then merged).
    joint_types : the movable types to draw from (uniformly). Each type listed
        appears at least once when n_movable >= len(joint_types).
    massless_prob : probability that a link is written without ``<inertial>``
        (default 0: every link has mass). A movable joint whose subtree would
        end up massless gets its child's inertial back, so the mass-in-subtree
        guarantee holds anyway.
    shuffle : write the link and joint elements in random order.
    return_joints : also return the movable joints as ``JointSpec`` in the
        order they were generated (not necessarily any library's order).

    Returns
    -------
    The URDF text, or ``(text, joints)`` when ``return_joints`` is true.
    """
    if n_movable < 1:
        raise ValueError("n_movable must be >= 1")
    if n_fixed < 0:
        raise ValueError("n_fixed must be >= 0")
    for t in joint_types:
        if t not in MOVABLE_TYPES:
            raise ValueError(f"unknown movable joint type {t!r}")

    # --- plan the joint sequence --------------------------------------------
    # Each movable type listed appears at least once (when n_movable allows).
    movable_types = list(joint_types) * (n_movable // len(joint_types))
    movable_types += [str(t) for t in rng.choice(joint_types, size=n_movable - len(movable_types))]
    rng.shuffle(movable_types)
    # Blocks of joints; a block ["fixed", "fixed", m] is a chain: each joint of
    # the block hangs off the previous one's child. With n_fixed >= 2 there is
    # one fixed -> fixed -> movable chain, with n_fixed == 1 a fixed -> movable
    # one; the other joints are single blocks on random existing links.
    n_chain = min(n_fixed, 2)
    blocks: list[list[str]] = []
    if n_chain:
        blocks.append(["fixed"] * n_chain + [movable_types.pop()])
    blocks += [["fixed"] for _ in range(n_fixed - n_chain)]
    blocks += [[t] for t in movable_types]
    blocks = [blocks[i] for i in rng.permutation(len(blocks))]

    # --- grow the tree -------------------------------------------------------
    links = ["base_link"]
    parent_of: dict[str, str] = {}  # child link -> parent link
    joints = []  # (name, type, parent, child, xyz, rpy, axis, limit dict or None)
    specs: list[JointSpec] = []
    n_mov = n_fix = 0
    for block in blocks:
        parent = links[int(rng.integers(len(links)))]
        for kind in block:
            child = f"link{len(links)}"
            if kind == "fixed":
                n_fix += 1
                jname = f"fixed{n_fix}"
            else:
                n_mov += 1
                jname = f"joint{n_mov}"
            xyz = _origin_xyz(rng)
            rpy = _rpy(rng)
            axis = None
            limit = None
            if kind != "fixed":
                axis = _random_axis(rng)
                effort = float(rng.uniform(5.0, 200.0))
                velocity = float(rng.uniform(0.5, 10.0))
                if kind == "revolute":
                    lower, upper = float(rng.uniform(-3.0, -0.1)), float(rng.uniform(0.1, 3.0))
                elif kind == "prismatic":
                    lower, upper = float(rng.uniform(-1.0, -0.05)), float(rng.uniform(0.05, 1.0))
                else:
                    lower, upper = -math.inf, math.inf
                limit = dict(effort=effort, velocity=velocity, lower=lower, upper=upper)
                specs.append(JointSpec(jname, kind, parent, child, lower, upper, effort, velocity))
            joints.append((jname, kind, parent, child, xyz, rpy, axis, limit))
            parent_of[child] = parent
            links.append(child)
            parent = child  # the next joint of a chain block hangs off this child
    assert n_mov == n_movable and n_fix == n_fixed

    # --- inertials -----------------------------------------------------------
    has_mass = {ln: bool(rng.uniform() >= massless_prob) for ln in links}
    # Mass in every movable joint's subtree: process deepest links first.
    children: dict[str, list[str]] = {ln: [] for ln in links}
    for c, p in parent_of.items():
        children[p].append(c)

    def subtree_has_mass(ln: str) -> bool:
        return has_mass[ln] or any(subtree_has_mass(c) for c in children[ln])

    for _jname, kind, _parent, child, *_ in reversed(joints):
        if kind != "fixed" and not subtree_has_mass(child):
            has_mass[child] = True

    inertials = {}
    for ln in links:
        mass = float(rng.uniform(0.2, 3.0))
        com = rng.uniform(-0.2, 0.2, size=3)
        rpy = _rpy(rng)
        inertia = _random_inertia(rng, mass)
        if has_mass[ln]:
            inertials[ln] = (mass, com, rpy, inertia)

    for js in specs:
        assert subtree_has_mass(js.child), js

    # --- write XML -----------------------------------------------------------
    elements = []
    for ln in links:
        if ln in inertials:
            mass, com, rpy, inn = inertials[ln]
            elements.append(
                f'  <link name="{ln}">\n'
                f"    <inertial>\n"
                f'      <origin xyz="{_vec(com)}" rpy="{_vec(rpy)}"/>\n'
                f'      <mass value="{_f(mass)}"/>\n'
                f'      <inertia ixx="{_f(inn[0, 0])}" ixy="{_f(inn[0, 1])}" ixz="{_f(inn[0, 2])}"'
                f' iyy="{_f(inn[1, 1])}" iyz="{_f(inn[1, 2])}" izz="{_f(inn[2, 2])}"/>\n'
                f"    </inertial>\n"
                f"  </link>\n"
            )
        else:
            elements.append(f'  <link name="{ln}"/>\n')
    for jname, kind, parent, child, xyz, rpy, axis, limit in joints:
        body = f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n    <origin xyz="{_vec(xyz)}" rpy="{_vec(rpy)}"/>\n'
        if kind != "fixed":
            body += f'    <axis xyz="{_vec(axis)}"/>\n'
            lim = f'effort="{_f(limit["effort"])}" velocity="{_f(limit["velocity"])}"'
            if kind != "continuous":
                lim = f'lower="{_f(limit["lower"])}" upper="{_f(limit["upper"])}" ' + lim
            body += f"    <limit {lim}/>\n"
        elements.append(f'  <joint name="{jname}" type="{kind}">\n{body}  </joint>\n')
    if shuffle:
        elements = [elements[i] for i in rng.permutation(len(elements))]

    text = (
        '<?xml version="1.0"?>\n'
        f"<!-- random URDF tree: {n_movable} movable, {n_fixed} fixed joints -->\n"
        f'<robot name="{name}">\n' + "".join(elements) + "</robot>\n"
    )
    if return_joints:
        return text, specs
    return text


def write_urdf(tmp_path: Path | str, text: str, name: str = "robot.urdf") -> Path:
    """Write URDF text to ``tmp_path / name`` and return the path."""
    path = Path(tmp_path) / name
    path.write_text(text)
    return path


def gripper_urdf(finger2_extra: str, finger1_type: str = "prismatic") -> str:
    """A wrist and two prismatic fingers; `finger2_extra` goes into the second finger (a `<mimic>`)."""
    inertial = '<inertial><mass value="0.2"/><inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial>'
    limit = '<limit lower="-0.05" upper="0.05" effort="20" velocity="0.2"/>'
    return f"""<robot name="gripper">
      <link name="base"/><link name="palm">{inertial}</link><link name="a">{inertial}</link><link name="b">{inertial}</link>
      <joint name="wrist" type="revolute"><parent link="base"/><child link="palm"/><origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>
        <limit lower="-2" upper="2" effort="10" velocity="1"/></joint>
      <joint name="finger1" type="{finger1_type}"><parent link="palm"/><child link="a"/><origin xyz="0 0.02 0.05"/>
        <axis xyz="0 1 0"/>{limit}</joint>
      <joint name="finger2" type="prismatic"><parent link="palm"/><child link="b"/><origin xyz="0 -0.02 0.05"/>
        <axis xyz="0 -1 0"/>{limit}{finger2_extra}</joint>
    </robot>"""

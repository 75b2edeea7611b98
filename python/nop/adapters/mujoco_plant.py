"""MuJoCo as the plant of nop's delayed closed loop.

``MujocoPlant`` loads the URDF that nop's model comes from into MuJoCo
(``mujoco.MjModel.from_xml_string``: MuJoCo reads URDF directly) and steps it
with MuJoCo's RK4 at ``config.dt``; ``simulate_mujoco`` runs nop's own loop
(nop-core's episode: schedule, noise, compensator on nop's model of the same
URDF, input channel, records) with MuJoCo's step as the plant, and returns a
``nop.SimResult``::

    import nop
    from nop.adapters.mujoco_plant import MujocoPlant, simulate_mujoco

    plant = MujocoPlant("ur5_robot.urdf")  # nop's model: nop.Robot.from_urdf of the same file
    r = simulate_mujoco(plant, config=nop.Config(duration=3.0), predictor="numerical", seed=0)
    r.metrics(skip=1.0)["rms_tracking_error"]

**The same body in both engines.** Before MuJoCo compiles it the description
gets ``<mujoco><compiler fusestatic="false" discardvisual="true"
balanceinertia="false"/></mujoco>`` (replacing any ``<mujoco>`` element of its
own); visual and collision elements and joint ``<dynamics>`` are removed, and
after compiling armature, damping, friction loss and joint stiffness are set
to 0, every constraint is disabled (nop applies no joint limits, contacts or
friction, and the URDF's limits would be enforced by MuJoCo), gravity is the
robot's (0, 0, −9.81) m/s², and the integrator is RK4 with timestep
``config.dt / config.plant_substeps`` (nop's plant scheme). Joints are matched
to nop's by name, never by position: the state is ``[q, q̇]`` in
``robot.joint_names`` order. Measured on example-robot-data's UR5: MuJoCo's
q̈ equals ``nop.Robot.aba`` to 1e-14 relative, and one RK4 step of each
engine agrees to round-off.

**Refused bodies.** MuJoCo refuses a link inertia that violates the triangle
inequality of its principal moments (A + B ≥ C); the bundled xArm6 has two
(link2 and link3). That is a ``nop.UrdfError`` naming the file and the links;
``balance_inertia=True`` lets MuJoCo change those inertias
(``balanceinertia="true"``), which makes a plant that is not nop's model: a
model mismatch (``plant.balanced_links`` names the links changed).

**The delay lives in the loop, not in MuJoCo.** The compensator's contract is
that each command acts exactly D later, with the input held before t = 0 in
the line until then; the compensator keeps the line of the inputs in flight
that its prediction integrates over. The loop owns the channel itself (the
compensator's delay line), from which the plant applies the one commanded D
ago (before t = D the input held before t = 0), written to
``qfrc_applied``. MuJoCo's own actuator delay is not used: one owner of the
delay means that what the plant applies is, by construction, what the
predictor assumed, and a second copy of the line inside the simulator would
have to be initialised, reset and advanced in lock-step with the
compensator's. MuJoCo users have also reported pitfalls there: delay buffers
filled twice per step (halving the delay, mujocolab/mjlab#364), delayed
multi-input actuators with only their first input delayed or the others read
uninitialised (google-deepmind/mujoco#3597, mujocolab/mjlab#1001), and buffers
that start at zero rather than at the holding torque. A URDF has no actuators
anyway; the torque goes straight to the joints.

**A delay the compensator does not know** (``plant_delay=``, issue 39) is the
plant's, so it is MuJoCo's own: ``MujocoPlant(..., actuator_delay=)`` /
``plant.with_actuator_delay`` adds one motor per joint (gear 1, unlimited,
named after its joint) with ``delay`` and ``nsample`` = ⌈delay / timestep⌉
(compiled for the timestep, compiled again when it changes), its history
filled with the holding torque on ``reset(x, hold=)``; ``ctrl`` is what the
compensator sends. Measured with mujoco 4.2: a command reaches the forces
exactly ``delay`` later, one history sample per ``mj_step`` (no double
filling, also with sub-steps), but RK4's last stage, at t + timestep, reads
the sample one step younger: the step's input is 5/6 of the command sent
``delay`` ago and 1/6 of the next, so a delay D acts as D − timestep/6
(docs/guide/mujoco.md).

MuJoCo is imported inside the functions, so ``import nop`` never needs it
(``pip install mujoco``; measured with mujoco 4.1.0).
"""

from __future__ import annotations

import os
import time
import warnings
import xml.etree.ElementTree as ET
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from nop import _core
from nop.config import Config, override
from nop.errors import DivergenceError, InputError, UrdfError, config_error, shape_error
from nop.sim_result import SimResult, describe_robot, reference_arrays

Robot = _core.Robot
Sampling = _core.Sampling

MEASURED_MUJOCO_VERSION = "4.1.0"
"""The MuJoCo release the agreement figures in docs/guide/mujoco.md were measured with."""


_COMPILER = {"fusestatic": "false", "discardvisual": "true"}
_MAX_DELAY_STEPS = 1_000_000
"""nop-core's ``limits::MAX_DELAY_STEPS``: the longest plant delay, in ticks."""


def _import_mujoco() -> Any:
    try:
        import mujoco
    except ImportError as e:
        raise ImportError(
            f"nop.adapters.mujoco_plant needs MuJoCo: pip install mujoco (measured with mujoco=={MEASURED_MUJOCO_VERSION})"
        ) from e
    return mujoco


def _with(error: Exception, **attrs: Any) -> Any:
    """``error`` with the attributes the core's errors of its class carry."""
    for name, value in attrs.items():
        setattr(error, name, value)
    return error


def _urdf_error(source: str, detail: str) -> UrdfError:
    return _with(UrdfError(f"URDF error in {source}: {detail}"), source=source, detail=detail)


def _divergence(t: float, step: int, detail: str) -> DivergenceError:
    return _with(DivergenceError(f"divergence at t = {t:.4f} s (step {step}): {detail}"), time=t, step=step, detail=detail)


def _input_error(what: str, detail: str) -> InputError:
    return _with(InputError(f"input error: {what}: {detail}"), what=what, detail=detail)


def mujoco_urdf(text: str, balance_inertia: bool = False) -> str:
    """The URDF ``text`` as MuJoCo should compile it for nop: a ``<mujoco><compiler .../>``
    element (fusestatic false, discardvisual true, balanceinertia as given) in place of any
    of its own, without visual and collision elements and without joint ``<dynamics>``."""
    root = ET.fromstring(text)
    if root.tag != "robot":
        raise ValueError(f"the root element is <{root.tag}>, expected <robot>")
    for element in list(root.findall("mujoco")):
        root.remove(element)
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                link.remove(element)
    for joint in root.iter("joint"):
        for element in joint.findall("dynamics"):
            joint.remove(element)
    mujoco = ET.Element("mujoco")
    ET.SubElement(mujoco, "compiler", {**_COMPILER, "balanceinertia": "true" if balance_inertia else "false"})
    root.insert(0, mujoco)
    return ET.tostring(root, encoding="unicode")


def triangle_violations(text: str) -> list[str]:
    """Links of the URDF ``text`` whose principal moments of inertia violate A + B ≥ C
    (what MuJoCo refuses without ``balanceinertia``)."""
    bad = []
    for link in ET.fromstring(text).iter("link"):
        inertia = link.find("inertial/inertia")
        if inertia is None:
            continue
        i = {k: float(inertia.get(k, 0.0)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        matrix = np.array([[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]], [i["ixz"], i["iyz"], i["izz"]]])
        a, b, c = np.sort(np.linalg.eigvalsh(matrix))
        if a + b < c * (1.0 - 1e-12):
            bad.append(str(link.get("name")))
    return bad


def _bundled_xarm6() -> str:
    return resources.files("nop").joinpath("data/xarm6.urdf").read_text(encoding="utf-8")


def _resolve(urdf: str | os.PathLike[str] | None, robot: Robot | None) -> tuple[str, str, Robot]:
    """(source name, URDF text, nop's model of it) from a path, a robot, both or neither (the xArm6)."""
    if urdf is not None and not isinstance(urdf, (str, os.PathLike)):
        raise config_error("urdf", repr(urdf), "a URDF file path (a str or an os.PathLike), or None with robot=")
    if robot is not None and not isinstance(robot, Robot):
        raise config_error("robot", repr(robot), "a nop.Robot (nop.Robot.xarm6(), nop.Robot.from_urdf(path))")
    if urdf is not None:
        path = Path(urdf).expanduser().resolve()
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as e:
            raise _urdf_error(str(path), f"cannot read file: {e.strerror or e}") from e
        if robot is None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # nop warns about visuals once, on the user's own load
                robot = Robot.from_urdf(path)
        return str(path), text, robot
    robot = robot or Robot.xarm6()
    if robot.locked_joints:
        raise config_error(
            "robot",
            f"{robot.name} with locked joints {sorted(robot.locked_joints)}",
            "a robot without locked joints: MuJoCo loads the URDF's joints as the file has them (lock them in the file, as fixed joints)",
        )
    if robot.modifications:
        raise config_error(
            "robot",
            f"{robot.name} with {list(robot.modifications)}",
            "a robot as its URDF describes it: MuJoCo loads the file, not nop's payloads, scaled inertias or friction",
        )
    source = robot.source
    if source == "bundled:xarm6":
        return source, _bundled_xarm6(), robot
    if source == "<string>" or not Path(source).is_file():
        raise config_error("urdf", None, f"the URDF file of robot {robot.name!r} (its source is {source!r}): pass urdf=")
    text = Path(source).read_text(encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        same = Robot.from_urdf_string(text).dynamics_hash == robot.dynamics_hash
    if not same:
        raise config_error("urdf", source, f"the description robot {robot.name!r} was loaded from (the file has changed since)")
    return source, text, robot


def actuator_delays(value: Any, nv: int, config: Config) -> np.ndarray:
    """``plant_delay`` / ``actuator_delay`` as one delay per joint, s: one value or one per joint,
    each 0 (no delay) or at least one MuJoCo timestep (MuJoCo reads before it writes, so a smaller
    positive delay acts as one timestep), finite and at most nop's ``max_delay_steps`` ticks.
    ``ConfigError`` naming ``plant_delay`` otherwise (a trace D(t) is nop's own plant's)."""
    expected = (
        f"one delay in s, or one per input ({nv}), each 0 or in [{config.dt / config.plant_substeps:g}, "
        f"{_MAX_DELAY_STEPS * config.dt:g}] s (MuJoCo's actuator delay: constant; a trace D(t) runs on nop's plant)"
    )
    try:
        delays = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise config_error("plant_delay", repr(value), expected) from e
    if delays.ndim == 0:
        delays = np.full(nv, float(delays))
    if delays.shape != (nv,):
        raise config_error("plant_delay", np.asarray(value).tolist(), expected)
    timestep = config.dt / config.plant_substeps
    bad = ~np.isfinite(delays) | (delays < 0.0) | ((delays > 0.0) & (delays < timestep * (1.0 - 1e-9)))
    bad |= delays > _MAX_DELAY_STEPS * config.dt * (1.0 + 1e-12)
    if bad.any():
        raise config_error("plant_delay", delays.tolist(), expected)
    return delays


def _history_samples(delay: float, timestep: float) -> int:
    """MuJoCo's ``nsample`` for ``delay`` at ``timestep``: ⌈delay / timestep⌉ samples (none for 0)."""
    return 0 if delay == 0.0 else int(np.ceil(delay / timestep - 1e-9))


class MujocoPlant:
    """MuJoCo integrating a URDF robot, with nop's coordinates: states ``[q, q̇]`` and torques in
    ``robot.joint_names`` order (matched to MuJoCo's joints by name).

    Args:
        urdf: the URDF file; default the file ``robot`` was loaded from (the bundled xArm6
            when both are None).
        robot: nop's model of the same URDF (the compensator's); default
            ``nop.Robot.from_urdf(urdf)``. Its joints must be MuJoCo's, by name.
        balance_inertia: let MuJoCo fix link inertias that violate the triangle inequality
            (the plant then differs from nop's model on ``balanced_links``).
        config: dt, plant sub-steps and max_velocity; ``simulate_mujoco`` sets its own
            (``configure``).

    Raises ``UrdfError`` (file refused by MuJoCo, naming it and the links), ``ConfigError``
    (joints that differ between the engines, naming them), ``ImportError`` without MuJoCo.
    """

    def __init__(
        self,
        urdf: str | os.PathLike[str] | None = None,
        robot: Robot | None = None,
        balance_inertia: bool = False,
        config: Config | None = None,
        actuator_delay: Any = None,
    ) -> None:
        source, text, resolved = _resolve(urdf, robot)
        self._setup(source, text, resolved, balance_inertia, config or Config(), actuator_delay)

    def _setup(self, source: str, text: str, robot: Robot, balance_inertia: bool, config: Config, actuator_delay: Any) -> None:
        mujoco = _import_mujoco()
        self._mj = mujoco
        self.urdf, self._text, self.robot = source, text, robot
        self.balance_inertia = bool(balance_inertia)
        self.joint_names: list[str] = list(self.robot.joint_names)
        self.actuator_delay: np.ndarray | None = None
        """The delay of each joint's motor, s (nop's joint order), or None: torques go to ``qfrc_applied``."""
        if actuator_delay is not None:
            self.actuator_delay = actuator_delays(actuator_delay, self.nv, config)
        try:
            self._bad, self._prepared = triangle_violations(text), mujoco_urdf(text, self.balance_inertia)
        except (ET.ParseError, ValueError) as e:
            raise _urdf_error(self.urdf, f"cannot parse: {e}") from e
        self.balanced_links = self._bad if self.balance_inertia else []
        """Links whose inertia MuJoCo balanced (empty unless ``balance_inertia``)."""
        self._warnings = [
            int(w) for w in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC)
        ]
        self._install(config.dt / config.plant_substeps)
        self.configure(config)
        self.reset(np.zeros(2 * self.nv))

    def _compile(self, timestep: float) -> Any:
        """MuJoCo's model of the prepared URDF; with ``actuator_delay``, one motor per joint (gear 1,
        ctrl and force unlimited, named after its joint, in nop's joint order) whose ``delay`` is
        the joint's and whose ``nsample`` holds it at ``timestep`` (compiled for that timestep)."""
        mujoco = self._mj
        try:
            if self.actuator_delay is None:
                return mujoco.MjModel.from_xml_string(self._prepared)
            spec = mujoco.MjSpec.from_string(self._prepared)
            spec.option.timestep = timestep
            for name, delay in zip(self.joint_names, self.actuator_delay):
                motor = spec.add_actuator()
                motor.name, motor.target = name, name
                motor.trntype = mujoco.mjtTrn.mjTRN_JOINT
                motor.gear[0] = 1.0
                motor.gainprm[0] = 1.0
                motor.ctrllimited = motor.forcelimited = 0  # false: the compensator clips, MuJoCo passes it on
                motor.delay = float(delay)
                motor.nsample = _history_samples(float(delay), timestep)
            return spec.compile()
        except ValueError as e:
            detail = str(e).replace("\n", " ").strip()
            if "inertia must satisfy" in detail:
                links = ", ".join(repr(b) for b in self._bad) or "a link"
                raise _urdf_error(
                    self.urdf,
                    f"MuJoCo refuses the inertia of {links}: principal moments violate A + B >= C ({detail}); "
                    "pass balance_inertia=True to let MuJoCo change them (the plant then differs from nop's model)",
                ) from e
            raise _urdf_error(self.urdf, f"MuJoCo refuses it: {detail}") from e

    def _install(self, timestep: float) -> None:
        mujoco = self._mj
        model = self._compile(timestep)
        model.dof_armature[:] = 0.0
        model.dof_damping[:] = 0.0
        model.dof_frictionloss[:] = 0.0
        model.jnt_stiffness[:] = 0.0
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        model.opt.gravity[:] = np.asarray(self.robot.gravity_vector, dtype=np.float64)
        model.opt.integrator = int(mujoco.mjtIntegrator.mjINT_RK4)
        self.model = model
        self.data = mujoco.MjData(model)
        self._query = mujoco.MjData(model)
        self._qadr, self._dadr = self._map_joints()
        self._compiled_timestep = timestep

    def with_actuator_delay(self, delay: Any, config: Config | None = None) -> MujocoPlant:
        """The same plant (URDF, robot, balancing) driven through motors delayed by ``delay`` s
        (one value, or one per joint in nop's order) with MuJoCo's own actuator delay, at
        ``config``'s timestep (default this plant's); ``delay=None``: torques to ``qfrc_applied``."""
        plant = MujocoPlant.__new__(MujocoPlant)
        plant._setup(self.urdf, self._text, self.robot, self.balance_inertia, config or self.config, delay)
        return plant

    def _map_joints(self) -> tuple[np.ndarray, np.ndarray]:
        mj, m = self._mj, self.model
        movable = {}
        for j in range(m.njnt):
            kind = int(m.jnt_type[j])
            name = mj.mj_id2name(m, mj.mjtObj.mjOBJ_JOINT, j) or f"<joint {j}>"
            if kind in (int(mj.mjtJoint.mjJNT_HINGE), int(mj.mjtJoint.mjJNT_SLIDE)):
                movable[name] = (int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j]))
            else:
                raise config_error("urdf", self.urdf, f"a fixed-base robot, but MuJoCo made joint {name!r} a {mj.mjtJoint(kind).name}")
        ours = self.joint_names
        missing = [n for n in ours if n not in movable]
        extra = [n for n in movable if n not in ours]
        if missing or extra:
            raise config_error(
                "joint_names",
                ours,
                f"the same joints in MuJoCo and nop: MuJoCo lacks {missing}, has extra {extra} (MuJoCo's: {list(movable)})",
            )
        if m.nq != len(ours) or m.nv != len(ours):
            raise config_error("urdf", self.urdf, f"one coordinate per joint, but MuJoCo has nq = {m.nq}, nv = {m.nv}")
        return np.array([movable[n][0] for n in ours]), np.array([movable[n][1] for n in ours])

    def configure(self, config: Config) -> MujocoPlant:
        """Take dt, plant_substeps and max_velocity from ``config`` (RK4 at dt / substeps); returns self."""
        self.config = config
        self.dt = float(config.dt)
        self.substeps = int(config.plant_substeps)
        self.max_velocity = float(config.max_velocity)
        timestep = self.dt / self.substeps
        if self.actuator_delay is not None and timestep != self._compiled_timestep:
            self.actuator_delay = actuator_delays(self.actuator_delay, self.nv, config)
            self._install(timestep)  # nsample is sized for the timestep: compiled again
            self.reset(np.zeros(2 * self.nv))
        self.model.opt.timestep = timestep
        return self

    @property
    def nv(self) -> int:
        return len(self.joint_names)

    @property
    def time(self) -> float:
        """Time of the current state, s (``step_count`` · dt after ``reset(x, t=0)``)."""
        return self._t0 + self.step_count * self.dt

    def reset(self, x: Any, t: float = 0.0, hold: Any = None) -> np.ndarray:
        """Set the state to ``x = [q, q̇]`` (2nv, nop's order) at time ``t``; returns it. With
        ``actuator_delay``, ``hold`` (nv, N·m; default 0, MuJoCo's own) is what the delayed motors
        apply until the first command sent arrives: it fills their history buffers."""
        x = self._vector(x, 2 * self.nv, "x")
        mj, m, d = self._mj, self.model, self.data
        mj.mj_resetData(m, d)
        d.qpos[self._qadr] = x[: self.nv]
        d.qvel[self._dadr] = x[self.nv :]
        if self.actuator_delay is not None:
            held = np.zeros(self.nv) if hold is None else self._vector(hold, self.nv, "hold")
            d.ctrl[:] = held
            for i in range(m.nu):
                samples = int(m.actuator_history[i, 0])
                if samples > 0:
                    mj.mj_initCtrlHistory(m, d, i, None, np.full((samples, 1), held[i]))
        elif hold is not None:
            raise config_error("hold", "given", "None for a plant without actuator_delay (nothing is in flight)")
        mj.mj_forward(self.model, d)
        self._t0, self.step_count = float(t), 0
        self._seen = [int(d.warning[w].number) for w in self._warnings]
        return self.state()

    def state(self) -> np.ndarray:
        """The current ``[q, q̇]`` (2nv, nop's order), a copy."""
        return np.concatenate([self.data.qpos[self._qadr], self.data.qvel[self._dadr]])

    def step(self, tau: Any, disturbance: Any = None) -> np.ndarray:
        """One dt under the torque ``tau`` (nv, N·m, nop's order) held over the step; returns the new
        state. A non-finite state or |q̇| beyond max_velocity is a ``DivergenceError`` with its time.

        With ``actuator_delay``, ``tau`` is the command sent now: it goes to the motors' ``ctrl``
        and MuJoCo applies the one sent ``actuator_delay`` ago. ``disturbance`` (nv, N·m) is a
        torque applied now, undelayed (``qfrc_applied``)."""
        tau = self._vector(tau, self.nv, "tau")
        extra = np.zeros(self.nv) if disturbance is None else self._vector(disturbance, self.nv, "disturbance")
        mj, m, d = self._mj, self.model, self.data
        d.qfrc_applied[:] = 0.0
        if self.actuator_delay is None:
            d.qfrc_applied[self._dadr] = tau + extra if disturbance is not None else tau
        else:
            d.ctrl[:] = tau
            d.qfrc_applied[self._dadr] = extra
        for _ in range(self.substeps):
            mj.mj_step(m, d)
        self.step_count += 1
        x = self.state()
        self._check(x)
        return x

    def arriving(self) -> np.ndarray:
        """What the motors apply over the next step (nv, nop's order): the command sent
        ``actuator_delay`` ago (MuJoCo's ``mj_readCtrl`` at time − delay, zero-order hold), or
        ``ctrl`` for a joint without delay. Under RK4 the step's last stage, at t + timestep, reads
        the command one step younger (docs/guide/mujoco.md)."""
        if self.actuator_delay is None:
            raise config_error("actuator_delay", None, "a plant with actuator_delay (torques go straight to the joints)")
        mj, m, d = self._mj, self.model, self.data
        out, scratch = np.empty(self.nv), np.empty(1)
        for i in range(m.nu):
            read = mj.mj_readCtrl(m, d, i, d.time - float(m.actuator_delay[i]), scratch, 0)
            out[i] = float((scratch if read is None else read)[0])
        return out

    def forward_dynamics(self, q: Any, v: Any, tau: Any) -> np.ndarray:
        """MuJoCo's q̈ (nv, nop's order) at (q, q̇, τ), on a scratch copy: the plant's state is untouched."""
        q, v, tau = (self._vector(a, self.nv, name) for a, name in ((q, "q"), (v, "v"), (tau, "tau")))
        mj, d = self._mj, self._query
        d.qpos[self._qadr] = q
        d.qvel[self._dadr] = v
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[self._dadr] = tau
        mj.mj_forward(self.model, d)
        return d.qacc[self._dadr].copy()

    def describe(self) -> dict[str, Any]:
        """What a result records about this plant (``SimResult.metadata["plant"]``)."""
        return {
            "engine": "mujoco",
            "mujoco_version": self._mj.__version__,
            "urdf": self.urdf,
            "name": self.robot.name,
            "nv": self.nv,
            "joint_names": list(self.joint_names),
            "integrator": "RK4",
            "timestep": float(self.model.opt.timestep),
            "substeps": self.substeps,
            "balance_inertia": self.balance_inertia,
            "balanced_links": list(self.balanced_links),
            "delay": "in the loop: a ring of the commands sent (not MuJoCo's actuator delay)"
            if self.actuator_delay is None
            else {
                "mujoco_actuator_delay_s": [float(v) for v in self.actuator_delay],
                "nsample": [int(v) for v in self.model.actuator_history[:, 0]],
            },
        }

    def __repr__(self) -> str:
        balanced = f", balanced={self.balanced_links}" if self.balanced_links else ""
        delayed = "" if self.actuator_delay is None else f", actuator_delay={[float(v) for v in self.actuator_delay]}"
        return f"MujocoPlant({self.urdf!r}, nv={self.nv}, dt={self.dt:g}, substeps={self.substeps}{balanced}{delayed})"

    def _vector(self, value: Any, width: int, what: str) -> np.ndarray:
        try:
            a = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise shape_error(what, f"({width},) real numbers", f"{e}") from e
        if a.shape != (width,):
            raise shape_error(what, f"({width},)", str(a.shape))
        if not np.all(np.isfinite(a)):
            i = int(np.flatnonzero(~np.isfinite(a))[0])
            raise _input_error(what, f"index {i} is {a[i]}, expected a finite number")
        return a

    def _check(self, x: np.ndarray) -> None:
        k, t, n = self.step_count, self.time, self.nv
        counts = [int(self.data.warning[w].number) for w in self._warnings]
        if counts != self._seen:
            # MuJoCo resets a bad state to the model's reference pose and warns; that is divergence.
            names = [self._mj.mjtWarning(w).name for w, a, b in zip(self._warnings, counts, self._seen) if a != b]
            raise _divergence(t, k, f"MuJoCo reported {', '.join(names)} (a non-finite or huge state, reset by MuJoCo)")
        bad = np.flatnonzero(~np.isfinite(x))
        if bad.size:
            i = int(bad[0])
            raise _divergence(t, k, f"the MuJoCo plant's {'q' if i < n else 'q̇'} of joint {self.joint_names[i % n]!r} is {x[i]}")
        v = np.abs(x[n:])
        if v.max() > self.max_velocity:
            j = int(np.argmax(v))
            detail = f"the MuJoCo plant's q̇ of joint {self.joint_names[j]!r} is {x[n + j]:.3f} rad/s"
            raise _divergence(t, k, f"{detail}, beyond max_velocity = {self.max_velocity:g}")


# The input channel of a constant delay, on the core's delay line (``send(u)`` in, the command
# sent ``steps`` ticks ago out): the one owner of the delay in a loop of your own around ``MujocoPlant``.
CommandRing = _core.CommandRing


def nop_initial_state(robot: Robot, config: Config, seed: int) -> np.ndarray:
    """The initial state ``nop.simulate`` draws for ``seed`` (q uniform in ±initial_state_range
    around the reference offset, q̇ in ±initial_state_range, from nop's own random stream)."""
    return np.asarray(_core.initial_state(robot, config, seed), dtype=np.float64)


def draw_schedule(sampling: Sampling, dt: float, steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(sample steps, dropped steps) as ``nop.simulate`` draws them for ``seed``: ``Sampling.draw``."""
    samples, dropped = sampling.draw(dt, steps, seed)
    return np.asarray(samples, dtype=np.int64), np.asarray(dropped, dtype=np.int64)


def _joint_map(robot: Robot, plant: MujocoPlant) -> tuple[list[str], np.ndarray]:
    """The model's joint names, and for each plant column the model column it is (same joints by name)."""
    names, plant_names = list(robot.joint_names), list(plant.joint_names)
    if sorted(names) != sorted(plant_names):
        missing = [n for n in names if n not in plant_names]
        extra = [n for n in plant_names if n not in names]
        raise config_error("robot", names, f"the plant's joints: the plant lacks {missing}, has extra {extra}")
    return names, np.array([names.index(n) for n in plant_names])


def simulate_mujoco(  # noqa: PLR0913, PLR0915 — nop.simulate's documented keywords; the tick loop and its arrays in one place, read against nop-core's loop
    plant: MujocoPlant | str | os.PathLike[str],
    robot: Robot | None = None,
    config: Config | None = None,
    predictor: str = "numerical",
    sampling: Sampling | None = None,
    seed: int = 0,
    *,
    noise_std: float | tuple[float, float] | None = None,
    duration: float | None = None,
    delay: float | None = None,
    model: str | os.PathLike[str] | None = None,
    threads: int = 1,
    guard: bool | None = None,
    reference: tuple[np.ndarray, ...] | np.ndarray | None = None,
    initial_state: Any = None,
    measurement_noise: Any = None,
    delay_range: tuple[float, float] | None = None,
    per_input: bool = False,
    delay_options: dict[str, Any] | None = None,
    plant_delay: Any = None,
) -> SimResult:
    """The paper's delayed closed loop with MuJoCo as the plant: nop's own loop (the one
    ``nop.simulate`` runs, nop-core's episode) calling MuJoCo's step once a tick in place of
    nop's RK4; the same arrays and ``metrics()`` as ``nop.simulate``.

    Each tick t_k = k·dt: a measurement at the schedule's steps with nop's noise goes to the
    compensator (``nop.Compensator``'s, on ``robot``); its command enters the delay line; the
    plant steps one dt under the input leaving it (before t = D the gravity-holding input at
    X(0), clipped), plus torque noise when ``config.torque_noise_std``. The schedule, the
    initial state and the noise are those ``nop.simulate`` draws for ``seed``.

    Args:
        plant: a ``MujocoPlant``, or a URDF path to build one from.
        robot: nop's model the compensator uses; default ``plant.robot`` (the same URDF). Its
            joints must be the plant's (by name; any order).
        config, noise_std, duration, delay: as ``nop.simulate``; a time-varying
            ``delay_variation`` is not supported here (``ConfigError``).
        predictor, model, threads: as ``nop.simulate``; "case1"/"case2"/"residual" are guarded
            unless ``guard=False`` (``nop.Compensator``'s default; ``nop.simulate``'s neural
            runs on nop's plant are unguarded).
        sampling: default ``Sampling.paper()``, for "case1" ``Sampling.uniform(h)`` of its card.
        seed: the schedule, the initial state and the noise (nop's, exactly).
        reference: as ``nop.simulate``.
        initial_state: X(0) = [q, q̇] in the model's joint order; default nop's for ``seed``
            (``nop_initial_state``).
        measurement_noise: deprecated and ignored (a ``DeprecationWarning``): the noise is
            nop's own realisation, the one ``nop.simulate`` draws for the seed.
        delay_range, per_input, delay_options: as ``nop.simulate``: the compensator estimates
            the plant's input delay online within ``delay_range`` (``config.delay`` the first
            guess); the estimate's trajectory is in ``delay_estimate``.
        plant_delay: the plant's own input delay, s (one value, or one per input in the model's
            joint order), applied by MuJoCo's actuator delay and never seen by the compensator:
            the plant (``plant.with_actuator_delay``) drives its joints through motors whose
            ``ctrl`` is what the loop sends (the torque noise with it); ``u_applied`` is what
            the motors apply. None: the plant's own ``actuator_delay`` when it has one, else
            ``config.delay`` through the loop's delay line.

    Raises ``DivergenceError`` with the time when the plant (or the prediction) blows up.
    """
    if not isinstance(plant, MujocoPlant):
        plant = MujocoPlant(plant, robot=robot)
    robot = robot or plant.robot
    config = override(config or Config(), noise_std=noise_std, duration=duration, delay=delay)
    if config.delay_variation.get("kind", "constant") != "constant":
        raise config_error(
            "delay_variation", config.delay_variation, "a constant delay with simulate_mujoco (nop.simulate follows a varying one)"
        )
    config.validate(robot)
    names, to_plant = _joint_map(robot, plant)
    if plant_delay is not None:
        delays = actuator_delays(plant_delay, robot.nv, config)[np.argsort(to_plant)]  # in the plant's joint order
        same = plant.actuator_delay is not None and np.array_equal(plant.actuator_delay, delays)
        plant = plant if same else plant.with_actuator_delay(delays, config)
    plant.configure(config)
    mujoco_delay = plant.actuator_delay is not None
    n, w, steps = robot.nv, 2 * robot.nv, config.steps
    if measurement_noise is not None:
        warnings.warn(
            "simulate_mujoco(measurement_noise=) is ignored and will be removed: the loop now draws nop's own noise, "
            "the realisation nop.simulate draws for the same seed",
            DeprecationWarning,
            stacklevel=2,
        )
    ref_arrays = reference_arrays(reference, config.dt) if reference is not None else None
    x0 = nop_initial_state(robot, config, seed) if initial_state is None else plant._vector(initial_state, w, "initial_state")
    to_model = np.argsort(to_plant)
    plant_x0 = np.concatenate([x0[:n][to_plant], x0[n:][to_plant]])
    if mujoco_delay:
        hold = robot.holding_torque(config, x0[:n])
        plant.reset(plant_x0, 0.0, hold=hold[to_plant])
    else:
        plant.reset(plant_x0, 0.0)
    arrived = np.empty((steps, n)) if mujoco_delay else None

    def plant_step(applied: np.ndarray, k: int) -> np.ndarray:
        if arrived is not None:
            arrived[k] = plant.arriving()[to_model]
        state = plant.step(applied[to_plant])
        return np.concatenate([state[:n][to_model], state[n:][to_model]])

    started = time.perf_counter()
    out = _core.simulate(
        robot,
        config,
        predictor,
        sampling,
        seed,
        ref_arrays,
        model=None if model is None else Path(model),
        threads=threads,
        delay_range=delay_range,
        per_input=per_input,
        delay_options=delay_options,
        # MuJoCo's actuator delay is the channel: what the loop delivers goes to ctrl at once.
        plant_delay=0.0 if mujoco_delay else None,
        plant_step=plant_step,
        x0=x0,
        guard=guard,
    )
    wall = time.perf_counter() - started
    if arrived is not None:
        out["u_applied"] = arrived
    if out.get("delay_estimate") is not None:
        trace = out["delay_estimate"]
        trace["truth"] = np.tile(_truth(plant, config, to_model, per_input), (len(trace["t"]), 1))
    metadata: dict[str, Any] = {
        "nop_version": _core.__version__,
        "robot": robot.name,
        "plant": plant.describe(),
        "model_robot": describe_robot(robot),
        "sampling": out["sampling"].to_dict(),
        "noise": {"generator": "nop", "streams": "nop.simulate's for the seed"},
        "initial_state": "nop" if initial_state is None else "given",
        "wall_seconds": wall,
    }
    for key in ("model", "onnxruntime"):
        if key in out:
            metadata[key] = out.pop(key)
    return SimResult(config=config, metadata=metadata, joint_names=names, **out)


def _truth(plant: MujocoPlant, config: Config, to_model: np.ndarray, per_input: bool) -> np.ndarray:
    """The plant's delay of each estimated group (one, or one per input in the model's order):
    MuJoCo's actuator delay, else the told delay of the loop's ring; one group reads input 0's
    (as nop's loop does)."""
    delays = np.full(plant.nv, float(config.delay)) if plant.actuator_delay is None else plant.actuator_delay[to_model]
    return delays if per_input else delays[:1]


__all__ = [
    "MujocoPlant",
    "CommandRing",
    "simulate_mujoco",
    "mujoco_urdf",
    "triangle_violations",
    "nop_initial_state",
    "draw_schedule",
]

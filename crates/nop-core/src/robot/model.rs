//! The immutable robot [`Model`], built from a URDF description (the
//! parser and its checks: `urdf.rs`).
//!
//! One body per movable joint (revolute, continuous or prismatic; one
//! coordinate each, so `nq == nv`). Fixed joints are merged into their parent
//! body: frames composed, inertias combined. The root link is welded to the
//! world, so its own inertia never enters the dynamics (as in Pinocchio's
//! fixed-base models).
//!
//! Coordinates are numbered as Pinocchio numbers them: depth-first from the
//! root, the child joints of every link in byte order of their names, fixed
//! joints walked through in place (see `walk`).
//!
//! A mimic joint (URDF `<mimic joint= multiplier= offset=>`) keeps its body
//! but is no coordinate: its position is `multiplier · q_master + offset`, as
//! in Pinocchio's `buildModelFromUrdf(path, mimic=True)`. The body-level
//! algorithms run on the whole tree; the public ones expand the independent
//! coordinates to it and reduce the result (`dynamics::mimic`).
//!
//! Internally each body frame is the URDF child-link frame rotated so that the
//! joint axis is its z axis; the algorithms then rotate about z only.

use crate::math::spatial::{Mat3, Vec3};

/// Kind of a movable joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum JointKind {
    /// Rotation about the axis, with position limits.
    Revolute,
    /// Rotation about the axis, unlimited (one coordinate, the angle).
    Continuous,
    /// Translation along the axis.
    Prismatic,
}

impl JointKind {
    /// Whether the joint rotates.
    #[inline(always)]
    pub fn is_rotational(self) -> bool {
        !matches!(self, JointKind::Prismatic)
    }
}

/// Mass properties of a body in its own frame.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BodyInertia {
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the body frame, m.
    pub com: Vec3,
    /// Rotational inertia about the centre of mass, body axes, kg·m².
    pub inertia: Mat3,
}

impl BodyInertia {
    /// A body with no mass.
    pub fn zero() -> Self {
        BodyInertia { mass: 0.0, com: Vec3::zeros(), inertia: Mat3::zeros() }
    }

    /// Express in a frame where this body's frame has pose `(rot, pos)`.
    pub(crate) fn transformed(&self, rot: &Mat3, pos: &Vec3) -> Self {
        BodyInertia { mass: self.mass, com: rot * self.com + pos, inertia: rot * self.inertia * rot.transpose() }
    }

    /// Combine two bodies expressed in the same frame (parallel-axis theorem).
    pub(crate) fn combined(&self, other: &BodyInertia) -> Self {
        let mass = self.mass + other.mass;
        if mass <= 0.0 {
            return BodyInertia { mass: 0.0, com: Vec3::zeros(), inertia: self.inertia + other.inertia };
        }
        let com = (self.com * self.mass + other.com * other.mass) / mass;
        let shift = |b: &BodyInertia| {
            let d = b.com - com;
            b.inertia + (Mat3::identity() * d.dot(&d) - d * d.transpose()) * b.mass
        };
        BodyInertia { mass, com, inertia: shift(self) + shift(other) }
    }
}

/// A joint of the description that follows another: its position is
/// `multiplier · q[joint] + offset` (rad or m), so it is no coordinate (URDF
/// `<mimic>`, as Pinocchio's `mimic=True`). Its velocity and acceleration are
/// `multiplier` times the master's.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MimicJoint {
    /// The mimic joint's name.
    pub name: String,
    /// The independent joint it follows (a coordinate of the model).
    pub joint: String,
    /// Factor on the master's position (finite, non-zero; URDF default 1).
    pub multiplier: f64,
    /// Added to the scaled position, rad or m (finite; URDF default 0).
    pub offset: f64,
}

/// Where a body's joint position comes from: `multiplier · q[coordinate] + offset`
/// (1 and 0 for the body of an independent joint).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BodyCoordinate {
    /// The coordinate (index into q) that moves the body's joint.
    pub coordinate: usize,
    /// The factor on it.
    pub multiplier: f64,
    /// The offset, rad or m.
    pub offset: f64,
}

/// Marker for "no parent body": the body hangs from the fixed base.
pub const WORLD: usize = usize::MAX;

/// An articulated rigid-body model. Built once, never mutated; share it
/// between threads freely. Bodies are numbered so that `parent[i] < i`.
///
/// The per-body fields (`parent`, `kind`, placements, `inertia`,
/// `link_rotation`, `link_names`) have one entry per body ([`Model::nb`]);
/// the per-coordinate ones (`joint_names`, limits, `damping`, `friction`) one
/// per coordinate ([`Model::nv`]). The two are equal unless the robot has
/// mimic joints.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Model {
    /// Robot name from the description.
    pub name: String,
    /// Parent body of each body, or [`WORLD`].
    pub parent: Vec<usize>,
    /// Kind of each body's joint.
    pub kind: Vec<JointKind>,
    /// Rotation of each joint frame (at q = 0) relative to the parent body frame.
    pub placement_rotation: Vec<Mat3>,
    /// Origin of each joint frame in the parent body frame, m.
    pub placement_translation: Vec<Vec3>,
    /// Mass properties of each body in its own frame (fixed children merged).
    pub inertia: Vec<BodyInertia>,
    /// Rotation from nop's body frame to the URDF child-link frame.
    pub link_rotation: Vec<Mat3>,
    /// Independent joint names, in coordinate order (mimic joints are no coordinate).
    pub joint_names: Vec<String>,
    /// URDF child-link name of each body (mimic joints' bodies included).
    pub link_names: Vec<String>,
    /// Lower position limits (rad or m; −∞ for continuous joints).
    pub lower_limits: Vec<f64>,
    /// Upper position limits (rad or m; +∞ for continuous joints).
    pub upper_limits: Vec<f64>,
    /// Velocity limits (rad/s or m/s) from the URDF; +∞ for a continuous
    /// joint without `<limit>`.
    pub velocity_limits: Vec<f64>,
    /// Effort limits (N·m or N) from the URDF; +∞ for a continuous joint
    /// without `<limit>`.
    pub effort_limits: Vec<f64>,
    /// Viscous damping from `<dynamics>`, N·m·s/rad (N·s/m). Ignored by the
    /// algorithms (as by Pinocchio's); applied by the plant ODE when
    /// `apply_joint_friction` is set.
    pub damping: Vec<f64>,
    /// Coulomb friction from `<dynamics>`, N·m (N). As `damping`.
    pub friction: Vec<f64>,
    /// Whether the plant ODE subtracts the joint friction torque
    /// `b q̇ + F_c tanh(q̇ / v_s)` from the applied input. Default false.
    pub apply_joint_friction: bool,
    /// v_s, the velocity scale of the smooth Coulomb term, rad/s (m/s). Default 0.1.
    pub friction_velocity: f64,
    /// What was changed from the description (payloads, scaled inertias,
    /// friction), one JSON object each, recorded in results and datasets.
    pub modifications: Vec<String>,
    /// Gravity in the world frame, m/s². Default `(0, 0, −9.81)`.
    pub gravity: Vec3,
    /// Where the description came from: the file's absolute path, `<string>`,
    /// or `bundled:xarm6`. Recorded in datasets, so that a dataset finds its robot.
    pub source: String,
    /// What the reader ignored or kept with a caveat, one sentence each naming
    /// the link or material: malformed `<visual>`, `<collision>` or
    /// `<material>` elements, which never affect the dynamics; a link whose
    /// principal moments break the triangle inequality (kept as written, with
    /// the margin A + B − C; the bundled xArm6's link2 and link3).
    pub warnings: Vec<String>,
    /// Joints of the description held fixed at a value (rad or m), as
    /// Pinocchio's `buildReducedModel`: each is a fixed joint at that
    /// position, its child links merged into the parent body, so it is no
    /// coordinate. In the order given; empty when none. Part of
    /// [`Model::dynamics_hash`] and of datasets' and model cards' robot record.
    pub locked_joints: Vec<(String, f64)>,
    /// The mimic joints of the description (`<mimic>` on a movable joint that
    /// is not locked), in body order; empty when none. Part of
    /// [`Model::dynamics_hash`] and of datasets' robot record.
    pub mimic_joints: Vec<MimicJoint>,
    /// For each body, the coordinate that moves it (see [`BodyCoordinate`]);
    /// empty when the robot has no mimic joints (body i is coordinate i).
    pub body_coordinates: Vec<BodyCoordinate>,
}

impl BodyInertia {
    /// A body of `mass` with centre of mass `com` and rotational inertia
    /// `inertia` about it, in some frame.
    pub fn new(mass: f64, com: Vec3, inertia: Mat3) -> Self {
        BodyInertia { mass, com, inertia }
    }

    /// This body expressed in a frame where its own frame has pose `(rot, pos)`.
    pub fn expressed(&self, rot: &Mat3, pos: &Vec3) -> Self {
        self.transformed(rot, pos)
    }

    /// The union of two bodies given in the same frame.
    pub fn plus(&self, other: &BodyInertia) -> Self {
        self.combined(other)
    }
}

/// Default gravity, as in Pinocchio: 9.81 m/s² along −z.
pub const DEFAULT_GRAVITY: [f64; 3] = [0.0, 0.0, -9.81];

impl Model {
    /// Number of position coordinates (equal to `nv`).
    #[inline(always)]
    pub fn nq(&self) -> usize {
        self.joint_names.len()
    }

    /// Number of velocity coordinates (one per independent movable joint).
    #[inline(always)]
    pub fn nv(&self) -> usize {
        self.joint_names.len()
    }

    /// Number of bodies (one per movable joint, mimic joints included; `nv`
    /// without mimic joints).
    #[inline(always)]
    pub fn nb(&self) -> usize {
        self.parent.len()
    }

    /// Whether some joint mimics another (then `nb > nv`, and the public
    /// algorithms expand q to the bodies and reduce the result).
    #[inline(always)]
    pub fn has_mimic(&self) -> bool {
        !self.body_coordinates.is_empty()
    }

    /// sha256 (hex) of what the dynamics read: the tree (parents, joint
    /// kinds), the joint placements, every body's mass, centre of mass and
    /// rotational inertia, gravity and, when the plant applies it, the joint
    /// friction. Numbers enter as 12 significant digits, with residues below
    /// 1e-12 (of a unit rotation, a metre, a body's inertia) as zero, so that
    /// the last bits of the trigonometry cannot change it between machines.
    /// Names and limits do not enter; model cards record the joint names too.
    pub fn dynamics_hash(&self) -> String {
        use sha2::{Digest, Sha256};
        let mut text = String::from("nop-dynamics/1");
        let mut put = |x: f64, floor: f64| {
            let x = if x.abs() < floor { 0.0 } else { x + 0.0 };
            text.push_str(&format!(";{x:.11e}"));
        };
        for i in 0..self.nb() {
            put(if self.parent[i] == WORLD { -1.0 } else { self.parent[i] as f64 }, 0.0);
            put(self.kind[i] as u8 as f64, 0.0);
            self.placement_rotation[i].iter().for_each(|&x| put(x, 1e-12));
            self.placement_translation[i].iter().for_each(|&x| put(x, 1e-12));
            let b = &self.inertia[i];
            put(b.mass, 0.0);
            b.com.iter().for_each(|&x| put(x, 1e-12));
            let scale = 1e-12 * b.inertia.trace().abs();
            b.inertia.iter().for_each(|&x| put(x, scale));
        }
        self.gravity.iter().for_each(|&x| put(x, 1e-12));
        if self.apply_joint_friction {
            put(self.friction_velocity, 0.0);
            self.damping.iter().chain(&self.friction).for_each(|&x| put(x, 0.0));
        }
        // Locked joints enter by name and value (an unlocked robot's hash is unchanged).
        for (name, value) in &self.locked_joints {
            text.push_str(&format!(";locked:{name:?}={:.11e}", value + 0.0));
        }
        // Mimic relations enter by name, master and numbers (a robot without them hashes as before).
        for m in &self.mimic_joints {
            text.push_str(&format!(";mimic:{:?}={:?}*{:.11e}+{:.11e}", m.name, m.joint, m.multiplier + 0.0, m.offset + 0.0));
        }
        Sha256::digest(text.as_bytes()).iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// Largest length nop accepts in a description (origins, centres of mass), m:
/// beyond it the dynamics overflow to non-finite numbers.
pub const MAX_LENGTH: f64 = 1e6;
/// Largest mass, kg, and rotational inertia entry, kg·m², nop accepts.
pub const MAX_MASS: f64 = 1e9;
/// See [`MAX_MASS`].
pub const MAX_INERTIA: f64 = 1e12;

/// Relative slack of the triangle inequality (of the largest principal moment): what rounding
/// a published inertia to a few digits may cost a thin rod or a flat plate (C = A + B).
pub const TRIANGLE_SLACK: f64 = 1e-6;

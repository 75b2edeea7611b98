//! URDF → [`Model`]: the description read (after `urdf_guard`'s scan), checked
//! (finite and bounded numbers, physical inertias, joint tags, mimic and
//! locked joints) and walked into the model's bodies.

use std::collections::HashMap;
use std::path::Path;

use crate::error::{NopError, Result};
use crate::math::spatial::{rotation_z_to, rpy_to_matrix, Mat3, Vec3};
use crate::robot::model::{
    BodyCoordinate, BodyInertia, JointKind, MimicJoint, Model, DEFAULT_GRAVITY, MAX_INERTIA, MAX_LENGTH, MAX_MASS, TRIANGLE_SLACK, WORLD,
};

impl Model {
    /// Load a URDF file.
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<Model> {
        Self::from_urdf_file_locked(path, &[])
    }

    /// Load a URDF file with `locked` joints held at the given values (rad
    /// or m), as Pinocchio's `buildReducedModel`: a locked joint is a fixed
    /// joint at that position, so `nv` drops by one for each. A name that is
    /// no joint of the description, a fixed joint, a repeated name, or a value
    /// that is non-finite or outside the joint's limits is a
    /// [`NopError::Config`] on field `locked_joints` naming the joint.
    pub fn from_urdf_file_locked(path: impl AsRef<Path>, locked: &[(String, f64)]) -> Result<Model> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| NopError::urdf(&name, format!("cannot read file: {e}")))?;
        let mut model = Self::from_urdf_str_named(&text, &name, locked)?;
        model.source = std::fs::canonicalize(path).map(|p| p.display().to_string()).unwrap_or(name);
        Ok(model)
    }

    /// Load a URDF description from a string.
    pub fn from_urdf_str(text: &str) -> Result<Model> {
        Self::from_urdf_str_named(text, "<string>", &[])
    }

    /// Load a URDF description from a string with `locked` joints (see
    /// [`Model::from_urdf_file_locked`]).
    pub fn from_urdf_str_locked(text: &str, locked: &[(String, f64)]) -> Result<Model> {
        Self::from_urdf_str_named(text, "<string>", locked)
    }

    fn from_urdf_str_named(text: &str, source_name: &str, locked: &[(String, f64)]) -> Result<Model> {
        let err = |message: String| NopError::urdf(source_name, message);
        let scan = crate::robot::urdf_guard::scan(text).map_err(err)?;
        // Appearance never enters the dynamics: removed before deserialising, so that a malformed
        // one (an empty <texture/>, a mesh without a file) is a warning, not a refusal.
        let robot = urdf_rs::read_from_string(&scan.without_appearance(text)).map_err(|e| err(format!("cannot parse: {e}")))?;
        let locks = check_locks(&robot, locked)?;
        let tag_warnings = check_joint_tags(&robot, &scan).map_err(err)?;
        let mimics = check_mimics(&robot, &locks, source_name)?;
        let mut model = build(&robot, &locks, &mimics).map_err(err)?;
        model.warnings.extend(tag_warnings);
        model.locked_joints = locked.to_vec();
        model.locked_joints.sort_by(|a, b| a.0.cmp(&b.0));
        // A continuous joint without <limit> has no effort or velocity limit (Pinocchio: +∞), not 0.
        for j in 0..model.nv() {
            if scan.joints.get(&model.joint_names[j]).is_some_and(|t| !t.limit) {
                model.effort_limits[j] = f64::INFINITY;
                model.velocity_limits[j] = f64::INFINITY;
            }
        }
        model.warnings.extend(appearance_warnings(text, &scan));
        model.source = source_name.to_string();
        Ok(model)
    }
}

/// One sentence for each appearance element that the deserialiser would have
/// refused, naming its link or material.
fn appearance_warnings(text: &str, scan: &crate::robot::urdf_guard::Scan) -> Vec<String> {
    let mut out = Vec::new();
    for a in &scan.appearance {
        let fragment = &text[a.range.clone()];
        let probe = if a.tag == "material" {
            format!(r#"<robot name="probe">{fragment}<link name="probe"/></robot>"#)
        } else {
            format!(r#"<robot name="probe"><link name="probe">{fragment}</link></robot>"#)
        };
        if let Err(e) = urdf_rs::read_from_string(&probe) {
            let whose =
                if a.tag == "material" { format!("material '{}'", a.owner) } else { format!("a <{}> of link '{}'", a.tag, a.owner) };
            out.push(format!("{whose} is malformed ({e}) and was ignored: visuals, collisions and materials do not enter the dynamics"));
        }
    }
    out
}

fn check_finite(values: &[f64], what: impl Fn() -> String) -> std::result::Result<(), String> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(v) => Err(format!("{} contains a non-finite number ({v})", what())),
        None => Ok(()),
    }
}

/// Finite and at most `max` in magnitude.
fn check_bounded(values: &[f64], max: f64, unit: &str, what: impl Fn() -> String) -> std::result::Result<(), String> {
    check_finite(values, &what)?;
    match values.iter().find(|v| v.abs() > max) {
        Some(v) => Err(format!("{} = {values:?}: {v} is beyond ±{max:e} {unit}, where the dynamics overflow", what())),
        None => Ok(()),
    }
}

/// What the deserialiser does not report: a missing `<limit>` on a revolute or
/// prismatic joint (URDF requires one; it would read as limits 0), and a
/// `<mimic>` on a fixed joint (a warning: it has nothing to act on).
fn check_joint_tags(robot: &urdf_rs::Robot, scan: &crate::robot::urdf_guard::Scan) -> std::result::Result<Vec<String>, String> {
    use urdf_rs::JointType as J;
    let mut warnings = Vec::new();
    for joint in &robot.joints {
        let Some(tags) = scan.joints.get(&joint.name) else { continue };
        if let (Some(of), J::Fixed) = (&tags.mimic, &joint.joint_type) {
            // A fixed joint is no coordinate: its <mimic> has nothing to act on (Pinocchio ignores it too).
            warnings.push(format!(
                "fixed joint '{}' has a <mimic> of joint '{of}', which was ignored: a fixed joint does not move",
                joint.name
            ));
            continue;
        }
        if matches!(joint.joint_type, J::Revolute | J::Prismatic) && !tags.limit {
            return Err(format!(
                "joint '{}' ({:?}) has no <limit>: URDF requires lower, upper, effort and velocity for revolute and prismatic joints \
                 (use type=\"continuous\" for an unlimited revolute joint)",
                joint.name, joint.joint_type
            ));
        }
    }
    Ok(warnings)
}

/// The mimic joints of the description: each movable joint with a `<mimic>`
/// that is not locked (a locked joint is no coordinate: its value is the one
/// given). Its master must be an independent movable joint of the
/// description (not missing, itself, fixed or a mimic joint: chains are
/// refused, not resolved), and its multiplier finite and non-zero, its offset
/// finite: a [`NopError::Urdf`] naming the joint otherwise. A locked master
/// whose mimic joint is not locked is a [`NopError::Config`] on
/// `locked_joints['MASTER']`. In the description's order.
/// What to do about the mimic chain that starts at `joint`: follow it to its
/// independent joint and give the one mimic tag that replaces the chain
/// (q = m·q_root + o, the multipliers multiplied and the offsets carried),
/// or, when the chain comes back on itself, say that one joint of the cycle
/// must be independent.
fn chain_advice(robot: &urdf_rs::Robot, joint: &urdf_rs::Joint, is_mimic: &dyn Fn(&urdf_rs::Joint) -> bool) -> String {
    let (mut names, mut multiplier, mut offset) = (vec![joint.name.as_str()], 1.0, 0.0);
    let mut current = joint;
    while let Some(tag) = current.mimic.as_ref().filter(|_| is_mimic(current)) {
        // q_current = m·q_master + o, so the chain so far is (multiplier·m)·q_master + (multiplier·o + offset).
        let (m, o) = (tag.multiplier.unwrap_or(1.0), tag.offset.unwrap_or(0.0));
        offset += multiplier * o;
        multiplier *= m;
        if names.contains(&tag.joint.as_str()) {
            names.push(&tag.joint);
            return format!(
                "the mimic tags form a cycle, {}: one of these joints must be independent (remove its <mimic>)",
                names.join(" → ")
            );
        }
        let Some(master) = robot.joints.iter().find(|j| j.name == tag.joint) else { break };
        names.push(&master.name);
        current = master;
    }
    format!(
        "make '{}' mimic '{}' directly: <mimic joint=\"{}\" multiplier=\"{multiplier}\" offset=\"{offset}\"/>",
        joint.name, current.name, current.name
    )
}

fn check_mimics(robot: &urdf_rs::Robot, locks: &HashMap<&str, f64>, source_name: &str) -> Result<Vec<MimicJoint>> {
    use urdf_rs::JointType as J;
    let movable = |j: &urdf_rs::Joint| !matches!(j.joint_type, J::Fixed);
    let is_mimic = |j: &urdf_rs::Joint| j.mimic.is_some() && movable(j) && !locks.contains_key(j.name.as_str());
    let mut out = Vec::new();
    for joint in robot.joints.iter().filter(|j| is_mimic(j)) {
        let tag = joint.mimic.as_ref().expect("is_mimic");
        let err = |why: String| NopError::urdf(source_name, format!("joint '{}' mimics joint '{}'{why}", joint.name, tag.joint));
        let Some(master) = robot.joints.iter().find(|j| j.name == tag.joint) else {
            return Err(err(", which does not exist in the description".into()));
        };
        if master.name == joint.name {
            return Err(err(": a joint cannot mimic itself".into()));
        }
        if !movable(master) {
            return Err(err(", which is fixed: a mimic joint follows a movable joint".into()));
        }
        if let Some(of) = master.mimic.as_ref().filter(|_| is_mimic(master)) {
            return Err(err(format!(
                ", which itself mimics joint '{}': mimic chains are not supported ({})",
                of.joint,
                chain_advice(robot, joint, &is_mimic)
            )));
        }
        let (multiplier, offset) = (tag.multiplier.unwrap_or(1.0), tag.offset.unwrap_or(0.0));
        if !multiplier.is_finite() || multiplier == 0.0 {
            return Err(err(format!(" with multiplier {multiplier}: expected a finite, non-zero number")));
        }
        if !offset.is_finite() {
            return Err(err(format!(" with offset {offset}: expected a finite number (rad or m)")));
        }
        if let Some(value) = locks.get(master.name.as_str()) {
            return Err(NopError::Config {
                field: format!("locked_joints['{}']", master.name),
                value: format!("{value}"),
                expected: format!(
                    "joint '{}' locked too, or '{}' left free: joint '{}' mimics it (its value would be {multiplier} · {value} + {offset} = {})",
                    joint.name,
                    master.name,
                    joint.name,
                    multiplier * value + offset
                ),
            });
        }
        out.push(MimicJoint { name: joint.name.clone(), joint: master.name.clone(), multiplier, offset });
    }
    Ok(out)
}

/// A physical inertia is positive semi-definite; otherwise M(q) can have
/// negative eigenvalues. Round-off (eigenvalues above −1e-12 of the largest,
/// or above −1e-15 kg·m²) passes.
fn not_positive_semidefinite(link: &urdf_rs::Link) -> Option<String> {
    let i = &link.inertial.inertia;
    let local = Mat3::new(i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz);
    let eigen = local.symmetric_eigenvalues();
    let scale = eigen.iter().fold(0.0_f64, |m, e| m.max(e.abs()));
    let e = eigen.iter().find(|&&e| e < -1e-12 * scale - 1e-15)?;
    Some(format!(
        "link '{}' inertia (ixx {}, iyy {}, izz {}, ixy {}, ixz {}, iyz {}) is not positive definite: eigenvalue {e:.6e} kg·m², \
         which no rigid body has (the mass matrix M(q) could lose positive definiteness)",
        link.name, i.ixx, i.iyy, i.izz, i.ixy, i.ixz, i.iyz
    ))
}

/// What a user can do about a link whose inertia is refused (appended to the refusal).
const INERTIA_ADVICE: &str = "Fix the link's <inertia> in the URDF: a body's principal moments are ≥ 0 and satisfy the \
     triangle inequality (take them from its CAD model, or estimate them as a box or cylinder of its mass and size). If the \
     link's motion does not matter to you, remove the link, or lock every joint between it and the base \
     (Robot.from_urdf(path, locked_joints={name: value}), --lock NAME=VALUE): welded to the fixed base, its inertia does \
     not enter the dynamics";

/// A rigid body's principal moments A ≤ B ≤ C (about its centre of mass) satisfy C ≤ A + B.
/// Published descriptions break it (the xArm6's link2 and link3); Pinocchio accepts such a link
/// and nop keeps it as written, naming it: one sentence with the margin A + B − C, kg·m².
fn triangle_violation(link: &urdf_rs::Link) -> Option<String> {
    let i = &link.inertial.inertia;
    let local = Mat3::new(i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz);
    let e = local.symmetric_eigenvalues();
    let mut m = [e[0], e[1], e[2]];
    m.sort_by(f64::total_cmp);
    let margin = m[0] + m[1] - m[2];
    (margin < -TRIANGLE_SLACK * m[2]).then(|| {
        format!(
            "link '{}' inertia violates the triangle inequality of a rigid body's principal moments: A = {:.6e}, \
             B = {:.6e}, C = {:.6e} kg·m², A + B − C = {margin:.3e} kg·m² (a rigid body has C ≤ A + B); kept as written, \
             as Pinocchio does (MuJoCo refuses it unless it rebalances the inertia)",
            link.name, m[0], m[1], m[2]
        )
    })
}

fn link_inertia(link: &urdf_rs::Link) -> std::result::Result<BodyInertia, String> {
    let inl = &link.inertial;
    let i = &inl.inertia;
    check_bounded(&[inl.mass.value], MAX_MASS, "kg", || format!("link '{}' mass", link.name))?;
    check_bounded(&[i.ixx, i.ixy, i.ixz, i.iyy, i.iyz, i.izz], MAX_INERTIA, "kg·m²", || format!("link '{}' inertia", link.name))?;
    check_bounded(&inl.origin.xyz.0, MAX_LENGTH, "m", || format!("link '{}' inertial origin xyz", link.name))?;
    check_finite(&inl.origin.rpy.0, || format!("link '{}' inertial origin rpy", link.name))?;
    if inl.mass.value < 0.0 {
        return Err(format!("link '{}' has negative mass {}", link.name, inl.mass.value));
    }
    let local = Mat3::new(i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz);
    let [r, p, y] = inl.origin.rpy.0;
    let rot = rpy_to_matrix(r, p, y);
    Ok(BodyInertia { mass: inl.mass.value, com: Vec3::from(inl.origin.xyz.0), inertia: rot * local * rot.transpose() })
}

/// A pending attachment while walking the tree: the parent body, and the pose
/// of the current URDF link frame relative to that body's URDF link frame.
struct Frame {
    body: usize,
    rot: Mat3,
    pos: Vec3,
}

/// The description's links and joints as a checked tree of indices.
struct Tree<'r> {
    /// Link index by name.
    link_index: HashMap<&'r str, usize>,
    /// Child joints of each link, by joint name (byte order): the order in
    /// which Pinocchio (through urdfdom's name-keyed maps) visits them.
    children: Vec<Vec<usize>>,
    /// The one link without a parent joint.
    root: usize,
}

/// Build the [`Model`]: check the tree, then walk it from the root, then check
/// that every link was reached and every movable joint moves some mass.
fn build(robot: &urdf_rs::Robot, locks: &HashMap<&str, f64>, mimics: &[MimicJoint]) -> std::result::Result<Model, String> {
    let tree = Tree::of(robot)?;
    let inertias = robot.links.iter().map(link_inertia).collect::<std::result::Result<Vec<_>, _>>()?;
    let mut m = empty_model(robot.name.clone());
    let body_of = walk(robot, &tree, &inertias, locks, &mut m);
    if let Some(l) = body_of.iter().position(Option::is_none) {
        return Err(format!(
            "link '{}' is not connected to the root '{}': the description has a loop",
            robot.links[l].name, robot.links[tree.root].name
        ));
    }
    // An impossible inertia is refused where it enters the dynamics; on a link welded to the
    // fixed base (the root and its fixed descendants) it never does, as in Pinocchio.
    for (link, &body) in robot.links.iter().zip(&body_of) {
        if let Some(problem) = not_positive_semidefinite(link) {
            if body != Some(WORLD) {
                return Err(format!("{problem}. {INERTIA_ADVICE}"));
            }
            m.warnings
                .push(format!("{problem}; ignored: the link is welded to the fixed base, so its inertia does not enter the dynamics"));
        } else if body != Some(WORLD) {
            m.warnings.extend(triangle_violation(link));
        }
    }
    if mimics.is_empty() {
        check_subtree_masses(&m)?;
    } else {
        reduce_to_independent(&mut m, mimics)?;
    }
    Ok(m)
}

/// Number the independent joints' bodies as the coordinates, map each mimic
/// joint's body onto its master's coordinate, keep the per-coordinate fields
/// of the independent joints only, and check that every coordinate moves
/// some mass (the bodies of a coordinate together: M_r = Gᵀ M G is then
/// positive definite).
fn reduce_to_independent(m: &mut Model, mimics: &[MimicJoint]) -> std::result::Result<(), String> {
    let nb = m.nb();
    let mimic_of = |name: &str| mimics.iter().find(|x| x.name == name);
    let mut coordinate_of_body = vec![usize::MAX; nb];
    let mut independent = Vec::with_capacity(nb);
    for (b, name) in m.joint_names.iter().enumerate() {
        if mimic_of(name).is_none() {
            coordinate_of_body[b] = independent.len();
            independent.push(b);
        }
    }
    let body_of = |name: &str| m.joint_names.iter().position(|n| n == name);
    let mut coordinates = Vec::with_capacity(nb);
    for b in 0..nb {
        coordinates.push(match mimic_of(&m.joint_names[b]) {
            None => BodyCoordinate { coordinate: coordinate_of_body[b], multiplier: 1.0, offset: 0.0 },
            Some(x) => {
                // check_mimics made the master an independent movable joint; the walk made it a body.
                let master = body_of(&x.joint)
                    .ok_or_else(|| format!("joint '{}' mimics joint '{}', which is no body of the tree", x.name, x.joint))?;
                BodyCoordinate { coordinate: coordinate_of_body[master], multiplier: x.multiplier, offset: x.offset }
            }
        });
    }
    // Every coordinate must move some mass, or forward dynamics is singular.
    let mut subtree_mass: Vec<f64> = m.inertia.iter().map(|b| b.mass).collect();
    for i in (0..nb).rev() {
        if m.parent[i] != WORLD {
            subtree_mass[m.parent[i]] += subtree_mass[i];
        }
    }
    for (k, &b) in independent.iter().enumerate() {
        if !coordinates.iter().zip(&subtree_mass).any(|(c, &mass)| c.coordinate == k && mass > 0.0) {
            return Err(format!(
                "movable joint '{}' has no mass in its subtree (link '{}' and below) nor in its mimic joints' subtrees; forward dynamics would be singular",
                m.joint_names[b], m.link_names[b]
            ));
        }
    }
    // A mimic joint's own <dynamics> is dropped with its coordinate: the plant's joint friction
    // (with_joint_friction) acts on the coordinates, with the independent joints' values.
    let keep = |v: &mut Vec<f64>| *v = independent.iter().map(|&b| v[b]).collect();
    keep(&mut m.lower_limits);
    keep(&mut m.upper_limits);
    keep(&mut m.velocity_limits);
    keep(&mut m.effort_limits);
    keep(&mut m.damping);
    keep(&mut m.friction);
    m.mimic_joints = m.joint_names.iter().filter_map(|name| mimic_of(name).cloned()).collect();
    m.joint_names = independent.iter().map(|&b| m.joint_names[b].clone()).collect();
    m.body_coordinates = coordinates;
    Ok(())
}

impl<'r> Tree<'r> {
    /// Index the links and connect them through the joints, checking each
    /// joint as it comes (so errors name the first bad joint in file order).
    fn of(robot: &'r urdf_rs::Robot) -> std::result::Result<Tree<'r>, String> {
        let link_index = index_links(robot)?;
        let mut parent_joint: Vec<Option<usize>> = vec![None; robot.links.len()];
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); robot.links.len()];
        let mut joint_seen: HashMap<&str, ()> = HashMap::new();
        for (j, joint) in robot.joints.iter().enumerate() {
            if joint_seen.insert(joint.name.as_str(), ()).is_some() {
                return Err(format!("joint '{}' is defined twice", joint.name));
            }
            let p = *link_index
                .get(joint.parent.link.as_str())
                .ok_or_else(|| format!("joint '{}' names parent link '{}', which does not exist", joint.name, joint.parent.link))?;
            let c = *link_index
                .get(joint.child.link.as_str())
                .ok_or_else(|| format!("joint '{}' names child link '{}', which does not exist", joint.name, joint.child.link))?;
            if let Some(other) = parent_joint[c] {
                return Err(format!(
                    "link '{}' is the child of two joints ('{}' and '{}'): the description has a loop, which is not a tree",
                    joint.child.link, robot.joints[other].name, joint.name
                ));
            }
            check_joint(joint)?;
            parent_joint[c] = Some(j);
            children[p].push(j);
        }
        let root = single_root(robot, &parent_joint)?;
        for c in &mut children {
            c.sort_by(|&a, &b| robot.joints[a].name.as_bytes().cmp(robot.joints[b].name.as_bytes()));
        }
        Ok(Tree { link_index, children, root })
    }
}

/// Link index by name; a robot needs at least one link, each named once.
fn index_links(robot: &urdf_rs::Robot) -> std::result::Result<HashMap<&str, usize>, String> {
    let mut link_index: HashMap<&str, usize> = HashMap::new();
    for (i, link) in robot.links.iter().enumerate() {
        if link_index.insert(link.name.as_str(), i).is_some() {
            return Err(format!("link '{}' is defined twice", link.name));
        }
    }
    if robot.links.is_empty() {
        return Err("the robot has no links".into());
    }
    Ok(link_index)
}

/// One joint's own values: a supported type, a finite origin, and for a
/// movable joint a non-zero axis, ordered limits and finite dynamics.
fn check_joint(joint: &urdf_rs::Joint) -> std::result::Result<(), String> {
    use urdf_rs::JointType as J;
    match joint.joint_type {
        J::Revolute | J::Continuous | J::Prismatic | J::Fixed => {}
        J::Floating | J::Planar | J::Spherical => {
            return Err(format!(
                "joint '{}' has type {:?}, which is not supported (expected revolute, continuous, prismatic or fixed)",
                joint.name, joint.joint_type
            ))
        }
    }
    check_bounded(&joint.origin.xyz.0, MAX_LENGTH, "m", || format!("joint '{}' origin xyz", joint.name))?;
    check_finite(&joint.origin.rpy.0, || format!("joint '{}' origin rpy", joint.name))?;
    if joint.joint_type == J::Fixed {
        return Ok(());
    }
    check_finite(&joint.axis.xyz.0, || format!("joint '{}' axis", joint.name))?;
    let a = Vec3::from(joint.axis.xyz.0);
    if a.norm() < 1e-12 {
        return Err(format!("joint '{}' has a zero axis", joint.name));
    }
    let l = &joint.limit;
    if joint.joint_type != J::Continuous {
        check_finite(&[l.lower, l.upper], || format!("joint '{}' limit lower/upper", joint.name))?;
        if l.lower > l.upper {
            return Err(format!("joint '{}' has limit lower {} > upper {}", joint.name, l.lower, l.upper));
        }
    }
    for (v, what) in [(l.effort, "effort"), (l.velocity, "velocity")] {
        if v.is_nan() || v < 0.0 {
            return Err(format!("joint '{}' has limit {what} = {v}, expected a number ≥ 0", joint.name));
        }
    }
    if let Some(d) = &joint.dynamics {
        check_finite(&[d.damping, d.friction], || format!("joint '{}' dynamics", joint.name))?;
    }
    Ok(())
}

/// The one link without a parent joint (none means a loop; several, a forest).
fn single_root(robot: &urdf_rs::Robot, parent_joint: &[Option<usize>]) -> std::result::Result<usize, String> {
    let roots: Vec<usize> = (0..robot.links.len()).filter(|&l| parent_joint[l].is_none()).collect();
    match roots.len() {
        0 => Err("every link has a parent joint: the description has a loop and no root".into()),
        1 => Ok(roots[0]),
        _ => {
            let names: Vec<&str> = roots.iter().map(|&l| robot.links[l].name.as_str()).collect();
            Err(format!("the description has {} root links ({}); expected one tree", names.len(), names.join(", ")))
        }
    }
}

/// A model with no bodies yet and the defaults (gravity, no friction), for [`walk`] to fill.
fn empty_model(name: String) -> Model {
    Model {
        name,
        parent: vec![],
        kind: vec![],
        placement_rotation: vec![],
        placement_translation: vec![],
        inertia: vec![],
        link_rotation: vec![],
        joint_names: vec![],
        link_names: vec![],
        lower_limits: vec![],
        upper_limits: vec![],
        velocity_limits: vec![],
        effort_limits: vec![],
        damping: vec![],
        friction: vec![],
        gravity: Vec3::from(DEFAULT_GRAVITY),
        apply_joint_friction: false,
        friction_velocity: 0.1,
        modifications: vec![],
        source: String::new(),
        warnings: vec![],
        locked_joints: vec![],
        mimic_joints: vec![],
        body_coordinates: vec![],
    }
}

/// Depth-first walk from the root adding one body per movable joint and
/// merging every link's inertia into its body; returns the body each link
/// was merged into ([`WORLD`] for links welded to the base, `None` for links
/// it did not reach).
/// A body is numbered when it is reached, so every subtree is a contiguous
/// block of bodies and parents come before children.
///
/// The coordinate order is Pinocchio's (`buildModelFromUrdf`): pre-order from
/// the root, the child joints of each link taken in byte order of their names,
/// and a fixed joint walked through in its place in that order (its child
/// link's own children are numbered there, before the next sibling).
///
/// A locked joint is walked as a fixed joint whose origin is composed with the
/// joint's motion at its locked value.
fn walk(
    robot: &urdf_rs::Robot,
    tree: &Tree<'_>,
    inertias: &[BodyInertia],
    locks: &HashMap<&str, f64>,
    m: &mut Model,
) -> Vec<Option<usize>> {
    enum Step {
        /// Merge `link` into `frame.body` and walk its child joints.
        Visit(usize, Frame),
        /// Create the body of movable joint `j`, hanging from `frame`.
        Body(usize, Frame),
    }
    let mut visited = vec![None; robot.links.len()];
    let mut stack = vec![Step::Visit(tree.root, Frame { body: WORLD, rot: Mat3::identity(), pos: Vec3::zeros() })];
    while let Some(step) = stack.pop() {
        let (link, frame) = match step {
            Step::Visit(link, frame) => (link, frame),
            Step::Body(j, frame) => {
                let joint = &robot.joints[j];
                let body = push_body(m, joint, &frame);
                // The child link is this body's frame itself.
                (tree.link_index[joint.child.link.as_str()], Frame { body, rot: Mat3::identity(), pos: Vec3::zeros() })
            }
        };
        visited[link] = Some(frame.body);
        if frame.body != WORLD {
            // The body's own link (identity pose) or a fixed descendant: merge its inertia into
            // the body, first in the body's URDF link frame, then in nop's body frame (rotated by Q).
            let q = m.link_rotation[frame.body];
            let part = inertias[link].transformed(&(q.transpose() * frame.rot), &(q.transpose() * frame.pos));
            m.inertia[frame.body] = m.inertia[frame.body].combined(&part);
        }
        // Push children in reverse so that the first child joint is walked first.
        for &j in tree.children[link].iter().rev() {
            let joint = &robot.joints[j];
            let [r, p, y] = joint.origin.rpy.0;
            // Pose of the joint frame relative to the parent body's URDF link frame.
            let rot = frame.rot * rpy_to_matrix(r, p, y);
            let pos = frame.rot * Vec3::from(joint.origin.xyz.0) + frame.pos;
            let at = Frame { body: frame.body, rot, pos };
            if let Some(&value) = locks.get(joint.name.as_str()) {
                // The child link's pose at the locked value: the joint's motion after its origin.
                let axis = Vec3::from(joint.axis.xyz.0).normalize();
                let at = if joint.joint_type == urdf_rs::JointType::Prismatic {
                    Frame { body: at.body, pos: at.pos + at.rot * axis * value, rot: at.rot }
                } else {
                    Frame { body: at.body, rot: at.rot * axis_angle(&axis, value), pos: at.pos }
                };
                stack.push(Step::Visit(tree.link_index[joint.child.link.as_str()], at));
            } else if joint.joint_type == urdf_rs::JointType::Fixed {
                stack.push(Step::Visit(tree.link_index[joint.child.link.as_str()], at));
            } else {
                stack.push(Step::Body(j, at));
            }
        }
    }
    visited
}

/// Append the body of movable `joint`, hanging from `frame`, with no mass yet
/// (its links' inertias are merged in as the walk reaches them); returns its index.
fn push_body(m: &mut Model, joint: &urdf_rs::Joint, frame: &Frame) -> usize {
    let kind = match joint.joint_type {
        urdf_rs::JointType::Revolute => JointKind::Revolute,
        urdf_rs::JointType::Continuous => JointKind::Continuous,
        _ => JointKind::Prismatic,
    };
    let axis = Vec3::from(joint.axis.xyz.0).normalize();
    let q_child = rotation_z_to(&axis);
    let q_parent = if frame.body == WORLD { Mat3::identity() } else { m.link_rotation[frame.body] };
    let body = m.parent.len();
    m.parent.push(frame.body);
    m.kind.push(kind);
    m.placement_rotation.push(q_parent.transpose() * frame.rot * q_child);
    m.placement_translation.push(q_parent.transpose() * frame.pos);
    m.inertia.push(BodyInertia::zero());
    m.link_rotation.push(q_child);
    m.joint_names.push(joint.name.clone());
    m.link_names.push(joint.child.link.clone());
    let l = &joint.limit;
    let (lo, hi) = if kind == JointKind::Continuous { (f64::NEG_INFINITY, f64::INFINITY) } else { (l.lower, l.upper) };
    m.lower_limits.push(lo);
    m.upper_limits.push(hi);
    m.velocity_limits.push(l.velocity);
    m.effort_limits.push(l.effort);
    let (d, f) = joint.dynamics.as_ref().map(|d| (d.damping, d.friction)).unwrap_or((0.0, 0.0));
    m.damping.push(d);
    m.friction.push(f);
    body
}

/// Every movable joint must move some mass, or forward dynamics is singular.
fn check_subtree_masses(m: &Model) -> std::result::Result<(), String> {
    let mut subtree_mass: Vec<f64> = m.inertia.iter().map(|b| b.mass).collect();
    for i in (0..m.nv()).rev() {
        if subtree_mass[i] <= 0.0 {
            return Err(format!(
                "movable joint '{}' has no mass in its subtree (link '{}' and below); forward dynamics would be singular",
                m.joint_names[i], m.link_names[i]
            ));
        }
        if m.parent[i] != WORLD {
            subtree_mass[m.parent[i]] += subtree_mass[i];
        }
    }
    Ok(())
}

/// Rotation by `angle` about the unit `axis` (Rodrigues).
fn axis_angle(axis: &Vec3, angle: f64) -> Mat3 {
    let k = crate::math::spatial::skew(axis);
    Mat3::identity() + k * angle.sin() + k * k * (1.0 - angle.cos())
}

/// Check the joints to lock against the description: each a movable joint of
/// it, named once, at a finite value within its limits.
fn check_locks<'a>(robot: &urdf_rs::Robot, locked: &'a [(String, f64)]) -> Result<HashMap<&'a str, f64>> {
    use urdf_rs::JointType as J;
    let bad = |name: &str, value: f64, expected: String| NopError::Config {
        field: format!("locked_joints['{name}']"),
        value: format!("{value}"),
        expected,
    };
    let movable: Vec<&str> = robot
        .joints
        .iter()
        .filter(|j| matches!(j.joint_type, J::Revolute | J::Continuous | J::Prismatic))
        .map(|j| j.name.as_str())
        .collect();
    let mut locks = HashMap::new();
    for (name, value) in locked {
        let Some(joint) = robot.joints.iter().find(|j| &j.name == name) else {
            return Err(bad(
                name,
                *value,
                format!("a movable joint of robot '{}': it has no joint '{name}' (its movable joints: {})", robot.name, movable.join(", ")),
            ));
        };
        match &joint.joint_type {
            J::Revolute | J::Continuous | J::Prismatic => {}
            J::Fixed => return Err(bad(name, *value, format!("a movable joint: joint '{name}' is fixed already"))),
            other => return Err(bad(name, *value, format!("a revolute, continuous or prismatic joint: joint '{name}' is {other:?}"))),
        }
        if !value.is_finite() {
            return Err(bad(name, *value, format!("a finite position of joint '{name}' (rad or m)")));
        }
        let l = &joint.limit;
        if joint.joint_type != J::Continuous && !(l.lower <= *value && *value <= l.upper) {
            return Err(bad(
                name,
                *value,
                format!("a position of joint '{name}' within its limits [{}, {}] (lower, upper from the URDF)", l.lower, l.upper),
            ));
        }
        if locks.insert(name.as_str(), *value).is_some() {
            return Err(bad(name, *value, format!("each joint locked once: joint '{name}' is named twice")));
        }
    }
    Ok(locks)
}

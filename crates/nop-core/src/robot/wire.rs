//! A robot as text, to rebuild it bit for bit in another process: what a
//! Ray worker receives for a URDF robot, a locked one or a modified one
//! (payloads, scaled inertias, friction, identified parameters).
//!
//! The text is YAML (via `serde_norway`): every field of [`Model`], with each
//! f64 written as its shortest exact decimal (and `.inf` for an unlimited
//! joint), so that parsing it back gives the same bits, plus the sender's
//! [`Model::dynamics_hash`]. [`Model::from_wire`] recomputes the hash and
//! refuses a mismatch: a worker that rebuilt another robot (another nop
//! version, a damaged message) fails instead of producing other data.

use serde::{Deserialize, Serialize};

use crate::error::{NopError, Result};
use crate::robot::model::Model;

/// The format's name and version, first in every text.
pub const WIRE_FORMAT: &str = "nop-robot-wire/1";

#[derive(Serialize)]
struct WireOut<'a> {
    format: &'a str,
    dynamics_hash: String,
    model: &'a Model,
}

#[derive(Deserialize)]
struct WireIn {
    format: String,
    dynamics_hash: String,
    model: Model,
}

impl Model {
    /// This robot as text for [`Model::from_wire`] (every field, exactly).
    pub fn to_wire(&self) -> String {
        let out = WireOut { format: WIRE_FORMAT, dynamics_hash: self.dynamics_hash(), model: self };
        // A Model holds only numbers, strings and sequences: serialising it cannot fail.
        serde_norway::to_string(&out).expect("a Model serialises")
    }

    /// The robot of a [`Model::to_wire`] text, checked: the format, the
    /// shape of every per-body and per-joint field, and the dynamics hash
    /// recomputed against the one sent.
    pub fn from_wire(text: &str) -> Result<Model> {
        let bad = |message: String| NopError::config("robot", "<wire text>", message);
        let wire: WireIn =
            serde_norway::from_str(text).map_err(|e| bad(format!("a robot written by Robot.to_wire ({WIRE_FORMAT}): {e}")))?;
        if wire.format != WIRE_FORMAT {
            return Err(bad(format!("format {WIRE_FORMAT}, not '{}' (another nop version wrote it)", wire.format)));
        }
        let m = wire.model;
        // Per body: the tree. Per coordinate: the joints' names, limits and
        // friction (fewer than the bodies when some joints mimic others).
        let (bodies, coordinates) = (m.parent.len(), m.joint_names.len());
        let per_body = [
            ("kind", m.kind.len()),
            ("placement_rotation", m.placement_rotation.len()),
            ("placement_translation", m.placement_translation.len()),
            ("inertia", m.inertia.len()),
            ("link_rotation", m.link_rotation.len()),
            ("link_names", m.link_names.len()),
        ];
        if let Some((field, len)) = per_body.iter().find(|(_, len)| *len != bodies) {
            return Err(bad(format!("{bodies} entries in {field} (one per body), not {len}")));
        }
        let per_coordinate = [
            ("lower_limits", m.lower_limits.len()),
            ("upper_limits", m.upper_limits.len()),
            ("velocity_limits", m.velocity_limits.len()),
            ("effort_limits", m.effort_limits.len()),
            ("damping", m.damping.len()),
            ("friction", m.friction.len()),
        ];
        if let Some((field, len)) = per_coordinate.iter().find(|(_, len)| *len != coordinates) {
            return Err(bad(format!("{coordinates} entries in {field} (one per coordinate), not {len}")));
        }
        let mapped = m.body_coordinates.is_empty() && coordinates == bodies
            || m.body_coordinates.len() == bodies && m.body_coordinates.iter().all(|c| c.coordinate < coordinates);
        if !mapped {
            return Err(bad(format!("body_coordinates naming one of the {coordinates} coordinates for each of the {bodies} bodies")));
        }
        if let Some(i) = m.parent.iter().enumerate().position(|(i, &p)| p != crate::robot::model::WORLD && p >= i) {
            return Err(bad(format!("parent[{i}] = {} before body {i} (bodies are numbered parents first)", m.parent[i])));
        }
        let hash = m.dynamics_hash();
        if hash != wire.dynamics_hash {
            return Err(bad(format!(
                "dynamics_hash {} as sent, rebuilt {hash}: the robot did not survive the transfer (another nop version?)",
                wire.dynamics_hash
            )));
        }
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_modified_robot_comes_back_bit_for_bit() {
        let base = crate::robot::bundled::xarm6();
        let robot = base.with_payload(1.5, [0.01, -0.02, 0.05], [[1e-3, 0.0, 0.0], [0.0, 2e-3, 0.0], [0.0, 0.0, 1.5e-3]], None).unwrap();
        let back = Model::from_wire(&robot.to_wire()).unwrap();
        assert_eq!(back.dynamics_hash(), robot.dynamics_hash());
        assert_eq!(format!("{back:?}"), format!("{robot:?}"));
        // Unlimited joints survive as infinities.
        let mut open = robot.clone();
        open.upper_limits[0] = f64::INFINITY;
        open.lower_limits[0] = f64::NEG_INFINITY;
        let back = Model::from_wire(&open.to_wire()).unwrap();
        assert_eq!(back.upper_limits[0], f64::INFINITY);
        assert_eq!(back.lower_limits[0], f64::NEG_INFINITY);
    }

    #[test]
    fn a_damaged_text_is_refused_naming_what() {
        let text = crate::robot::bundled::xarm6().to_wire();
        let err = Model::from_wire(&text.replacen(WIRE_FORMAT, "nop-robot-wire/0", 1)).unwrap_err().to_string();
        assert!(err.contains("nop-robot-wire/0"), "{err}");
        // A changed mass: the hash sent no longer matches the robot rebuilt.
        let mass = format!("mass: {}", crate::robot::bundled::xarm6().inertia[2].mass);
        assert!(text.contains(&mass), "{text}");
        let err = Model::from_wire(&text.replacen(&mass, "mass: 9.5", 1)).unwrap_err().to_string();
        assert!(err.contains("dynamics_hash"), "{err}");
        let err = Model::from_wire("not: [a robot").unwrap_err().to_string();
        assert!(err.contains("Robot.to_wire"), "{err}");
    }
}

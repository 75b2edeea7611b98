//! Robot descriptions bundled with nop.

use crate::robot::model::Model;

/// nop's own URDF description of the UFactory xArm6 (6 revolute joints),
/// written from its published physical parameters; the same file ships in the
/// Python package.
pub const XARM6_URDF: &str = include_str!("../../../../python/nop/data/xarm6.urdf");

/// [`Model::source`] of the bundled xArm6.
pub const XARM6_SOURCE: &str = "bundled:xarm6";

/// The bundled xArm6 model.
pub fn xarm6() -> Model {
    let mut model = Model::from_urdf_str(XARM6_URDF).expect("the bundled xArm6 description is valid");
    model.source = XARM6_SOURCE.to_string();
    model
}

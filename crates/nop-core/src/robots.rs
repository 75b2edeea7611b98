//! Robot descriptions bundled with nop.

use crate::model::Model;

/// nop's own URDF description of the UFactory xArm6 (6 revolute joints),
/// written from its published physical parameters; the same file ships in the
/// Python package.
pub const XARM6_URDF: &str = include_str!("../../../python/nop/data/xarm6.urdf");

/// The bundled xArm6 model.
pub fn xarm6() -> Model {
    Model::from_urdf_str(XARM6_URDF).expect("the bundled xArm6 description is valid")
}

//! The robot: the immutable [`Model`](model::Model) from URDF (`urdf.rs`, after
//! `urdf_guard.rs`'s scan), its [`Data`](data::Data) workspace, model variants
//! of a plant that differs from its model (`variants.rs`), the exact text of a
//! robot for other processes (`wire.rs`) and the robots nop ships
//! (`bundled.rs`).

pub mod bundled;
pub mod data;
pub mod model;
mod urdf;
pub mod urdf_guard;
pub mod variants;
pub mod wire;

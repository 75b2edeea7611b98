//! Neural operators in the loop: the exported FNOs (P̂ for case 2, M̂ for
//! case 1) run through ONNX Runtime, loaded at run time from the library the
//! PyPI `onnxruntime` package ships.

pub mod card;
pub mod native;
pub mod onnx;
pub mod operator;
pub mod runtime;

pub use card::{DelayInput, Envelope, Inference, ModelCard};
pub use operator::{Operator, OperatorOptions};
pub use runtime::{find_library, init, RuntimeInfo};

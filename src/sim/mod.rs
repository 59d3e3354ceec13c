//! The builtin **simulated** world (`--sim builtin`): procedural houses, a pinhole RGB-D
//! camera with semantics, Habitat action semantics and geodesic distances. It exists so
//! every part of the agent runs for real on a machine without Habitat or a GPU; it is never
//! presented as HM3D.

pub mod appearance;
pub mod category;
pub mod env;
pub mod house;
pub mod oracles;
pub mod render;
pub mod scene;

pub use env::{BuiltinEnv, OdometryNoise};
pub use house::House;
pub use scene::Scene;

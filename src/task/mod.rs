//! The task's vocabulary, below every other layer: what an ObjectNav episode asks for
//! ([`Category`]) and what an agent can do ([`Action`], with Habitat's magnitudes). The
//! agent, the oracles, the simulators and the trace format all speak it; it imports
//! nothing of the crate but the arithmetic.

pub mod action;
pub mod category;

pub use action::{Action, FORWARD_STEP_M, MAX_STEPS, TURN_DEG};
pub use category::{Category, UnknownCategory};

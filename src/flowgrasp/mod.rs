//! FlowGrasp (§FlowGrasp): a conditional flow-matching model that turns noise into grasp
//! vectors of a hand, conditioned on the restored shape, its task region and the task text.
//!
//! - [`text`]: the built-in deterministic task-text encoder.

pub mod text;

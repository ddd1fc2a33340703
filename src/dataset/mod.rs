//! Training data for the shipped models, built above the stages it draws on (procedural
//! objects and the scanner, the grasp synthesiser, the task lexicon and its sentences):
//!
//! - [`dae`]: the DAE's plausible and sabotaged candidates with clean restore targets
//!   (`tosc dataset dae`, `training/dae/`);
//! - [`grasps`]: `FlowGrasp`'s objects, task masks, sentences and synthesised grasps
//!   (`tosc dataset grasps`, `training/flowgrasp/`).

pub mod dae;
pub mod grasps;

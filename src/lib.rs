//! TOSC Inspector: a pipeline for task-oriented shape completion and dexterous grasping
//! (the TOSC paper), built so that every stage can be inspected.
//!
//! Modules follow the data flow; imports only point down this list:
//! `cli`, `app` → `record`, `render` → `eval`, `session` → `pipeline` → `generate`, `regions`,
//! `models`, `hand`, `grasp` → `shapes` → `geom` → `cloud`.

pub mod app;
pub mod base;
pub mod batch;
pub mod cli;
pub mod cloud;
pub mod dataset;
pub mod eval;
pub mod flowgrasp;
pub mod generate;
pub mod geom;
pub mod grasp;
pub mod hand;
pub mod models;
pub mod pipeline;
pub mod plugin;
pub mod record;
pub mod regions;
pub mod render;
pub mod session;
pub mod shapes;

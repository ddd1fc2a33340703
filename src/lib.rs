//! TOSC Inspector: a pipeline for task-oriented shape completion and dexterous grasping
//! (the TOSC paper), built so that every stage can be inspected.
//!
//! Modules follow the data flow; imports only point down this list:
//! `cli` → `render` → `shapes` → `models` → `geom` → `cloud`.

pub mod cli;
pub mod cloud;
pub mod geom;
pub mod models;
pub mod render;
pub mod shapes;

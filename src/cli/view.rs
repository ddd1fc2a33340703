//! `tosc view [FILE...]`: the inspector window (also what `tosc` alone runs).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use super::GlobalArgs;

/// Arguments of `tosc view`.
#[derive(Debug, Clone, Default, Args)]
pub struct ViewArgs {
    /// Clouds and meshes to open, one layer each.
    pub files: Vec<PathBuf>,
}

/// Opens the window and returns when it closes.
///
/// # Errors
/// When no window can be opened (no display or GPU), with the reason.
pub fn run(_g: &GlobalArgs, args: &ViewArgs) -> anyhow::Result<()> {
    crate::app::run(args.files.clone())
        .context("`tosc view` needs a display; `tosc render` draws pictures without one")
}

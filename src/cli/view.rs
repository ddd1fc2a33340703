//! `tosc view [FILE...] [--batch RUN_DIR [--case ID]]`: the inspector window (also what
//! `tosc` alone runs).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use super::GlobalArgs;
use crate::app::cases::CasesCommand;

/// Arguments of `tosc view`.
#[derive(Debug, Clone, Default, Args)]
pub struct ViewArgs {
    /// Clouds and meshes to open, one layer each.
    pub files: Vec<PathBuf>,
    /// A `tosc batch` run directory to list in the Cases panel.
    #[arg(long, value_name = "RUN_DIR")]
    pub batch: Option<PathBuf>,
    /// The batch's case to open (its session, at its first flagged stage).
    #[arg(long, value_name = "ID", requires = "batch")]
    pub case: Option<String>,
    /// Close the window after this many frames, logging when the first was drawn (start-up
    /// timing and smoke tests: `tosc view --quit-after-frames 1`).
    #[arg(long, value_name = "N")]
    pub quit_after_frames: Option<u32>,
}

/// Opens the window and returns when it closes.
///
/// # Errors
/// When no window can be opened (no display or GPU), with the reason.
pub fn run(_g: &GlobalArgs, args: &ViewArgs) -> anyhow::Result<()> {
    let mut start = Vec::new();
    if !args.files.is_empty() {
        start.push(crate::app::Command::Open(args.files.clone()));
    }
    if let Some(dir) = &args.batch {
        start.push(crate::app::Command::Cases(CasesCommand::OpenBatch(
            dir.clone(),
        )));
    }
    if let Some(id) = &args.case {
        start.push(crate::app::Command::Cases(CasesCommand::Open(id.clone())));
    }
    crate::app::run(start, args.quit_after_frames)
        .context("`tosc view` needs a display; `tosc render` draws pictures without one")
}

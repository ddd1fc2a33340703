//! What a panel's logic may touch of the app: the layers, the log, the jobs and the
//! Rerun stream, borrowed field by field so panels own their state and the app its own
//! (no panel reaches into [`super::InspectorApp`]).

use super::jobs::{Jobs, Outcome};
use super::log::{Level, Log};
use super::scene::Scene;
use super::stream::Stream;

/// The app's shared parts, lent to a panel for one command or event.
pub struct Host<'a> {
    /// The layers of the 3D views.
    pub scene: &'a mut Scene,
    /// The log panel.
    pub log: &'a mut Log,
    /// Worker threads.
    pub jobs: &'a mut Jobs,
    /// Rerun.
    pub stream: &'a mut Stream,
    /// Whether a GPU draws the views (thumbnails are rendered only then).
    pub gpu: bool,
}

impl Host<'_> {
    /// Adds a log line.
    pub fn note(&mut self, level: Level, text: String) {
        self.log.note(level, text);
    }

    /// Runs `work` on a worker thread; its outcome comes back to the app.
    pub fn spawn(&mut self, label: &str, work: impl FnOnce() -> Outcome + Send + 'static) {
        self.jobs.spawn(label.to_owned(), work);
    }
}

//! The app's link to Rerun (docs/recording.md): "Stream to Rerun" sends the scene to a
//! viewer, "Record to file" writes it to an `.rrd`; either, both or neither.
//!
//! The scene's layers live on `world/layers/{id}_{name}` ([`paths::layer`]), each
//! selection beside its cloud. A layer is logged when it appears, changes (colour,
//! selection) or is shown again, and cleared when it is hidden or removed; a new sink gets
//! the whole scene. Logging never waits: rows are flushed in the background after each
//! change (so a recording keeps what was logged before a crash), a missing or vanished
//! viewer is reported once in the log and the app goes on, and the old recorder of a
//! changed sink finishes on its own thread (closing a link to a missing viewer takes
//! seconds; the file gets its footer).

use std::path::PathBuf;

use crate::cloud::io::Geometry;
use crate::record::{APP_ID, RecordError, Recorder, RecorderStatus, Sink, paths};
use crate::render::color::{ColorBy, MASK_SELECTED};

use super::layer::Layer;

/// Where the app's scene goes: a viewer and a file, each with its own recorder, so
/// starting or stopping one leaves the other alone.
#[derive(Debug, Default)]
pub struct Stream {
    url: Option<String>,
    viewer: Recorder,
    path: Option<PathBuf>,
    file: Recorder,
    /// The last problem reported, so each is said once.
    reported: Option<String>,
    /// Replaced recorders finishing on their own threads.
    finishing: Vec<std::thread::JoinHandle<RecorderStatus>>,
}

impl Stream {
    /// The viewer address the scene streams to, if it does.
    #[must_use]
    pub fn streaming(&self) -> Option<&str> {
        self.url.as_deref()
    }

    /// The `.rrd` file being written, if any.
    #[must_use]
    pub fn recording(&self) -> Option<&std::path::Path> {
        self.path.as_deref()
    }

    /// Whether anything is sent anywhere.
    #[must_use]
    pub fn enabled(&self) -> bool {
        self.viewer.is_enabled() || self.file.is_enabled()
    }

    /// The viewer link's status (cheap; polled every frame for the status bar).
    #[must_use]
    pub fn status(&self) -> RecorderStatus {
        self.viewer.status()
    }

    /// Streams to the viewer at `url` (a new link), or stops streaming (`None`). The
    /// caller logs the scene again: the new link starts empty.
    ///
    /// # Errors
    /// An invalid address ([`RecordError::InvalidUrl`]); nothing changes then.
    pub fn set_viewer(&mut self, url: Option<String>) -> Result<(), RecordError> {
        let sink = url.clone().map_or_else(Sink::none, Sink::connect);
        let viewer = Recorder::new(APP_ID, &sink)?;
        let old = std::mem::replace(&mut self.viewer, viewer);
        self.finish(old);
        self.url = url;
        self.reported = None;
        Ok(())
    }

    /// Records to `path` (a new file), or stops and finishes the file (`None`). The
    /// caller logs the scene again: the new file starts empty.
    ///
    /// # Errors
    /// A file that cannot be created ([`RecordError::File`]); nothing changes then.
    pub fn set_file(&mut self, path: Option<PathBuf>) -> Result<(), RecordError> {
        let sink = path.clone().map_or_else(Sink::none, Sink::file);
        let file = Recorder::new(APP_ID, &sink)?;
        let old = std::mem::replace(&mut self.file, file);
        self.finish(old);
        self.path = path;
        Ok(())
    }

    /// Finishes a replaced recorder on its own thread (see the module docs).
    fn finish(&mut self, old: Recorder) {
        if !old.is_enabled() {
            return;
        }
        self.finishing.retain(|h| !h.is_finished());
        if let Some(handle) = old.finish_in_background() {
            self.finishing.push(handle);
        } else {
            tracing::warn!("could not finish the previous recording in the background");
        }
    }

    /// Stops streaming and recording and waits until every recorder, earlier ones
    /// included, has finished (files complete with their footers): for the app's exit.
    /// Returns the problems to report.
    pub fn close(&mut self) -> Vec<String> {
        let mut statuses = Vec::new();
        for rec in [
            std::mem::take(&mut self.viewer),
            std::mem::take(&mut self.file),
        ] {
            if rec.is_enabled() {
                statuses.push(rec.finish());
            }
        }
        for handle in self.finishing.drain(..) {
            if let Ok(status) = handle.join() {
                statuses.push(status);
            } else {
                tracing::warn!("a recording's finishing thread panicked");
            }
        }
        self.url = None;
        self.path = None;
        statuses
            .iter()
            .flat_map(|s| s.file_error.clone().into_iter().chain(s.problem()))
            .collect()
    }

    /// Runs `f` on each enabled recorder; the first error wins, both run.
    fn each(&self, f: impl Fn(&Recorder) -> Result<(), RecordError>) -> Result<(), RecordError> {
        let a = f(&self.viewer);
        let b = f(&self.file);
        a.and(b)
    }

    /// Logs `layer` as entity `id` (visible: its geometry and selection; hidden: cleared).
    ///
    /// # Errors
    /// What the recorder says.
    pub fn log_layer(&self, id: u64, layer: &Layer) -> Result<(), RecordError> {
        self.each(|rec| log_layer(rec, id, layer))
    }

    /// Logs only the selection of `layer` (entity `id`), after a selection edit.
    ///
    /// # Errors
    /// What the recorder says.
    pub fn log_selection(&self, id: u64, layer: &Layer) -> Result<(), RecordError> {
        if !layer.visible {
            return Ok(());
        }
        self.each(|rec| log_selection(rec, id, layer))
    }

    /// Clears a removed layer.
    ///
    /// # Errors
    /// What the recorder says.
    pub fn clear_layer(&self, id: u64, name: &str) -> Result<(), RecordError> {
        self.each(|rec| rec.clear(&paths::layer(id, name)))
    }

    /// Logs a finished pipeline stage with `logger` to the viewer and the file (the
    /// logger keeps its context even when neither is on). Returns the errors, as text.
    pub fn log_stage(
        &self,
        logger: &mut crate::record::StageLogger,
        result: &crate::pipeline::StageResult,
    ) -> Vec<String> {
        let mut errors = Vec::new();
        for rec in [&self.viewer, &self.file] {
            if let Err(e) = logger.log(rec, result) {
                errors.push(e.to_string());
            }
        }
        if self.enabled() {
            self.flush_soon();
        }
        errors
    }

    /// Hands what was logged to the file and the viewer, without waiting.
    pub fn flush_soon(&self) {
        self.viewer.flush_soon();
        self.file.flush_soon();
    }

    /// A problem with the viewer not reported before (it went away, or never answered).
    pub fn new_problem(&mut self) -> Option<String> {
        let problem = self.viewer.status().problem();
        if problem.is_some() && problem != self.reported {
            self.reported.clone_from(&problem);
            return problem;
        }
        None
    }
}

/// Logs `layer` as entity `id` to `rec`.
fn log_layer(rec: &Recorder, id: u64, layer: &Layer) -> Result<(), RecordError> {
    let entity = paths::layer(id, &layer.name);
    if !layer.visible {
        return rec.clear(&entity);
    }
    let color = layer.color.color_by();
    match &layer.geometry {
        Geometry::Cloud(cloud) => {
            // A colour mode on an attribute that went away falls back to the file's.
            match rec.log_cloud(&entity, cloud, &color) {
                Err(RecordError::Color(_)) => {
                    rec.log_cloud(&entity, cloud, &ColorBy::Rgb)?;
                }
                other => other?,
            }
            log_selection(rec, id, layer)
        }
        Geometry::Mesh(mesh) => match rec.log_mesh(&entity, mesh, &color) {
            Err(RecordError::Color(_)) => rec.log_mesh(
                &entity,
                mesh,
                &ColorBy::Solid(crate::render::color::MESH_DEFAULT),
            ),
            other => other,
        },
    }
}

/// Logs the selected points of a cloud layer (none for a mesh).
fn log_selection(rec: &Recorder, id: u64, layer: &Layer) -> Result<(), RecordError> {
    let (Geometry::Cloud(cloud), Some(sel)) = (&layer.geometry, &layer.selection) else {
        return Ok(());
    };
    let selected: Vec<[f32; 3]> = cloud
        .positions
        .iter()
        .zip(sel.mask())
        .filter(|(_, m)| **m)
        .map(|(p, _)| *p)
        .collect();
    rec.log_positions(
        &paths::layer_selection(id, &layer.name),
        &selected,
        MASK_SELECTED,
        None,
    )
}

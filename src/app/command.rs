//! What the UI asks for. Panels and the viewport push [`Command`]s while drawing; the app
//! applies them after the frame is laid out (the egui demo app's pattern), so every action
//! can be driven and tested without a window.

use std::path::PathBuf;

use super::jobs::DialogPurpose;
use super::layer::ColorMode;
use super::pipeline::PipelineCommand;
use super::selection::{Op, Region};
use super::state::{Reach, Tool};
use crate::geom::camera::Camera;
use crate::render::Preset;

/// One user action.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Open a native file dialog (on a worker thread) for `purpose`.
    Dialog(DialogPurpose),
    /// Load files, each into a new layer.
    Open(Vec<PathBuf>),
    /// Load a file's bytes already in memory (tests, pasted or downloaded data); `name`
    /// gives the format and names the file in messages.
    OpenBytes {
        /// File name, with extension.
        name: String,
        /// Its content.
        bytes: std::sync::Arc<[u8]>,
    },
    /// Render the current view offscreen and write it as a PNG.
    SaveScreenshot(PathBuf),
    /// Write the camera as JSON (`tosc render --camera` reads it).
    SaveView(PathBuf),
    /// Read a camera JSON (a view, a preset, or a depth sidecar's pinhole).
    LoadView(PathBuf),
    /// Write the active cloud, with its selection mask, to a file.
    SaveCloud(PathBuf),
    /// Remove a layer.
    RemoveLayer(usize),
    /// Make a layer the one selection tools act on.
    SetActive(usize),
    /// Show or hide a layer.
    SetVisible(usize, bool),
    /// Colour a layer.
    SetColor(usize, ColorMode),
    /// Set a cloud layer's point size (screen points).
    SetPointSize(usize, f32),
    /// Sample a mesh layer's surface into a new cloud layer.
    SampleMesh(usize),
    /// Frame every visible layer.
    FitView,
    /// Jump to a named viewpoint.
    Preset(Preset),
    /// Change the viewport tool.
    SetTool(Tool),
    /// Change which points selections reach.
    SetReach(Reach),
    /// Select (or erase) the active layer's points in `region` as seen by `camera`.
    Select {
        /// Screen region, pixels of `camera`'s image.
        region: Region,
        /// What to do with the points.
        op: Op,
        /// The viewport camera at the time.
        camera: Camera,
    },
    /// A brush stroke starts: the following selections are one undo step.
    BeginStroke,
    /// The brush stroke ends.
    EndStroke,
    /// Pick the active layer's point nearest to `at` (pixels of `camera`'s image).
    Pick {
        /// Pointer position.
        at: [f32; 2],
        /// The viewport camera.
        camera: Camera,
    },
    /// Invert the active selection.
    InvertSelection,
    /// Clear the active selection.
    ClearSelection,
    /// Undo the last selection edit.
    Undo,
    /// Redo it.
    Redo,
    /// Stream the scene to the Rerun viewer at the state's address (or stop).
    SetStreaming(bool),
    /// Record the scene to an `.rrd` file from now on (a new file).
    RecordTo(PathBuf),
    /// Stop recording and finish the file.
    StopRecording,
    /// Empty the log.
    ClearLog,
    /// Show or hide the layer panel.
    ShowLayers(bool),
    /// Show or hide the log panel.
    ShowLog(bool),
    /// Put every tile back where it starts.
    ResetLayout,
    /// Forget the recent files.
    ClearRecent,
    /// A Pipeline panel action (parameters, run, cancel, what the viewport shows).
    Pipeline(PipelineCommand),
    /// A Grasp panel action.
    Grasp(super::grasp::GraspCommand),
    /// A Cases panel action.
    Cases(super::cases::CasesCommand),
}

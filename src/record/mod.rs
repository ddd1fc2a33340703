//! Rerun streaming and `.rrd` recordings: one entity tree ([`paths`]), three timelines
//! (`stage`, `icp_iter`, `ode_step`), a blueprint that lays the views out ([`Layout`]).
//!
//! A [`Recorder`] streams to a running viewer over gRPC, spawns one, writes an `.rrd` file,
//! any mix of these — or nothing, where every log call is a cheap no-op. Rerun types stay in
//! this module: callers hand over our clouds, meshes, cameras and depth images.
//!
//! **Robustness.** A missing viewer never stops or slows the program: data is held for it
//! for a few seconds ([`viewer`]'s grace period), then dropped, and [`Recorder::status`]
//! says so ([`RecorderStatus::problem`] has a sentence to show). A file recording is flushed
//! at every [`Recorder::set_stage`] (so a crash keeps every finished stage). It is written
//! as `NAME.part` beside its name and, once [`Recorder::finish`]ed, read back whole with
//! Rerun's decoder and renamed into place: a full disk, a failed command or a killed
//! process never leaves a truncated file under the name, nor replaces an earlier one there
//! (their `NAME.part` keeps the finished stages and opens in the viewer like any
//! recording; a recorder dropped or [`Recorder::abandon`]ed gets its footer there too).
//!
//! ```no_run
//! use tosc::record::{Recorder, Sink, paths};
//! use tosc::render::ColorBy;
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! # let cloud = tosc::cloud::PointCloud::default();
//! let rec = Recorder::new("tosc_inspector", &Sink::file("run.rrd"))?;
//! rec.set_stage(0, "input")?;
//! rec.log_cloud(paths::INPUT, &cloud, &ColorBy::Rgb)?;
//! let status = rec.finish();
//! assert!(status.problem().is_none());
//! # Ok(()) }
//! ```

pub mod archetypes;
pub mod blueprint;
pub mod grasps;
pub mod paths;
pub mod stages;
mod viewer;

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;
use std::time::Duration;

use rerun::sink::{FileSink, GrpcSink, LogSink};

pub use archetypes::{CloudStyle, color_by_parts};
pub use blueprint::Layout;
pub use grasps::{GraspLogger, GraspScene};
pub use paths::Timeline;
pub use stages::StageLogger;
pub use viewer::ViewerState;

use crate::cloud::{PointCloud, TriMesh};
use crate::geom::camera::Camera;
use crate::geom::depth::DepthImage;
use crate::geom::icp::IcpResult;
use crate::render::RenderError;
use crate::render::color::ColorBy;

/// The application id of our recordings: the viewer groups recordings and keeps one
/// blueprint per application.
pub const APP_ID: &str = "tosc_inspector";

/// The Rerun SDK version we write with; open recordings with the viewer of the same
/// version (`pip install rerun-sdk==0.36.3`).
pub const SDK_VERSION: &str = "0.36.3";

/// Rerun's default viewer address (`rerun` listens there; `rerun --connect` proxies it).
pub const DEFAULT_URL: &str = rerun::DEFAULT_CONNECT_URL;

/// How long [`Recorder::flush`] waits for a connected viewer to take the data.
const FLUSH_TIMEOUT: Duration = Duration::from_secs(10);
/// The longest [`Recorder::finish`] waits for the stream to close.
const CLOSE_TIMEOUT: Duration = Duration::from_secs(30);

/// Drops `rec` (closing its sinks; the file gets its footer) on a helper thread and waits
/// for it at most [`CLOSE_TIMEOUT`]; whether it closed. The SDK's drop joins the stream's
/// thread, and once a file sink has failed that join can wait forever (seen under load
/// with a full disk: the stream's thread parked on its channel, the command hung at exit);
/// a command must not hang with it, so a stream that does not close is left to the
/// process's exit.
fn close_stream(rec: rerun::RecordingStream) -> bool {
    let (tx, rx) = std::sync::mpsc::channel();
    let spawned = std::thread::Builder::new()
        .name("tosc-record-close".to_owned())
        .spawn(move || {
            drop(rec);
            let _ = tx.send(());
        });
    match spawned {
        Ok(_) => rx.recv_timeout(CLOSE_TIMEOUT).is_ok(),
        // The closure, and the stream in it, were dropped here: closed, waited for.
        Err(_) => true,
    }
}

/// Where a recording goes. Any mix: a viewer (connected to, or spawned) and a file.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Sink {
    /// Stream to the viewer at this gRPC URL (`rerun+http://HOST:PORT/proxy`).
    pub connect: Option<String>,
    /// Start a `rerun` viewer from `PATH` (bound to 127.0.0.1) and stream to it; an
    /// already running one on the default port is reused.
    pub spawn: bool,
    /// Write an `.rrd` file.
    pub rrd: Option<PathBuf>,
}

impl Sink {
    /// Nowhere: a disabled recorder.
    #[must_use]
    pub fn none() -> Self {
        Self::default()
    }

    /// A viewer at `url` ([`DEFAULT_URL`] for the local default).
    #[must_use]
    pub fn connect(url: impl Into<String>) -> Self {
        Self {
            connect: Some(url.into()),
            ..Self::default()
        }
    }

    /// A viewer spawned from `PATH`.
    #[must_use]
    pub fn spawn() -> Self {
        Self {
            spawn: true,
            ..Self::default()
        }
    }

    /// An `.rrd` file.
    #[must_use]
    pub fn file(path: impl Into<PathBuf>) -> Self {
        Self {
            rrd: Some(path.into()),
            ..Self::default()
        }
    }

    /// This sink, also writing `path`.
    #[must_use]
    pub fn and_file(mut self, path: impl Into<PathBuf>) -> Self {
        self.rrd = Some(path.into());
        self
    }

    /// Whether nothing is recorded.
    #[must_use]
    pub fn is_none(&self) -> bool {
        self.connect.is_none() && !self.spawn && self.rrd.is_none()
    }
}

/// What can go wrong while recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The viewer address is not a Rerun gRPC proxy URL.
    #[error("not a Rerun viewer address ({reason}); expected e.g. {DEFAULT_URL}, got {url:?}")]
    InvalidUrl {
        /// The address given.
        url: String,
        /// What the parser said.
        reason: String,
    },
    /// `rerun` could not be started.
    #[error(
        "cannot start the Rerun viewer (install the matching one with \
         `pip install rerun-sdk==0.36.3`): {0}"
    )]
    Spawn(String),
    /// The recording file could not be created.
    #[error("cannot create the recording ({reason}): {}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The colouring asked for an attribute the data lacks.
    #[error(transparent)]
    Color(#[from] RenderError),
    /// A mesh with out-of-range indices or mismatched normals.
    #[error("invalid mesh: {0}")]
    InvalidMesh(String),
    /// An image whose pixel buffer does not match its size.
    #[error("invalid image: {0}")]
    InvalidImage(String),
    /// The SDK refused a log call.
    #[error("cannot log {entity}: {reason}")]
    Log {
        /// The entity path.
        entity: String,
        /// What the SDK said.
        reason: String,
    },
    /// Flushing the recording failed (e.g. the disk is full).
    #[error("cannot flush the recording: {0}")]
    Flush(String),
}

/// The link to a viewer, as [`Recorder::status`] reports it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ViewerStatus {
    /// The gRPC address.
    pub url: String,
    /// Connecting, connected, unreachable or disconnected.
    pub state: ViewerState,
    /// Messages (batches of rows) that never reached the viewer.
    pub dropped_messages: u64,
}

/// Where a recorder's data goes, and whether it gets there.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RecorderStatus {
    /// Whether anything is recorded at all.
    pub enabled: bool,
    /// The viewer link, when streaming.
    pub viewer: Option<ViewerStatus>,
    /// The `.rrd` file, when recording to one.
    pub file: Option<PathBuf>,
    /// Why the `.rrd` file could not be written whole ([`Recorder::finish`] only; nothing
    /// is then left under its name).
    pub file_error: Option<String>,
}

impl RecorderStatus {
    /// A sentence for the user when the viewer is unreachable or went away, else `None`.
    #[must_use]
    pub fn problem(&self) -> Option<String> {
        let v = self.viewer.as_ref()?;
        let lost = match v.dropped_messages {
            0 => String::new(),
            n => format!(" ({n} messages not delivered)"),
        };
        match &v.state {
            ViewerState::Connecting | ViewerState::Connected => None,
            ViewerState::Unreachable => Some(format!(
                "no Rerun viewer answered at {}; not streaming{lost} (start one with `rerun`, \
                 or use --spawn)",
                v.url
            )),
            ViewerState::Disconnected { reason } => Some(format!(
                "the Rerun viewer at {} went away ({reason}); not streaming{lost}",
                v.url
            )),
        }
    }
}

/// The logging levels of [`Recorder::log_text`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TextLevel {
    /// Progress.
    Info,
    /// Something the user should look at.
    Warn,
    /// A failed step.
    Error,
}

struct Inner {
    // Field order is drop order: the stream (and with it the sink, which may wait out the
    // grace period for a starting viewer) goes before our handle on the gRPC client.
    rec: rerun::RecordingStream,
    viewer: Option<(String, Arc<viewer::Link>)>,
    file: Option<PathBuf>,
}

/// Where a recording to `path` is written until it is finished.
fn part_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".part");
    path.with_file_name(name)
}

/// Checks the finished `part` by decoding every message (a footer cut short by a full disk
/// is only logged by the SDK's writer thread) and renames it to `path`; removes it when it
/// is not whole.
fn commit_recording(part: &Path, path: &Path) -> Result<(), String> {
    let fail = |why: String| {
        // A partial file on a full disk only takes space: the error says what happened.
        let _ = std::fs::remove_file(part);
        Err(format!(
            "cannot write the recording {}: {why}",
            path.display()
        ))
    };
    let file = match std::fs::File::open(part) {
        Ok(f) => f,
        Err(e) => return fail(e.to_string()),
    };
    let mut messages = 0_usize;
    for msg in re_log_encoding::DecoderApp::decode_lazy(std::io::BufReader::new(file)) {
        if let Err(e) = msg {
            return fail(format!(
                "it does not read back whole ({e}; is the disk full?)"
            ));
        }
        messages += 1;
    }
    if messages == 0 {
        return fail("it holds no message (is the disk full?)".to_owned());
    }
    std::fs::rename(part, path).or_else(|e| fail(e.to_string()))
}

/// Logs pipeline data to Rerun. Cheap to call when disabled: every method returns at once.
pub struct Recorder {
    inner: Option<Inner>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("status", &self.status())
            .finish()
    }
}

impl Default for Recorder {
    fn default() -> Self {
        Self::disabled()
    }
}

/// How long a spawned viewer may take to listen.
const SPAWN_TIMEOUT: Duration = Duration::from_secs(15);

/// Polls `addr` until something accepts connections there, at most [`SPAWN_TIMEOUT`].
fn wait_for_listener(addr: std::net::SocketAddr) -> bool {
    let start = std::time::Instant::now();
    while start.elapsed() < SPAWN_TIMEOUT {
        if std::net::TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_ok() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    false
}

/// Parses a viewer address.
fn proxy_uri(url: &str) -> Result<rerun::external::re_uri::ProxyUri, RecordError> {
    rerun::external::re_uri::ProxyUri::from_str(url).map_err(|e| RecordError::InvalidUrl {
        url: url.to_owned(),
        reason: e.to_string(),
    })
}

impl Recorder {
    /// A recorder that records nothing.
    #[must_use]
    pub fn disabled() -> Self {
        Self { inner: None }
    }

    /// A recorder writing to `sink` under `app_id` (use [`APP_ID`]), with the default
    /// [`Layout`] (no candidate row; call [`Self::send_layout`] once their number is known).
    /// Connecting never fails for a missing viewer (see [`Self::status`]); `--spawn` blocks
    /// until the new viewer listens (a few seconds).
    ///
    /// # Errors
    /// [`RecordError::InvalidUrl`], [`RecordError::Spawn`] when `rerun` is not on `PATH`,
    /// [`RecordError::File`] when the file cannot be created.
    pub fn new(app_id: &'static str, sink: &Sink) -> Result<Self, RecordError> {
        if sink.is_none() {
            return Ok(Self::disabled());
        }
        let mut sinks: Vec<Box<dyn LogSink>> = Vec::new();
        // The file first: a gRPC client, once started, takes seconds to shut down.
        if let Some(path) = &sink.rrd {
            // `--rrd out/run.rrd` on a fresh checkout: make the folder, as `-o` does.
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).map_err(|e| RecordError::File {
                    path: path.clone(),
                    reason: e.to_string(),
                })?;
            }
            let file = FileSink::new(part_path(path)).map_err(|e| RecordError::File {
                path: path.clone(),
                reason: e.to_string(),
            })?;
            sinks.push(Box::new(file));
        }
        let url = if sink.spawn {
            let opts = rerun::SpawnOptions {
                // We wait ourselves: the SDK's wait ends in a debug assertion (a panic in
                // our dev builds) when the viewer cannot start, e.g. without a display.
                wait_for_bind: false,
                // DESIGN §4: viewers listen on the loopback only.
                extra_args: vec!["--bind".to_owned(), "127.0.0.1".to_owned()],
                ..rerun::SpawnOptions::default()
            };
            rerun::spawn(&opts).map_err(|e| RecordError::Spawn(e.to_string()))?;
            let addr = opts.connect_addr();
            if !wait_for_listener(addr) {
                return Err(RecordError::Spawn(format!(
                    "the viewer did not listen on {addr} within {} s (its own output above \
                     says why)",
                    SPAWN_TIMEOUT.as_secs()
                )));
            }
            Some(format!("rerun+http://{addr}/proxy"))
        } else {
            sink.connect.clone()
        };
        let viewer = match url {
            Some(url) => {
                let uri = proxy_uri(&url)?;
                let link = viewer::Link::new(GrpcSink::new(uri));
                sinks.push(Box::new(viewer::WatchedGrpcSink(Arc::clone(&link))));
                Some((url, link))
            }
            None => None,
        };
        let rec = rerun::RecordingStreamBuilder::new(app_id)
            .with_blueprint(blueprint::blueprint(&Layout::default()))
            .set_sinks(sinks)
            .map_err(|e| RecordError::Log {
                entity: "/".to_owned(),
                reason: e.to_string(),
            })?;
        // Every row carries all three timelines (see `Timeline`).
        for t in Timeline::ALL {
            rec.set_time_sequence(t.name(), 0);
        }
        Ok(Self {
            inner: Some(Inner {
                rec,
                viewer,
                file: sink.rrd.clone(),
            }),
        })
    }

    /// Whether anything is recorded.
    #[must_use]
    pub fn is_enabled(&self) -> bool {
        self.inner.is_some()
    }

    /// Where the data goes and whether the viewer gets it; cheap enough to poll every frame.
    #[must_use]
    pub fn status(&self) -> RecorderStatus {
        let Some(inner) = &self.inner else {
            return RecorderStatus::default();
        };
        RecorderStatus {
            enabled: true,
            viewer: inner.viewer.as_ref().map(|(url, link)| ViewerStatus {
                url: url.clone(),
                state: link.state(),
                dropped_messages: link.dropped(),
            }),
            file: inner.file.clone(),
            file_error: None,
        }
    }

    /// The `.rrd` file being written, if any.
    #[must_use]
    pub fn file(&self) -> Option<&Path> {
        self.inner.as_ref()?.file.as_deref()
    }

    /// Replaces the viewer layout (e.g. once the number of candidates is known).
    ///
    /// # Errors
    /// [`RecordError::Log`] when the SDK cannot serialise the blueprint.
    pub fn send_layout(&self, layout: &Layout) -> Result<(), RecordError> {
        let Some(inner) = &self.inner else {
            return Ok(());
        };
        blueprint::blueprint(layout)
            .send(&inner.rec, rerun::blueprint::BlueprintActivation::default())
            .map_err(|e| RecordError::Log {
                entity: "blueprint".to_owned(),
                reason: e.to_string(),
            })
    }

    /// Moves to stage `index` (DESIGN §1's numbers; [`paths::stage_index`]) named `name`:
    /// flushes what the previous stage logged (so a file keeps it even if the program dies),
    /// sets the `stage` timeline and logs the name on [`paths::STAGE`] and [`paths::LOG`].
    ///
    /// # Errors
    /// [`RecordError::Flush`] when the file cannot be written.
    pub fn set_stage(&self, index: u32, name: &str) -> Result<(), RecordError> {
        if self.inner.is_none() {
            return Ok(());
        }
        self.flush()?;
        self.set_time(Timeline::Stage, i64::from(index));
        self.log(paths::STAGE, &rerun::StateChange::single(name))?;
        self.log_text(TextLevel::Info, &format!("stage {index}: {name}"))
    }

    /// Sets a timeline for everything logged after (sticky, as in Rerun).
    pub fn set_time(&self, timeline: Timeline, value: i64) {
        if let Some(inner) = &self.inner {
            inner.rec.set_time_sequence(timeline.name(), value);
        }
    }

    fn log(&self, entity: &str, what: &impl rerun::AsComponents) -> Result<(), RecordError> {
        let Some(inner) = &self.inner else {
            return Ok(());
        };
        inner.rec.log(entity, what).map_err(|e| RecordError::Log {
            entity: entity.to_owned(),
            reason: e.to_string(),
        })
    }

    fn log_static(&self, entity: &str, what: &impl rerun::AsComponents) -> Result<(), RecordError> {
        let Some(inner) = &self.inner else {
            return Ok(());
        };
        inner
            .rec
            .log_static(entity, what)
            .map_err(|e| RecordError::Log {
                entity: entity.to_owned(),
                reason: e.to_string(),
            })
    }

    /// Logs a cloud coloured by `color_by` (the renderer's rules), automatic point size.
    ///
    /// # Errors
    /// [`RecordError::Color`] when `color_by` names an attribute the cloud lacks.
    pub fn log_cloud(
        &self,
        entity: &str,
        cloud: &PointCloud,
        color_by: &ColorBy,
    ) -> Result<(), RecordError> {
        self.log_cloud_styled(entity, cloud, &CloudStyle::new(color_by.clone()))
    }

    /// Logs a cloud with a full style (colour map, radius).
    ///
    /// # Errors
    /// [`RecordError::Color`] when the style names an attribute the cloud lacks.
    pub fn log_cloud_styled(
        &self,
        entity: &str,
        cloud: &PointCloud,
        style: &CloudStyle,
    ) -> Result<(), RecordError> {
        if self.inner.is_none() {
            return Ok(());
        }
        self.log(entity, &archetypes::points(cloud, style)?)
    }

    /// Logs bare positions in one colour.
    ///
    /// # Errors
    /// [`RecordError::Log`] when the SDK refuses them.
    pub fn log_positions(
        &self,
        entity: &str,
        positions: &[[f32; 3]],
        color: [u8; 3],
        radius: Option<f32>,
    ) -> Result<(), RecordError> {
        if self.inner.is_none() {
            return Ok(());
        }
        let cloud = PointCloud {
            positions: positions.to_vec(),
            ..PointCloud::default()
        };
        let style = CloudStyle {
            radius,
            ..CloudStyle::new(ColorBy::Solid(color))
        };
        self.log(entity, &archetypes::points(&cloud, &style)?)
    }

    /// Logs a mesh: vertex normals, and colours by `color_by` (`part` colours faces by
    /// their part labels).
    ///
    /// # Errors
    /// [`RecordError::InvalidMesh`], [`RecordError::Color`].
    pub fn log_mesh(
        &self,
        entity: &str,
        mesh: &TriMesh,
        color_by: &ColorBy,
    ) -> Result<(), RecordError> {
        if self.inner.is_none() {
            return Ok(());
        }
        self.log(entity, &archetypes::mesh(mesh, color_by)?)
    }

    /// Logs a camera at `entity`: its pose (`Transform3D`, camera to object frame) and its
    /// pinhole (`OpenCV` = RDF). Images logged under `entity` are the camera's.
    ///
    /// # Errors
    /// [`RecordError::Log`] when the SDK refuses it.
    pub fn log_camera(&self, entity: &str, camera: &Camera) -> Result<(), RecordError> {
        if self.inner.is_none() {
            return Ok(());
        }
        self.log(entity, &archetypes::camera_transform(camera))?;
        self.log(entity, &archetypes::pinhole(&camera.intrinsics))
    }

    /// Logs a depth image in metres (put it under a camera entity to see it in 3D).
    ///
    /// # Errors
    /// [`RecordError::InvalidImage`] when the buffer does not match the size.
    pub fn log_depth(&self, entity: &str, depth: &DepthImage) -> Result<(), RecordError> {
        if self.inner.is_none() {
            return Ok(());
        }
        self.log(entity, &archetypes::depth(depth)?)
    }

    /// Logs an 8-bit RGB (`channels` = 3) or RGBA (4) image, rows top to bottom.
    ///
    /// # Errors
    /// [`RecordError::InvalidImage`] when the buffer does not match the size.
    pub fn log_image(
        &self,
        entity: &str,
        width: u32,
        height: u32,
        channels: u8,
        pixels: &[u8],
    ) -> Result<(), RecordError> {
        if self.inner.is_none() {
            return Ok(());
        }
        self.log(entity, &archetypes::image(width, height, channels, pixels)?)
    }

    /// Logs one scalar (a point of a time series).
    ///
    /// # Errors
    /// [`RecordError::Log`] when the SDK refuses it.
    pub fn log_scalar(&self, entity: &str, value: f64) -> Result<(), RecordError> {
        self.log(entity, &rerun::Scalars::single(value))
    }

    /// Logs a text message on [`paths::LOG`].
    ///
    /// # Errors
    /// [`RecordError::Log`] when the SDK refuses it.
    pub fn log_text(&self, level: TextLevel, text: &str) -> Result<(), RecordError> {
        if self.inner.is_none() {
            return Ok(());
        }
        let level = match level {
            TextLevel::Info => rerun::TextLogLevel::INFO,
            TextLevel::Warn => rerun::TextLogLevel::WARN,
            TextLevel::Error => rerun::TextLogLevel::ERROR,
        };
        self.log(paths::LOG, &rerun::TextLog::new(text).with_level(level))
    }

    /// Logs a text document that never changes (e.g. the run's parameters) at `entity`.
    ///
    /// # Errors
    /// [`RecordError::Log`] when the SDK refuses it.
    pub fn log_document(&self, entity: &str, markdown: &str) -> Result<(), RecordError> {
        if self.inner.is_none() {
            return Ok(());
        }
        self.log_static(
            entity,
            &rerun::TextDocument::from_markdown(markdown.to_owned()),
        )
    }

    /// Logs an ICP run of candidate `candidate` on the `icp_iter` timeline: the source moved
    /// by each transform of `result.history` on [`paths::candidate_aligned`] and the objective
    /// on [`paths::candidate_icp_residual`], one row per iteration, then by each step of the
    /// refinement (its objective on [`paths::candidate_icp_refine_residual`]); then sets
    /// `icp_iter` back to 0 so later stages show from the start of that timeline.
    ///
    /// # Errors
    /// [`RecordError::Log`] when the SDK refuses a row.
    pub fn log_alignment(
        &self,
        candidate: usize,
        source: &[[f32; 3]],
        result: &IcpResult,
        color: [u8; 3],
    ) -> Result<(), RecordError> {
        if self.inner.is_none() {
            return Ok(());
        }
        let aligned = paths::candidate_aligned(candidate);
        let residual = paths::candidate_icp_residual(candidate);
        let mut step = 0_i64;
        for (transform, value) in result.history.iter().zip(&result.residuals) {
            self.set_time(Timeline::IcpIter, step);
            self.log_positions(&aligned, &transform.apply_all(source), color, None)?;
            self.log_scalar(&residual, *value)?;
            step += 1;
        }
        // The point-to-surface refinement goes on from the last point-to-point transform
        // (its first entry); its objective is another quantity, so another series.
        if let Some(refine) = &result.refinement {
            let refine_residual = paths::candidate_icp_refine_residual(candidate);
            for (transform, value) in refine.history.iter().zip(&refine.residuals).skip(1) {
                self.set_time(Timeline::IcpIter, step);
                self.log_positions(&aligned, &transform.apply_all(source), color, None)?;
                self.log_scalar(&refine_residual, *value)?;
                step += 1;
            }
        }
        self.set_time(Timeline::IcpIter, 0);
        Ok(())
    }

    /// Writes everything logged so far to the file (and hands it to a connected viewer).
    ///
    /// # Errors
    /// [`RecordError::Flush`] when the file cannot be written.
    pub fn flush(&self) -> Result<(), RecordError> {
        let Some(inner) = &self.inner else {
            return Ok(());
        };
        inner
            .rec
            .flush_with_timeout(FLUSH_TIMEOUT)
            .map_err(|e| RecordError::Flush(e.to_string()))
    }

    /// Starts writing what was logged so far without waiting (for a UI thread; the file
    /// and a connected viewer get it moments later). Errors show up in [`Self::status`]
    /// or at the next blocking [`Self::flush`].
    pub fn flush_soon(&self) {
        if let Some(inner) = &self.inner
            && let Err(e) = inner.rec.flush_async()
        {
            tracing::debug!("recording flush: {e}");
        }
    }

    /// Removes `entity` and everything under it from the views, from now on (a `Clear`).
    ///
    /// # Errors
    /// [`RecordError::Log`] when the SDK refuses the row.
    pub fn clear(&self, entity: &str) -> Result<(), RecordError> {
        self.log(entity, &rerun::Clear::recursive())
    }

    /// Flushes, closes the file (writing its footer) and the viewer link, reads the file
    /// back and renames it into place, and returns the final status. Dropping the recorder
    /// closes it too but leaves the file at `NAME.part` ([`Self::abandon`]).
    #[must_use]
    pub fn finish(mut self) -> RecorderStatus {
        let flushed = self.flush();
        let Some(Inner { rec, viewer, file }) = self.inner.take() else {
            return RecorderStatus::default();
        };
        // Closing the stream drops its sinks: the file gets its footer, and the viewer link
        // waits out its grace period, so the state below is final.
        let closed = close_stream(rec);
        let file_error = file.as_deref().and_then(|path| {
            let part = part_path(path);
            match &flushed {
                Ok(()) if !closed => Some(format!(
                    "cannot write the recording {}: it did not close within {} s (left at {})",
                    path.display(),
                    CLOSE_TIMEOUT.as_secs(),
                    part.display()
                )),
                Err(err) => {
                    let _ = std::fs::remove_file(&part);
                    Some(format!(
                        "cannot write the recording {}: {err}",
                        path.display()
                    ))
                }
                Ok(()) => commit_recording(&part, path).err(),
            }
        });
        if let (Err(err), None) = (&flushed, &file) {
            tracing::warn!("{err}");
        }
        RecorderStatus {
            enabled: true,
            viewer: viewer.as_ref().map(|(url, link)| ViewerStatus {
                url: url.clone(),
                state: link.state(),
                dropped_messages: link.dropped(),
            }),
            file,
            file_error,
        }
    }

    /// Closes the recording without putting it in place (for a failed command, whose
    /// recording must not replace an earlier one): the file stays, whole, at the returned
    /// `NAME.part`. Dropping a recorder does the same.
    #[must_use]
    pub fn abandon(mut self) -> Option<PathBuf> {
        let inner = self.inner.take()?;
        let part = inner.file.as_deref().map(part_path);
        drop(inner);
        part
    }

    /// [`Self::finish`] on a named background thread, for a UI: closing the link to a
    /// missing viewer takes a few seconds (its grace period, then the SDK's own shutdown).
    /// `None` when no thread could be started; the recorder was then finished here.
    #[must_use]
    pub fn finish_in_background(self) -> Option<std::thread::JoinHandle<RecorderStatus>> {
        std::thread::Builder::new()
            .name("tosc-record-finish".to_owned())
            .spawn(move || self.finish())
            .ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recorder_can_live_in_app_state_and_workers() {
        fn shared<T: Send + Sync>() {}
        shared::<Recorder>();
        shared::<RecorderStatus>();
    }

    #[test]
    fn disabled_recorder_accepts_everything() {
        let rec = Recorder::new(APP_ID, &Sink::none()).expect("a disabled recorder");
        assert!(!rec.is_enabled());
        let cloud = PointCloud::default();
        // Even an attribute the cloud lacks: disabled means no work at all.
        rec.log_cloud(paths::INPUT, &cloud, &ColorBy::Attribute("missing".into()))
            .expect("no-op");
        rec.set_stage(0, "input").expect("no-op");
        assert_eq!(rec.status(), RecorderStatus::default());
        assert!(rec.status().problem().is_none());
    }

    #[test]
    fn bad_url_is_an_error_that_names_it() {
        let err = Recorder::new(APP_ID, &Sink::connect("localhost:9876")).unwrap_err();
        assert!(matches!(err, RecordError::InvalidUrl { .. }));
        assert!(err.to_string().contains("localhost:9876"));
    }

    #[test]
    fn unwritable_file_is_an_error_that_names_it() {
        // Under a plain file, so no folder can be made there (even as root).
        let not_a_dir = tempfile::NamedTempFile::new().expect("a temp file");
        let path = not_a_dir.path().join("x/run.rrd");
        let err = Recorder::new(APP_ID, &Sink::file(&path)).unwrap_err();
        assert!(matches!(err, RecordError::File { .. }), "{err}");
        assert!(err.to_string().contains("run.rrd"));
    }
}

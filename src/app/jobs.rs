//! Work off the UI thread: loading files, sampling meshes, offscreen screenshots, file
//! dialogs. Each job runs on a named thread and sends one [`Outcome`] back; the app drains
//! them at the start of every frame, so the UI never waits on one.
//!
//! Warnings a job logs through `tracing` (a loader dropping NaN rows, a units warning) are
//! captured on that thread and come back with its outcome, so the log panel can say which
//! file they are about.

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Mutex, PoisonError};

use tracing_subscriber::layer::SubscriberExt;

use crate::cloud::PointCloud;
use crate::cloud::io::{Geometry, IoError};

/// What a finished job hands back.
#[derive(Debug)]
pub enum Outcome {
    /// A file was read (or failed to).
    Loaded {
        /// The file (or the name given with dropped bytes).
        path: PathBuf,
        /// Whether it came from disk (and belongs in the recent files).
        from_disk: bool,
        /// The geometry, or why not.
        result: Result<Geometry, IoError>,
    },
    /// A mesh layer was sampled into a cloud.
    Sampled {
        /// Name of the new layer.
        name: String,
        /// The cloud, or why not.
        result: Result<PointCloud, String>,
    },
    /// A file was written (screenshot, view, cloud).
    Saved {
        /// What was written, for the log.
        what: &'static str,
        /// Where.
        path: PathBuf,
        /// Success, or why not.
        result: Result<(), String>,
    },
    /// The plausibility model (the DAE) was loaded, or not.
    Model(Result<super::pipeline::LoadedModel, String>),
    /// A grasp run finished.
    Grasps(super::grasp::GraspOutcome),
    /// The grasp model for a stage-9 run of the app's pipeline.
    GraspTools(Result<super::grasp::GraspTools, String>),
    /// Gallery thumbnails of fused candidates were rendered.
    Thumbnails {
        /// The fusion result they show.
        of: std::sync::Arc<crate::pipeline::FuseOutput>,
        /// One image per candidate, or why not.
        result: Result<Vec<crate::render::Image>, String>,
    },
    /// A file dialog closed.
    Picked {
        /// What the files are for.
        purpose: DialogPurpose,
        /// The chosen files (none when cancelled).
        paths: Vec<PathBuf>,
    },
}

/// Why a file dialog was opened.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DialogPurpose {
    /// Open clouds and meshes.
    Open,
    /// Save a screenshot PNG.
    Screenshot,
    /// Save the camera as JSON.
    SaveView,
    /// Load a camera JSON.
    LoadView,
    /// Save the active cloud (with its selection).
    SaveCloud,
    /// Choose the `.rrd` file to record to.
    Record,
    /// Save the pipeline's session JSON.
    SaveSession,
    /// Choose a FlowGrasp model (its encoder file).
    GraspModel,
    /// Choose a `tosc batch` run directory.
    OpenBatch,
}

/// A message a job logged.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Captured {
    /// `WARN` or `ERROR`.
    pub level: tracing::Level,
    /// The message.
    pub message: String,
}

/// A running job, for the progress indicator.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Running {
    /// Job number.
    pub id: u64,
    /// What it does ("loading bottle.stl").
    pub label: String,
}

type Waker = Arc<dyn Fn() + Send + Sync>;
type Message = (u64, Outcome, Vec<Captured>);

/// The job queue.
pub struct Jobs {
    tx: Sender<Message>,
    rx: Receiver<Message>,
    running: Vec<Running>,
    next: u64,
    waker: Option<Waker>,
}

impl std::fmt::Debug for Jobs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Jobs")
            .field("running", &self.running)
            .finish_non_exhaustive()
    }
}

impl Default for Jobs {
    fn default() -> Self {
        let (tx, rx) = channel();
        Self {
            tx,
            rx,
            running: Vec::new(),
            next: 0,
            waker: None,
        }
    }
}

impl Jobs {
    /// Sets what a finished job calls to wake the UI (egui's `request_repaint`).
    pub fn set_waker(&mut self, wake: impl Fn() + Send + Sync + 'static) {
        self.waker = Some(Arc::new(wake));
    }

    /// Jobs still running, oldest first.
    #[must_use]
    pub fn running(&self) -> &[Running] {
        &self.running
    }

    /// Starts `work` on a named thread.
    pub fn spawn(&mut self, label: String, work: impl FnOnce() -> Outcome + Send + 'static) {
        let id = self.next;
        self.next += 1;
        let tx = self.tx.clone();
        let waker = self.waker.clone();
        let spawned = std::thread::Builder::new()
            .name(format!("tosc-job-{id}"))
            .spawn(move || {
                let (outcome, captured) = capture_warnings(work);
                // The receiver lives as long as the app; after it is gone nobody listens.
                let _ = tx.send((id, outcome, captured));
                if let Some(w) = waker {
                    w();
                }
            });
        match spawned {
            Ok(_) => self.running.push(Running { id, label }),
            Err(e) => tracing::error!("cannot start a worker thread for {label}: {e}"),
        }
    }

    /// Outcomes of jobs finished since the last call, in finishing order.
    pub fn drain(&mut self) -> Vec<(Outcome, Vec<Captured>)> {
        let mut out = Vec::new();
        while let Ok((id, outcome, captured)) = self.rx.try_recv() {
            self.running.retain(|r| r.id != id);
            out.push((outcome, captured));
        }
        out
    }

    /// Waits for every running job and returns their outcomes (tests and scripted use:
    /// the UI itself only ever [`Self::drain`]s).
    pub fn wait_all(&mut self) -> Vec<(Outcome, Vec<Captured>)> {
        let mut out = Vec::new();
        while !self.running.is_empty() {
            match self.rx.recv() {
                Ok((id, outcome, captured)) => {
                    self.running.retain(|r| r.id != id);
                    out.push((outcome, captured));
                }
                Err(_) => break,
            }
        }
        out
    }
}

/// Runs `work` with a thread-local subscriber that keeps its warnings and errors.
fn capture_warnings<T>(work: impl FnOnce() -> T) -> (T, Vec<Captured>) {
    let store = Arc::new(Mutex::new(Vec::new()));
    let layer = CaptureLayer {
        store: Arc::clone(&store),
    };
    let subscriber = tracing_subscriber::registry().with(layer);
    let out = tracing::subscriber::with_default(subscriber, work);
    let captured = std::mem::take(&mut *store.lock().unwrap_or_else(PoisonError::into_inner));
    (out, captured)
}

struct CaptureLayer {
    store: Arc<Mutex<Vec<Captured>>>,
}

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for CaptureLayer {
    fn on_event(
        &self,
        event: &tracing::Event<'_>,
        _ctx: tracing_subscriber::layer::Context<'_, S>,
    ) {
        let level = *event.metadata().level();
        if level > tracing::Level::WARN {
            return;
        }
        let mut visitor = MessageVisitor(String::new());
        event.record(&mut visitor);
        self.store
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .push(Captured {
                level,
                message: visitor.0,
            });
    }
}

struct MessageVisitor(String);

impl tracing::field::Visit for MessageVisitor {
    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
        use std::fmt::Write;
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        } else {
            let _ = write!(self.0, " {}={value:?}", field.name());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jobs_report_outcomes_and_captured_warnings() {
        let mut jobs = Jobs::default();
        jobs.spawn("writing".to_owned(), || {
            tracing::warn!("units look like millimetres");
            tracing::debug!("not kept");
            Outcome::Saved {
                what: "view",
                path: PathBuf::from("v.json"),
                result: Ok(()),
            }
        });
        assert_eq!(jobs.running().len(), 1);
        let done = jobs.wait_all();
        assert!(jobs.running().is_empty());
        assert_eq!(done.len(), 1);
        let (outcome, captured) = &done[0];
        assert!(matches!(outcome, Outcome::Saved { what: "view", .. }));
        assert_eq!(
            captured,
            &[Captured {
                level: tracing::Level::WARN,
                message: "units look like millimetres".to_owned()
            }]
        );
    }
}

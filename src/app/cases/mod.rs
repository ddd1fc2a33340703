//! The Cases panel (File ▸ Open batch…, View ▸ Cases panel, `tosc view --batch RUN_DIR`):
//! the cases of a `tosc batch` run directory (docs/batch.md) with their status, flags and
//! thumbnails, filtered by flag; F8 and Shift+F8 step to the next and previous failure (an
//! IDE's "next problem").
//!
//! Opening a case loads its session (`cases/ID/session.json`): the input cloud, checked
//! against its recorded hash, becomes a layer; the category, the task and every parameter
//! go to the Pipeline panel, which runs them, so every stage's result is then in its cache
//! and stepping through the stages costs nothing; the view opens on the case's first
//! flagged stage. A case flagged at stage 9 opens on the restored shape and runs the Grasp
//! panel on it once the pipeline is done.
//!
//! [`CasesPanel`] owns its state as the other panels do: `ui` (in `ui.rs`) returns
//! [`Command`]s, `apply` carries out a [`CasesCommand`] and returns the Pipeline and Grasp
//! panel commands that opening a case needs.

mod ui;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::command::Command;
use super::grasp::GraspCommand;
use super::host::Host;
use super::layer::Layer;
use super::log::Level;
use super::pipeline::PipelineCommand;
use crate::batch::{BatchError, CaseReport, Status, Summary};
use crate::cloud::io::Geometry;
use crate::pipeline::Stage;
use crate::session::Session;

/// The thumbnails a case may have (`tosc batch` writes them), with their labels.
pub const THUMBNAILS: [(&str, &str); 4] = [
    ("input.png", "input"),
    ("restored.png", "restored"),
    ("grasp_best.png", "best grasp"),
    ("grasp_worst.png", "worst grasp"),
];

/// Which cases the list shows.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum CaseFilter {
    /// Every case.
    #[default]
    All,
    /// Cases that failed, timed out or raised any flag.
    Failures,
    /// Cases that raised this rule's flag.
    Flag(String),
}

impl CaseFilter {
    fn admits(&self, case: &CaseReport) -> bool {
        match self {
            Self::All => true,
            Self::Failures => is_failure(case),
            Self::Flag(rule) => case.flags.iter().any(|f| &f.rule == rule),
        }
    }

    /// Its label in the filter menu.
    #[must_use]
    pub fn label(&self) -> String {
        match self {
            Self::All => "all cases".to_owned(),
            Self::Failures => "failures".to_owned(),
            Self::Flag(rule) => format!("flag: {rule}"),
        }
    }
}

/// What the Cases panel asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum CasesCommand {
    /// Show or hide the panel.
    Show(bool),
    /// Read a run directory (or the `batch.json`, `summary.json` or `index.html` in one).
    OpenBatch(PathBuf),
    /// Show only some cases.
    Filter(CaseFilter),
    /// Open the case with this id: its session into the Pipeline panel.
    Open(String),
    /// Open the next failure the filter shows (after the open case; wraps around).
    NextFailure,
    /// Open the previous one.
    PreviousFailure,
}

/// Whether a case failed, timed out or raised a flag.
#[must_use]
pub fn is_failure(case: &CaseReport) -> bool {
    case.status != Status::Ok || !case.flags.is_empty()
}

/// The earliest stage a case's flags point at (where the app opens it).
#[must_use]
pub fn first_flagged_stage(case: &CaseReport) -> Option<Stage> {
    case.flags
        .iter()
        .filter_map(|f| Stage::ALL.into_iter().find(|s| s.name() == f.stage))
        .min()
}

/// A run directory as read.
#[derive(Debug)]
struct Batch {
    dir: PathBuf,
    summary: Summary,
    cases: Vec<CaseReport>,
}

/// A thumbnail's texture: not read yet, read, or unreadable (not tried again).
type Texture = Option<egui::TextureHandle>;

/// The Cases panel: the open batch, the filter, the open case.
#[derive(Default)]
pub struct CasesPanel {
    batch: Option<Batch>,
    filter: CaseFilter,
    /// Index into the batch's cases of the open case.
    current: Option<usize>,
    /// Slot id of the open case's input layer (removed when another case opens).
    layer: Option<u64>,
    textures: HashMap<PathBuf, Texture>,
    /// Run the Grasp panel once the pipeline is done (a case flagged at stage 9).
    grasp_pending: bool,
}

impl std::fmt::Debug for CasesPanel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CasesPanel")
            .field("batch", &self.batch.as_ref().map(|b| &b.dir))
            .field("filter", &self.filter)
            .field("current", &self.current())
            .finish_non_exhaustive()
    }
}

impl CasesPanel {
    /// The open run directory.
    #[must_use]
    pub fn run_dir(&self) -> Option<&Path> {
        self.batch.as_ref().map(|b| b.dir.as_path())
    }

    /// Every case of the open batch, in the manifest's order.
    #[must_use]
    pub fn cases(&self) -> &[CaseReport] {
        self.batch.as_ref().map_or(&[], |b| &b.cases)
    }

    /// The batch's summary.
    #[must_use]
    pub fn summary(&self) -> Option<&Summary> {
        self.batch.as_ref().map(|b| &b.summary)
    }

    /// The cases the filter shows, as indices into [`Self::cases`].
    #[must_use]
    pub fn shown(&self) -> Vec<usize> {
        self.cases()
            .iter()
            .enumerate()
            .filter(|(_, c)| self.filter.admits(c))
            .map(|(i, _)| i)
            .collect()
    }

    /// The filter.
    #[must_use]
    pub fn filter(&self) -> &CaseFilter {
        &self.filter
    }

    /// The open case.
    #[must_use]
    pub fn current(&self) -> Option<&CaseReport> {
        self.cases().get(self.current?)
    }

    /// Whether the Grasp panel runs once the pipeline is done; clears the request.
    pub(super) fn take_grasp_pending(&mut self) -> bool {
        std::mem::take(&mut self.grasp_pending)
    }

    /// Whether a grasp run waits for the pipeline.
    pub(super) fn grasp_pending(&self) -> bool {
        self.grasp_pending
    }

    /// Carries out one command; `show` is the panel's visibility. Returns the commands of
    /// the other panels that opening a case needs (queued by the app).
    pub(super) fn apply(
        &mut self,
        c: CasesCommand,
        show: &mut bool,
        host: &mut Host<'_>,
    ) -> Vec<Command> {
        match c {
            CasesCommand::Show(on) => *show = on,
            CasesCommand::OpenBatch(path) => match read_batch(&path) {
                Ok(batch) => {
                    host.note(
                        Level::Info,
                        format!(
                            "opened the batch {}: {} cases, {} flagged, {} failed",
                            batch.dir.display(),
                            batch.cases.len(),
                            batch.summary.flagged,
                            batch.summary.failed + batch.summary.timed_out
                        ),
                    );
                    *self = Self {
                        batch: Some(batch),
                        layer: self.layer,
                        ..Self::default()
                    };
                    *show = true;
                }
                Err(e) => host.note(Level::Error, format!("cannot open the batch: {e}")),
            },
            CasesCommand::Filter(f) => self.filter = f,
            CasesCommand::Open(id) => {
                let Some(i) = self.cases().iter().position(|c| c.id == id) else {
                    host.note(Level::Warn, format!("cases: the batch has no case {id:?}"));
                    return Vec::new();
                };
                return self.open(i, host);
            }
            CasesCommand::NextFailure | CasesCommand::PreviousFailure => {
                let forward = c == CasesCommand::NextFailure;
                if self.batch.is_none() {
                    return Vec::new();
                }
                match self.step(forward) {
                    Some(i) => return self.open(i, host),
                    None => host.note(
                        Level::Info,
                        format!("cases: no failure among {}", self.filter.label()),
                    ),
                }
            }
        }
        Vec::new()
    }

    /// The next (or previous) failure the filter shows, from the open case, wrapping.
    fn step(&self, forward: bool) -> Option<usize> {
        let failures: Vec<usize> = self
            .shown()
            .into_iter()
            .filter(|&i| is_failure(&self.cases()[i]))
            .collect();
        let first = *failures.first()?;
        let last = *failures.last()?;
        Some(match (self.current, forward) {
            (None, true) => first,
            (None, false) => last,
            (Some(c), true) => failures.iter().copied().find(|&i| i > c).unwrap_or(first),
            (Some(c), false) => failures
                .iter()
                .rev()
                .copied()
                .find(|&i| i < c)
                .unwrap_or(last),
        })
    }

    /// Opens case `i`: its input as a layer (replacing the last case's), its session into
    /// the Pipeline panel, which runs it and shows the first flagged stage.
    fn open(&mut self, i: usize, host: &mut Host<'_>) -> Vec<Command> {
        let Some(batch) = &self.batch else {
            return Vec::new();
        };
        let case = &batch.cases[i];
        self.current = Some(i);
        let session_path = crate::batch::case_dir(&batch.dir, &case.id).join("session.json");
        if !session_path.is_file() {
            let why = case.error.as_ref().map_or_else(
                || "no session was recorded".to_owned(),
                |e| e.message.clone(),
            );
            host.note(
                Level::Warn,
                format!("case {}: nothing to open ({why})", case.id),
            );
            return Vec::new();
        }
        let loaded = Session::load(&session_path)
            .and_then(|s| s.load_input(&session_path).map(|input| (s, input)));
        let (session, (input_path, input)) = match loaded {
            Ok(l) => l,
            Err(e) => {
                host.note(Level::Error, format!("case {}: {e}", case.id));
                return Vec::new();
            }
        };
        // The last case's input goes: one case at a time in the views.
        if let Some(id) = self.layer.take()
            && let Some(k) = host.scene.slots.iter().position(|s| s.id == id)
        {
            host.scene.remove(k);
        }
        let name = format!(
            "case {}: {}",
            case.id,
            super::inspector::file_name(&input_path)
        );
        let mut layer = Layer::new(
            name,
            Geometry::Cloud(input.cloud),
            host.scene.slots.len(),
            host.scene.point_size,
        );
        layer.path = Some(input_path);
        self.layer = Some(host.scene.push(layer, true));
        let stage = first_flagged_stage(case);
        let flags: Vec<String> = case
            .flags
            .iter()
            .map(|f| format!("{} ({})", f.rule, f.stage))
            .collect();
        host.note(
            Level::Info,
            format!(
                "opened case {} ({}): {}",
                case.id,
                case.spec.origin,
                if flags.is_empty() {
                    "no flags".to_owned()
                } else {
                    format!("flags {}", flags.join(", "))
                }
            ),
        );
        let choose = session.params.restore.choose;
        let mut out = vec![
            Command::Pipeline(PipelineCommand::SetCategory(session.category)),
            Command::Pipeline(PipelineCommand::SetTask(session.task)),
            Command::Pipeline(PipelineCommand::EditParams(Box::new(session.params))),
            Command::Pipeline(PipelineCommand::Choose(choose)),
            Command::Pipeline(PipelineCommand::Show(true)),
            Command::Pipeline(PipelineCommand::Run),
            Command::FitView,
        ];
        match stage {
            // The grasps are on the restored shape: open it, and grasp once it is there.
            Some(Stage::Grasp) => {
                out.push(Command::Pipeline(PipelineCommand::ShowStage(
                    Stage::Restore,
                )));
                out.push(Command::Grasp(GraspCommand::Show(true)));
                self.grasp_pending = true;
            }
            Some(s) => {
                out.push(Command::Pipeline(PipelineCommand::ShowStage(s)));
                self.grasp_pending = false;
            }
            None => self.grasp_pending = false,
        }
        out
    }

    /// The texture of a thumbnail file, read and uploaded on first use.
    fn texture(&mut self, ctx: &egui::Context, path: &Path) -> Option<egui::TextureHandle> {
        self.textures
            .entry(path.to_path_buf())
            .or_insert_with(|| match crate::render::Image::read_png(path) {
                Ok(img) => {
                    let size = [img.width as usize, img.height as usize];
                    let color = egui::ColorImage::from_rgba_unmultiplied(size, &img.rgba);
                    Some(ctx.load_texture(
                        path.display().to_string(),
                        color,
                        egui::TextureOptions::LINEAR,
                    ))
                }
                Err(e) => {
                    tracing::warn!("no thumbnail: {e}");
                    None
                }
            })
            .clone()
    }
}

/// Reads a run directory: its manifest, every case's report, the summary of them.
fn read_batch(path: &Path) -> Result<Batch, BatchError> {
    // The page, the manifest or the summary stand for their run directory.
    let dir = if path.is_file() {
        path.parent().unwrap_or(Path::new(".")).to_path_buf()
    } else {
        path.to_path_buf()
    };
    let manifest = crate::batch::read_manifest(&dir)?;
    let cases = crate::batch::read_reports(&dir, &manifest)?;
    let summary = crate::batch::summarise(&cases, manifest.cases.len());
    Ok(Batch {
        dir,
        summary,
        cases,
    })
}

/// What the panel's drawing reads of the app.
#[derive(Debug, Clone, Copy)]
pub struct PanelContext {
    /// Hide timings (snapshot tests).
    pub deterministic: bool,
}

fn push(out: &mut Vec<Command>, c: CasesCommand) {
    out.push(Command::Cases(c));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::{CaseSpec, Figures, Flag};

    fn case(id: &str, status: Status, flags: &[(&str, &str)]) -> CaseReport {
        CaseReport {
            id: id.to_owned(),
            key: String::new(),
            spec: CaseSpec {
                id: id.to_owned(),
                input: PathBuf::from(format!("{id}.ply")),
                category: Some("mug".to_owned()),
                task: String::new(),
                sensor: None,
                up: None,
                object: None,
                truth: None,
                reference_grasps: None,
                reference_key: None,
                origin: String::new(),
            },
            status,
            error: None,
            seconds: 0.0,
            time_limit_s: None,
            stages: Vec::new(),
            figures: Figures::default(),
            flags: flags
                .iter()
                .map(|(rule, stage)| Flag {
                    rule: (*rule).to_owned(),
                    stage: (*stage).to_owned(),
                    value: 1.0,
                    threshold: 1.0,
                    message: String::new(),
                })
                .collect(),
            files: Vec::new(),
        }
    }

    fn panel(cases: Vec<CaseReport>) -> CasesPanel {
        let summary = crate::batch::summarise(&cases, cases.len());
        CasesPanel {
            batch: Some(Batch {
                dir: PathBuf::from("run"),
                summary,
                cases,
            }),
            ..CasesPanel::default()
        }
    }

    #[test]
    fn a_case_opens_at_its_earliest_flagged_stage() {
        let c = case(
            "a",
            Status::Ok,
            &[
                ("penetration_depth_cm", "grasp"),
                ("all_implausible", "score"),
                ("task_rmse_mm", "align"),
            ],
        );
        assert_eq!(first_flagged_stage(&c), Some(Stage::Align));
        assert_eq!(first_flagged_stage(&case("b", Status::Ok, &[])), None);
        // A stage name this version does not know is not a place to open.
        assert_eq!(
            first_flagged_stage(&case("c", Status::Ok, &[("x", "nowhere")])),
            None
        );
        assert!(is_failure(&case("d", Status::TimedOut, &[])));
        assert!(!is_failure(&case("e", Status::Ok, &[])));
    }

    #[test]
    fn stepping_visits_the_failures_the_filter_shows_and_wraps() {
        let mut p = panel(vec![
            case("ok0", Status::Ok, &[]),
            case("f1", Status::Failed, &[("stage_failed", "depth")]),
            case("ok2", Status::Ok, &[]),
            case("f3", Status::Ok, &[("task_rmse_mm", "align")]),
            case("f4", Status::Ok, &[("all_implausible", "score")]),
        ]);
        assert_eq!(p.step(true), Some(1));
        assert_eq!(p.step(false), Some(4));
        p.current = Some(1);
        assert_eq!(p.step(true), Some(3));
        p.current = Some(4);
        assert_eq!(p.step(true), Some(1), "wraps to the first");
        p.current = Some(0);
        assert_eq!(p.step(false), Some(4), "wraps to the last");
        p.filter = CaseFilter::Flag("all_implausible".to_owned());
        assert_eq!(p.shown(), [4]);
        p.current = Some(4);
        assert_eq!(p.step(true), Some(4));
        p.filter = CaseFilter::Flag("timed_out".to_owned());
        assert_eq!(p.step(true), None);
        p.filter = CaseFilter::Failures;
        assert_eq!(p.shown(), [1, 3, 4]);
    }
}

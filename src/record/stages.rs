//! The completion pipeline on the entity tree: [`StageLogger`] turns each finished stage
//! ([`StageResult`], as the worker's events and `tosc run` hand them over) into rows at that
//! stage's index on the `stage` timeline, and ICP iterations on `icp_iter`.
//!
//! Stages are logged as they finish, so a viewer fills in while the pipeline runs and a
//! recording keeps every stage that finished before a crash ([`Recorder::set_stage`]
//! flushes). A stage re-run after a parameter change is logged again at the same index:
//! the viewer shows the latest rows.

use std::sync::Arc;

use super::{Layout, RecordError, Recorder, TextLevel, color_by_parts, paths};
use crate::cloud::{PointCloud, TASK};
use crate::generate::GenerateOutput;
use crate::pipeline::{InputOutput, StageResult, view};
use crate::render::color::{ColorBy, MASK_SELECTED, label_color};

/// Logs stage results in pipeline order, remembering what later stages refer to (the
/// input's points for the visible set and the task region, the generated clouds for the
/// ICP history).
#[derive(Debug, Default, Clone)]
pub struct StageLogger {
    input: Option<Arc<InputOutput>>,
    generated: Option<Arc<GenerateOutput>>,
}

/// The colour of candidate `i` wherever it is drawn in one colour (the label palette,
/// skipping label 0's colour, which the input's unlabelled points use).
#[must_use]
pub fn candidate_color(i: usize) -> [u8; 3] {
    label_color(u32::try_from(i + 1).unwrap_or(u32::MAX))
}

/// Colours a fused candidate by its `observed` mask where it has one.
fn fused_color(cloud: &PointCloud) -> ColorBy {
    if cloud.mask(crate::cloud::OBSERVED).is_some() {
        ColorBy::Attribute(crate::cloud::OBSERVED.to_owned())
    } else {
        ColorBy::Rgb
    }
}

impl StageLogger {
    /// A logger with nothing seen yet.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Logs one finished stage. Cheap with a disabled recorder (only the context is kept).
    ///
    /// # Errors
    /// What the recorder reports ([`RecordError`]); the stage's result is unaffected.
    #[allow(clippy::too_many_lines)] // one short arm per stage, in pipeline order
    pub fn log(&mut self, rec: &Recorder, result: &StageResult) -> Result<(), RecordError> {
        match result {
            StageResult::Input(i) => self.input = Some(Arc::clone(i)),
            StageResult::Generate(g) => self.generated = Some(Arc::clone(g)),
            _ => {}
        }
        if !rec.is_enabled() {
            return Ok(());
        }
        let stage = result.stage();
        rec.set_stage(
            u32::try_from(stage.index()).unwrap_or(u32::MAX),
            stage.name(),
        )?;
        match result {
            StageResult::Input(i) => {
                rec.log_cloud(paths::INPUT, &i.cloud, &color_by_parts(&i.cloud))
            }
            StageResult::Viewpoint(v) => {
                let Some(input) = &self.input else {
                    return Ok(());
                };
                let visible: Vec<[f32; 3]> = v
                    .viewpoint
                    .visible
                    .iter()
                    .filter_map(|&k| input.cloud.positions.get(k).copied())
                    .collect();
                rec.log_positions(paths::INPUT_VISIBLE, &visible, MASK_SELECTED, None)
            }
            StageResult::Depth(d) => {
                rec.log_camera(paths::VIEWPOINT, &d.camera)?;
                rec.log_depth(paths::VIEWPOINT_DEPTH, &d.image)
            }
            StageResult::Generate(g) => {
                rec.send_layout(&Layout {
                    candidates: g.candidates.len(),
                    candidate_images: g.candidates.iter().any(|c| c.image.is_some()),
                })?;
                for (i, c) in g.candidates.iter().enumerate() {
                    rec.log_cloud(
                        &paths::candidate_generated(i),
                        &c.cloud,
                        &color_by_parts(&c.cloud),
                    )?;
                    if let Some(img) = &c.image {
                        rec.log_image(
                            &paths::candidate_image(i),
                            img.width,
                            img.height,
                            4,
                            &img.rgba,
                        )?;
                    }
                }
                rec.log_text(
                    TextLevel::Info,
                    &format!("{} candidates generated", g.candidates.len()),
                )
            }
            StageResult::Regions(r) => {
                if let Some(input) = &self.input {
                    rec.log_positions(
                        paths::INPUT_TASK,
                        &view::masked_points(&view::input_cloud(input, Some(r)), TASK),
                        MASK_SELECTED,
                        None,
                    )?;
                }
                let parts = if r.parts.is_empty() {
                    "none".to_owned()
                } else {
                    r.parts.join(", ")
                };
                rec.log_text(
                    TextLevel::Info,
                    &format!(
                        "task region: {} input points (parts: {parts})",
                        r.input.iter().filter(|&&m| m).count()
                    ),
                )
            }
            StageResult::Align(a) => {
                for (i, c) in a.candidates.iter().enumerate() {
                    let source = self
                        .generated
                        .as_ref()
                        .and_then(|g| g.candidates.get(i))
                        .map(|g| g.cloud.positions.as_slice());
                    match source {
                        // The whole iteration history on `icp_iter`.
                        Some(src) => rec.log_alignment(i, src, &c.refine, candidate_color(i))?,
                        None => rec.log_positions(
                            &paths::candidate_aligned(i),
                            &c.aligned,
                            candidate_color(i),
                            None,
                        )?,
                    }
                    let aligned = view::aligned_cloud(a, i).unwrap_or_default();
                    rec.log_positions(
                        &paths::candidate_task(i),
                        &view::masked_points(&aligned, TASK),
                        MASK_SELECTED,
                        None,
                    )?;
                }
                Ok(())
            }
            StageResult::Fuse(f) => {
                for (i, c) in f.candidates.iter().enumerate() {
                    rec.log_cloud(&paths::candidate_fused(i), c, &fused_color(c))?;
                }
                Ok(())
            }
            StageResult::Score(s) => {
                for (i, e) in s.evaluations.iter().enumerate() {
                    rec.log_scalar(&paths::candidate_plausibility(i), f64::from(e.plausibility))?;
                }
                rec.log_text(
                    TextLevel::Info,
                    &format!("{}: candidate {} is the most plausible", s.model, s.best),
                )
            }
            StageResult::Restore(r) => {
                rec.log_cloud(
                    paths::RESTORED,
                    &r.restored,
                    &ColorBy::Solid(candidate_color(r.chosen)),
                )?;
                rec.log_text(
                    TextLevel::Info,
                    &format!(
                        "restored candidate {} (plausibility {:.3}{})",
                        r.chosen,
                        r.plausibility,
                        if r.user_choice {
                            ", chosen by the user"
                        } else {
                            ""
                        }
                    ),
                )
            }
            StageResult::Grasp(g) => super::GraspLogger::default().log_output(rec, g),
        }
    }
}

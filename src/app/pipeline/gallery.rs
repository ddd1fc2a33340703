//! The candidate gallery: a thumbnail, λ, the plausibility and the controls per candidate.

use std::sync::Arc;

use super::{PipelineCommand, PipelinePanel, SortBy, push};
use crate::app::command::Command;
use crate::app::host::Host;
use crate::app::jobs::Outcome;
use crate::app::log::Level;
use crate::cloud::PointCloud;
use crate::pipeline::{FuseOutput, Stage, StageResult};
use crate::render::color::MASK_OTHER;

/// Thumbnail size, pixels.
const THUMB: (u32, u32) = (96, 72);

/// Gallery thumbnails of the fused candidates: the fusion result they show (to drop stale
/// ones), the rendered images, their textures once uploaded.
#[derive(Default)]
pub(super) struct Thumbnails {
    of: Option<Arc<FuseOutput>>,
    images: Vec<crate::render::Image>,
    textures: Vec<egui::TextureHandle>,
}

impl Thumbnails {
    /// Renders `fused`'s candidates on a job, unless they are drawn already; only where a
    /// GPU shows them (not in tests without a window).
    pub(super) fn request(&mut self, fused: &Arc<FuseOutput>, host: &mut Host<'_>) {
        if !host.gpu || self.of.as_ref().is_some_and(|t| Arc::ptr_eq(t, fused)) {
            return;
        }
        self.of = Some(Arc::clone(fused));
        let of = Arc::clone(fused);
        host.spawn("rendering thumbnails", move || Outcome::Thumbnails {
            result: render_thumbnails(&of.candidates),
            of,
        });
    }
}

impl PipelinePanel {
    /// The thumbnail job is back.
    pub(in crate::app) fn thumbnails_done(
        &mut self,
        of: &Arc<FuseOutput>,
        result: Result<Vec<crate::render::Image>, String>,
        host: &mut Host<'_>,
    ) {
        if !self.thumbs.of.as_ref().is_some_and(|t| Arc::ptr_eq(t, of)) {
            return; // a newer fusion is being drawn
        }
        match result {
            Ok(images) => {
                self.thumbs.images = images;
                self.thumbs.textures.clear();
            }
            Err(e) => host.note(Level::Warn, format!("no candidate thumbnails: {e}")),
        }
    }
}

/// Renders each fused candidate offscreen (one iso camera framing them all, so sizes
/// compare), coloured by the observed mask.
///
/// # Errors
/// The renderer's, as text (no adapter, a failed read-back).
pub fn render_thumbnails(clouds: &[PointCloud]) -> Result<Vec<crate::render::Image>, String> {
    use crate::render::{ColorBy, Edl, OrbitCamera, PointSize, Preset, View, scene};
    let mut off = crate::render::Offscreen::new().map_err(|e| e.to_string())?;
    let style = scene::Style {
        color_by: ColorBy::Attribute(crate::cloud::OBSERVED.to_owned()),
        point_size: PointSize::Pixels(2.0),
        ..scene::Style::default()
    };
    let mut ids = Vec::new();
    let mut bounds = None;
    for c in clouds {
        let styled = scene::points_item(c, &style)
            .or_else(|_| {
                scene::points_item(
                    c,
                    &scene::Style {
                        color_by: ColorBy::Solid(MASK_OTHER),
                        ..style.clone()
                    },
                )
            })
            .map_err(|e| e.to_string())?;
        bounds = scene::union(bounds, styled.item.bounds());
        ids.push(off.add(&styled.item));
    }
    let Some(b) = bounds else {
        return Ok(Vec::new());
    };
    let camera = OrbitCamera::preset(Preset::Iso, &b, THUMB.0 as f32 / THUMB.1 as f32)
        .to_camera(THUMB.0, THUMB.1);
    let mut view = View::new(camera);
    view.background = [27, 27, 27, 255];
    view.edl = Some(Edl::default());
    let mut out = Vec::new();
    for (i, _) in ids.iter().enumerate() {
        for (j, id) in ids.iter().enumerate() {
            off.renderer.set_visible(*id, i == j);
        }
        out.push(off.render(&view).map_err(|e| e.to_string())?);
    }
    Ok(out)
}

/// The gallery, most of the panel once candidates exist.
pub(super) fn gallery(panel: &mut PipelinePanel, ui: &mut egui::Ui, out: &mut Vec<Command>) {
    let Some(StageResult::Generate(g)) = panel.result(Stage::Generate).cloned() else {
        return;
    };
    ui.horizontal(|ui| {
        ui.strong("Candidates");
        ui.label("sort by");
        let mut by = panel.sort;
        ui.selectable_value(&mut by, SortBy::Scale, "λ");
        ui.selectable_value(&mut by, SortBy::Score, "score");
        if by != panel.sort {
            push(out, PipelineCommand::Sort(by));
        }
    });
    let t = &mut panel.thumbs;
    if t.textures.is_empty() && !t.images.is_empty() {
        let ctx = ui.ctx().clone();
        t.textures = t
            .images
            .iter()
            .enumerate()
            .map(|(i, img)| {
                let image = egui::ColorImage::from_rgba_unmultiplied(
                    [img.width as usize, img.height as usize],
                    &img.rgba,
                );
                ctx.load_texture(
                    format!("pipeline-thumb-{i}"),
                    image,
                    egui::TextureOptions::LINEAR,
                )
            })
            .collect();
    }
    for i in panel.gallery_order() {
        if let Some(c) = g.candidates.get(i) {
            ui.horizontal(|ui| row(panel, ui, i, c, out));
        }
    }
    ui.horizontal(|ui| {
        let mut on = panel.second.is_some();
        if ui
            .checkbox(&mut on, "side by side")
            .on_hover_text("Show a second candidate in a second 3D view with the same camera")
            .changed()
        {
            let other = (0..g.candidates.len()).find(|&j| j != panel.candidate);
            push(
                out,
                PipelineCommand::SideBySide(on.then_some(other).flatten()),
            );
        }
        if let Some(j) = panel.second {
            egui::ComboBox::new("pipeline-second", "beside")
                .selected_text(format!("#{j}"))
                .show_ui(ui, |ui| {
                    for k in 0..g.candidates.len() {
                        if ui.selectable_label(k == j, format!("#{k}")).clicked() {
                            push(out, PipelineCommand::SideBySide(Some(k)));
                        }
                    }
                });
        }
        if panel.choose.is_some()
            && ui
                .small_button("most plausible")
                .on_hover_text("Restore the most plausible candidate again")
                .clicked()
        {
            push(out, PipelineCommand::Choose(None));
        }
    });
}

/// One candidate: thumbnail, label, plausibility bar, "restore".
fn row(
    panel: &PipelinePanel,
    ui: &mut egui::Ui,
    i: usize,
    c: &crate::generate::Generated,
    out: &mut Vec<Command>,
) {
    let chosen = panel.chosen();
    if let Some(t) = panel.thumbs.textures.get(i) {
        let r = ui
            .add(egui::Image::new((t.id(), t.size_vec2())).sense(egui::Sense::click()))
            .on_hover_text("Fused candidate (observed points orange)");
        if r.clicked() {
            push(out, PipelineCommand::SelectCandidate(i));
        }
    }
    let star = if chosen == Some(i) { " (restored)" } else { "" };
    let r = ui
        .selectable_label(
            panel.candidate == i,
            format!("#{i}  λ {:.2}{star}", c.scale),
        )
        .on_hover_text(format!("{} ({} points)", c.source, c.cloud.len()));
    if r.clicked() {
        push(out, PipelineCommand::SelectCandidate(i));
    }
    let Some(StageResult::Score(s)) = panel.result(Stage::Score) else {
        return;
    };
    let Some(e) = s.evaluations.get(i) else {
        return;
    };
    let logit: f32 = s.kl_terms.get(i).map_or(0.0, |t| t.iter().sum());
    // The bar is s itself; the text adds the logit, which still ranks where s saturates
    // at 0 or 1 in f32.
    ui.add(
        egui::ProgressBar::new(e.plausibility)
            .desired_width(130.0)
            .text(format!("{:.3}  logit {logit:.1}", e.plausibility)),
    )
    .on_hover_text(format!(
        "plausibility s = sigmoid(Σ(½ - μ_j)) = {:.4}; logit Σ(½ - μ_j) = {logit:.2}",
        e.plausibility
    ));
    if chosen != Some(i)
        && ui
            .small_button("restore")
            .on_hover_text("Restore this candidate instead")
            .clicked()
    {
        push(out, PipelineCommand::Choose(Some(i)));
    }
}

//! The selected candidate's plots, drawn with `egui_plot` (they pan, zoom, and show
//! values on hover): the Eq. 7 terms `½ - μ_j` of its plausibility, and the ICP objective
//! per iteration.

use egui_plot::{Bar, BarChart, Line, Plot, PlotPoints, Points};

use super::PipelinePanel;
use crate::pipeline::{Stage, StageResult};

const GAIN: egui::Color32 = egui::Color32::from_rgb(44, 160, 44);
const LOSS: egui::Color32 = egui::Color32::from_rgb(214, 39, 40);
const LINE: egui::Color32 = egui::Color32::from_rgb(31, 119, 180);

/// Both plots, when their stages have run.
pub(super) fn plots(panel: &PipelinePanel, ui: &mut egui::Ui) {
    let k = panel.candidate;
    if let Some(StageResult::Score(s)) = panel.result(Stage::Score)
        && let Some(terms) = s.kl_terms.get(k)
    {
        ui.separator();
        ui.strong(format!("Eq. 7 terms ½ - μ_j of candidate #{k}"));
        let values: Vec<f64> = terms.iter().map(|&v| f64::from(v)).collect();
        terms_plot(ui, &values);
        let sum: f64 = values.iter().sum();
        ui.label(egui::RichText::new(format!("Σ = {sum:.2}")).small())
            .on_hover_text(
                "For a diagonal Gaussian posterior the σ terms cancel and the plausibility \
                 is sigmoid(Σ_j(½ - μ_j)): bars above zero raise it, below lower it",
            );
    }
    if let Some(StageResult::Align(a)) = panel.result(Stage::Align)
        && let Some(c) = a.candidates.get(k)
    {
        ui.separator();
        ui.strong(format!("ICP convergence of candidate #{k}"));
        convergence_plot(
            ui,
            "icp-objective",
            &c.refine.residuals,
            "point-to-point objective",
        );
        if let Some(r) = &c.refine.refinement {
            convergence_plot(
                ui,
                "icp-refinement",
                &r.residuals,
                "point-to-surface refinement (Cauchy loss)",
            );
        }
    }
}

/// One bar per latent dimension j, green above zero, red below.
fn terms_plot(ui: &mut egui::Ui, values: &[f64]) {
    let bars: Vec<Bar> = values
        .iter()
        .enumerate()
        .map(|(j, &v)| {
            Bar::new(j as f64, v)
                .width(0.8)
                .name(format!("j = {j}"))
                .fill(if v >= 0.0 { GAIN } else { LOSS })
        })
        .collect();
    Plot::new("eq7-terms")
        .height(110.0)
        .x_axis_label("latent dimension j")
        .allow_scroll(false)
        .show(ui, |p| p.bar_chart(BarChart::new("½ - μ_j", bars)));
}

/// The objective over iterations, a line with a marker per iteration.
fn convergence_plot(ui: &mut egui::Ui, id: &str, values: &[f64], caption: &str) {
    if values.is_empty() {
        return;
    }
    let pts: Vec<[f64; 2]> = values
        .iter()
        .enumerate()
        .map(|(i, &v)| [i as f64, v])
        .collect();
    Plot::new(id)
        .height(90.0)
        .x_axis_label("iteration")
        .allow_scroll(false)
        .show(ui, |p| {
            p.line(Line::new(caption, PlotPoints::new(pts.clone())).color(LINE));
            p.points(
                Points::new(caption, PlotPoints::new(pts))
                    .color(LINE)
                    .radius(2.0),
            );
        });
    ui.label(
        egui::RichText::new(format!(
            "{caption}: {} values, {:.3e} to {:.3e}",
            values.len(),
            values[0],
            values[values.len() - 1]
        ))
        .small(),
    );
}

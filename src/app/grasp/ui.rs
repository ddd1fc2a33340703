//! The panel's drawing: stage 9's parameters, the sortable list, the step scrubber (the
//! flow's ODE steps, then the refinement's iterations).

use super::{GraspCommand, GraspPanel, GraspSort, PanelContext, UpAxis, push};
use crate::app::command::Command;
use crate::app::jobs::DialogPurpose;
use crate::flowgrasp::Solver;
use crate::pipeline::grasp::GraspOrigin;

impl GraspPanel {
    /// Draws the panel into `ui` (a tab); returns what the user asked for.
    pub fn ui(&self, ui: &mut egui::Ui, cx: &PanelContext<'_>) -> Vec<Command> {
        let mut out = Vec::new();
        egui::ScrollArea::vertical()
            .id_salt("grasp-scroll")
            .show(ui, |ui| {
                self.parameters(ui, cx, &mut out);
                ui.separator();
                self.list(ui, &mut out);
                self.scrubber(ui, &mut out);
            });
        out
    }

    fn parameters(&self, ui: &mut egui::Ui, cx: &PanelContext<'_>, out: &mut Vec<Command>) {
        let mut p = cx.params.clone();
        egui::Grid::new("grasp-params")
            .num_columns(2)
            .show(ui, |ui| {
                ui.label("grasps K");
                ui.add(egui::DragValue::new(&mut p.k).range(1..=256));
                ui.end_row();
                ui.label("ODE steps");
                ui.add(egui::DragValue::new(&mut p.steps).range(1..=200));
                ui.end_row();
                ui.label("solver");
                egui::ComboBox::from_id_salt("grasp-solver")
                    .selected_text(p.solver.name())
                    .show_ui(ui, |ui| {
                        for v in [Solver::Euler, Solver::Midpoint, Solver::Rk4] {
                            ui.selectable_value(&mut p.solver, v, v.name());
                        }
                    });
                ui.end_row();
                ui.label("seed");
                ui.add(egui::DragValue::new(&mut p.seed));
                ui.end_row();
                ui.label("refinement").on_hover_text(
                    "Iterations of the refinement against the object after sampling \
                     (penetration, contact, self-collision, joint limits); 0: the grasps as \
                     sampled",
                );
                ui.add(
                    egui::DragValue::new(&mut p.refine.iterations)
                        .range(0..=500)
                        .suffix(" iterations"),
                );
                ui.end_row();
                ui.label("up axis").on_hover_text(
                    "The shape's up direction. The shipped model was trained on objects \
                     standing along +y: the shape is turned upright to sample and the grasps \
                     turned back. auto: the fitted prior's up axis on the restored shape, \
                     else +y.",
                );
                let mut up = UpAxis::of(p.up);
                egui::ComboBox::from_id_salt("grasp-up")
                    .selected_text(up.name())
                    .show_ui(ui, |ui| {
                        for v in UpAxis::ALL {
                            ui.selectable_value(&mut up, v, v.name());
                        }
                    });
                if up != UpAxis::of(p.up) {
                    p.up = up.direction();
                }
                ui.end_row();
                ui.label("model");
                let label = cx
                    .settings
                    .model
                    .as_ref()
                    .map_or_else(|| "shipped".to_owned(), |m| m.display().to_string());
                ui.horizontal(|ui| {
                    ui.label(label).on_hover_text(
                        "The FlowGrasp model: its encoder file (the velocity file beside it)",
                    );
                    if ui
                        .small_button("…")
                        .on_hover_text("Choose a model")
                        .clicked()
                    {
                        out.push(Command::Dialog(DialogPurpose::GraspModel));
                    }
                    if cx.settings.model.is_some() && ui.small_button("shipped").clicked() {
                        push(out, GraspCommand::SetModel(None));
                    }
                });
                ui.end_row();
            });
        toggles(ui, &mut p);
        if p != *cx.params {
            push(out, GraspCommand::EditParams(Box::new(p)));
        }
        ui.horizontal(|ui| {
            let run = ui.add_enabled(!self.running, egui::Button::new("Sample grasps"));
            if run
                .on_hover_text(
                    "On the restored shape, else the active cloud (its painted selection is \
                     the task region)",
                )
                .clicked()
            {
                push(out, GraspCommand::Run);
            }
            if self.running {
                ui.spinner();
            }
        });
        if let Some(e) = &self.error {
            ui.colored_label(egui::Color32::from_rgb(230, 80, 60), e);
        }
    }

    fn list(&self, ui: &mut egui::Ui, out: &mut Vec<Command>) {
        let Some(r) = &self.result else {
            ui.label("No grasps yet.");
            return;
        };
        let s = &r.summary;
        ui.label(format!(
            "{} grasps on {} (up ({:.2}, {:.2}, {:.2}), {}): mean penetration {:.2} cm, \
             {:.2} cm³, contact {:.0} %",
            s.grasps,
            r.source,
            r.up.0[0],
            r.up.0[1],
            r.up.0[2],
            r.up.1,
            s.mean_penetration_depth_cm,
            s.mean_penetration_volume_cm3,
            s.contact_ratio_percent
        ));
        if let (Some(success), Some(d)) = (s.six_direction_success_percent, s.mean_displacement_cm)
        {
            ui.label(format!(
                "simulated: six-direction success {success:.0} %, displacement {d:.2} cm"
            ));
        }
        let physics = s.six_direction_success_percent.is_some();
        egui::Grid::new("grasp-list")
            .num_columns(if physics { 7 } else { 5 })
            .striped(true)
            .show(ui, |ui| {
                let mut head = |ui: &mut egui::Ui, text: &str, by: GraspSort| {
                    if ui.selectable_label(self.sort == by, text).clicked() {
                        push(out, GraspCommand::Sort(by));
                    }
                };
                head(ui, "#", GraspSort::Index);
                ui.label("by");
                head(ui, "depth cm", GraspSort::Depth);
                head(ui, "vol cm³", GraspSort::Volume);
                head(ui, "contacts", GraspSort::Contact);
                if physics {
                    ui.label("six-dir");
                    ui.label("disp. cm");
                }
                ui.end_row();
                for i in self.order() {
                    let g = &r.grasps[i];
                    let origin = match g.origin {
                        GraspOrigin::FlowGrasp => "flow",
                        GraspOrigin::Synthesiser => "synth",
                    };
                    if ui
                        .selectable_label(self.selected == i, format!("{}", g.index))
                        .clicked()
                    {
                        push(out, GraspCommand::Select(i));
                    }
                    ui.label(origin);
                    ui.label(format!("{:.2}", g.metrics.penetration_depth_cm));
                    ui.label(format!("{:.2}", g.metrics.penetration_volume_cm3));
                    ui.label(format!("{}", g.metrics.contact_points));
                    if physics {
                        let m = &g.metrics;
                        ui.label(
                            m.six_direction
                                .as_ref()
                                .map_or("–", |t| if t.success { "pass" } else { "fail" }),
                        );
                        ui.label(m.displacement_cm.map_or("–".into(), |d| format!("{d:.2}")));
                    }
                    ui.end_row();
                }
            });
    }

    fn scrubber(&self, ui: &mut egui::Ui, out: &mut Vec<Command>) {
        let Some(r) = &self.result else {
            return;
        };
        let Some(g) = r.grasps.get(self.selected) else {
            return;
        };
        if g.origin != GraspOrigin::FlowGrasp {
            return;
        }
        ui.separator();
        let frames = r.flow.frames();
        let mut s = self.step.unwrap_or(frames);
        let changed = ui
            .add(egui::Slider::new(&mut s, 0..=frames).text("step"))
            .on_hover_text(
                "Scrub the selected grasp along its flow and then its refinement: 0 is the \
                 noise x₀, the ODE's last step the grasp as sampled, the last step the \
                 refined grasp",
            )
            .changed();
        ui.label(match r.flow.refine_iteration(s) {
            Some(i) => format!("refinement iteration {i} of {}", r.flow.refined.len()),
            None => format!("ODE step {s} of {}", r.flow.steps()),
        });
        if changed {
            push(out, GraspCommand::SetStep((s < frames).then_some(s)));
        }
    }
}

/// The stage's switches: the baseline beside, the simulated tests.
fn toggles(ui: &mut egui::Ui, p: &mut crate::pipeline::GraspParams) {
    ui.checkbox(&mut p.synthesiser, "synthesiser grasps beside")
        .on_hover_text("Also run the optimisation baseline (DexGraspNet-style energy; slower)");
    ui.checkbox(&mut p.physics, "simulate").on_hover_text(
        "Also run the simulated tests: displacement under gravity and the six-direction \
         test (rapier3d; about a second per grasp)",
    );
}

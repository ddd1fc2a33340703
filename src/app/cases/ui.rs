//! The panel's drawing: the batch's summary, the failure stepper, the flag filter, the open
//! case (its flags, error and thumbnails) and the list of cases (drawn row by row as they
//! scroll into view, so a batch of thousands stays cheap).

use egui::{Color32, RichText};

use super::{
    CaseFilter, CasesCommand, CasesPanel, PanelContext, THUMBNAILS, first_flagged_stage,
    is_failure, push,
};
use crate::app::command::Command;
use crate::app::jobs::DialogPurpose;
use crate::app::{Action, shortcut};
use crate::batch::{CaseReport, Status};

/// A list row's thumbnail, points.
const ROW_THUMB: egui::Vec2 = egui::vec2(64.0, 48.0);
/// The open case's thumbnails, points.
const CASE_THUMB: egui::Vec2 = egui::vec2(120.0, 90.0);

const OK: Color32 = Color32::from_rgb(90, 180, 100);
const FLAGGED: Color32 = Color32::from_rgb(230, 170, 60);
const FAILED: Color32 = Color32::from_rgb(230, 80, 70);

/// A case's status as a word and a colour.
fn status(case: &CaseReport) -> (&'static str, Color32) {
    match case.status {
        Status::Failed => ("failed", FAILED),
        Status::TimedOut => ("timed out", FAILED),
        Status::Ok if case.flags.is_empty() => ("ok", OK),
        Status::Ok => ("flagged", FLAGGED),
    }
}

impl CasesPanel {
    /// Draws the panel into `ui` (a tab); returns what the user asked for.
    pub fn ui(&mut self, ui: &mut egui::Ui, cx: &PanelContext) -> Vec<Command> {
        let mut out = Vec::new();
        let Some(summary) = self.summary().cloned() else {
            ui.label("No batch open. A run directory of `tosc batch` lists its cases here.");
            if ui.button("Open batch…").clicked() {
                out.push(Command::Dialog(DialogPurpose::OpenBatch));
            }
            return out;
        };
        let dir = self
            .run_dir()
            .and_then(|d| d.file_name())
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        ui.horizontal_wrapped(|ui| {
            ui.strong(dir);
            ui.label(format!(
                "{} cases: {} ok, {} failed, {} timed out, {} flagged",
                summary.cases, summary.ok, summary.failed, summary.timed_out, summary.flagged
            ));
            if !cx.deterministic {
                ui.label(RichText::new(format!("{:.0} s of cases", summary.case_seconds)).weak());
            }
        });
        ui.horizontal(|ui| {
            let keys = |a| ui.ctx().format_shortcut(&shortcut(a));
            let (prev, next) = (keys(Action::PreviousFailure), keys(Action::NextFailure));
            if ui
                .button("previous failure")
                .on_hover_text(format!("Open the previous failure ({prev})"))
                .clicked()
            {
                push(&mut out, CasesCommand::PreviousFailure);
            }
            if ui
                .button("next failure")
                .on_hover_text(format!("Open the next failure ({next})"))
                .clicked()
            {
                push(&mut out, CasesCommand::NextFailure);
            }
        });
        // A row of its own: the panel is narrow beside the layers.
        ui.horizontal(|ui| {
            ui.label("show");
            let mut filter = self.filter.clone();
            egui::ComboBox::from_id_salt("cases-filter")
                .selected_text(filter.label())
                .show_ui(ui, |ui| {
                    ui.selectable_value(&mut filter, CaseFilter::All, "all cases");
                    ui.selectable_value(&mut filter, CaseFilter::Failures, "failures");
                    for (rule, n) in &summary.flag_counts {
                        ui.selectable_value(
                            &mut filter,
                            CaseFilter::Flag(rule.clone()),
                            format!("flag: {rule} ({n})"),
                        );
                    }
                });
            if filter != self.filter {
                push(&mut out, CasesCommand::Filter(filter));
            }
        });
        ui.separator();
        self.open_case(ui, *cx);
        ui.separator();
        self.list(ui, &mut out);
        out
    }

    /// The open case: what it is, its flags or error, its thumbnails.
    fn open_case(&mut self, ui: &mut egui::Ui, cx: PanelContext) {
        let Some(case) = self.current().cloned() else {
            ui.label(RichText::new("Click a case, or press F8 for the first failure.").weak());
            return;
        };
        let (word, colour) = status(&case);
        ui.horizontal_wrapped(|ui| {
            ui.strong(format!("case {}", case.id));
            ui.colored_label(colour, word);
            if let Some(s) = first_flagged_stage(&case) {
                ui.label(format!("opens at stage {}: {}", s.index(), s.label()));
            }
            if !cx.deterministic {
                ui.label(RichText::new(format!("{:.1} s", case.seconds)).weak());
            }
        });
        let category = case.spec.category.as_deref().unwrap_or("(no category)");
        ui.label(format!("{category} · \"{}\"", case.spec.task));
        if !case.spec.origin.is_empty() {
            ui.label(RichText::new(&case.spec.origin).weak());
        }
        if let Some(e) = &case.error {
            ui.colored_label(FAILED, &e.message);
        }
        for f in &case.flags {
            ui.label(format!("flag {} at {}: {}", f.rule, f.stage, f.message));
        }
        let Some(dir) = self.run_dir().map(|d| crate::batch::case_dir(d, &case.id)) else {
            return;
        };
        ui.horizontal_wrapped(|ui| {
            for (file, label) in THUMBNAILS {
                if !case.files.iter().any(|f| f == file) {
                    continue;
                }
                if let Some(t) = self.texture(ui.ctx(), &dir.join(file)) {
                    ui.vertical(|ui| {
                        ui.add(egui::Image::new(&t).fit_to_exact_size(CASE_THUMB));
                        ui.label(RichText::new(label).small());
                    });
                }
            }
        });
    }

    /// The cases the filter shows, a row each, drawn as they scroll into view.
    fn list(&mut self, ui: &mut egui::Ui, out: &mut Vec<Command>) {
        let shown = self.shown();
        if shown.is_empty() {
            ui.label(RichText::new(format!("no {}", self.filter.label())).weak());
            return;
        }
        let Some(dir) = self.run_dir().map(std::path::Path::to_path_buf) else {
            return;
        };
        let row_height = ROW_THUMB.y + ui.spacing().item_spacing.y;
        egui::ScrollArea::vertical()
            .id_salt("cases-list")
            .auto_shrink([false, false])
            .show_rows(ui, row_height, shown.len(), |ui, rows| {
                for &i in &shown[rows] {
                    let case = self.cases()[i].clone();
                    let open = self.current == Some(i);
                    ui.horizontal(|ui| {
                        // The restored shape when there is one, else the input.
                        let thumb = ["restored.png", "input.png"]
                            .into_iter()
                            .find(|f| case.files.iter().any(|g| g == f))
                            .and_then(|f| {
                                self.texture(
                                    ui.ctx(),
                                    &crate::batch::case_dir(&dir, &case.id).join(f),
                                )
                            });
                        match thumb {
                            Some(t) => {
                                ui.add(egui::Image::new(&t).fit_to_exact_size(ROW_THUMB));
                            }
                            None => {
                                ui.allocate_exact_size(ROW_THUMB, egui::Sense::hover());
                            }
                        }
                        ui.vertical(|ui| {
                            let (word, colour) = status(&case);
                            ui.horizontal(|ui| {
                                let label =
                                    ui.selectable_label(open, RichText::new(&case.id).strong());
                                if label.clicked() {
                                    push(out, CasesCommand::Open(case.id.clone()));
                                }
                                ui.colored_label(colour, word);
                                ui.label(case.spec.category.as_deref().unwrap_or(""));
                            });
                            let flags: Vec<&str> =
                                case.flags.iter().map(|f| f.rule.as_str()).collect();
                            if !flags.is_empty() {
                                ui.label(RichText::new(flags.join(" · ")).small().color(FLAGGED));
                            } else if is_failure(&case) {
                                ui.label(RichText::new("unflagged failure").small());
                            }
                        });
                    });
                }
            });
    }
}

//! The parameter editors and the stepper. The editors change a copy of the persisted
//! [`PipelineParams`](crate::pipeline::PipelineParams) and hand it back whole
//! ([`PipelineCommand::EditParams`]); the defaults live in the parameter types alone.

use std::path::PathBuf;

use super::{ModelState, PanelContext, PipelineCommand, PipelinePanel, StepStatus, push};
use crate::app::command::Command;
use crate::app::jobs::DialogPurpose;
use crate::generate::{GeneratorSpec, PriorParams};
use crate::pipeline::{PipelineParams, Stage, StageResult};
use crate::regions::RegionMethod;
use crate::shapes::{Category, CategoryPrompt};

/// A one-line text field that commits on focus loss; `Some(text)` when it did.
fn path_field(ui: &mut egui::Ui, path: &std::path::Path, hover: &str) -> Option<PathBuf> {
    let mut text = path.display().to_string();
    ui.add(egui::TextEdit::singleline(&mut text).desired_width(120.0))
        .on_hover_text(hover)
        .lost_focus()
        .then(|| PathBuf::from(text))
}

/// The parameters, Run/Cancel and the model's state.
pub(super) fn parameters(
    panel: &PipelinePanel,
    ui: &mut egui::Ui,
    cx: &PanelContext<'_>,
    out: &mut Vec<Command>,
) {
    let s = cx.settings;
    let mut p = s.params.clone();
    egui::Grid::new("pipeline-params")
        .num_columns(2)
        .show(ui, |ui| {
            ui.label("category");
            category_field(ui, &s.category, out);
            ui.end_row();
            ui.label("prior");
            let served = panel
                .pipeline
                .as_ref()
                .and_then(|p| p.generate_output())
                .and_then(|g| g.prior.as_ref())
                .map(crate::generate::FittedPrior::describe);
            ui.label(served.unwrap_or_else(|| format!("prior:{}", s.category.prior_name())))
                .on_hover_text(
                    "Which prior serves the prompt: a procedural family's template, or the \
                     category-agnostic prior (symmetries and free space of the observation)",
                );
            ui.end_row();
            ui.label("task");
            task_field(ui, &s.task, out);
            ui.end_row();
            ui.label("w_task");
            let mut w = p.align.icp.w_task;
            if ui
                .add(egui::Slider::new(&mut w, 0.0..=5.0))
                .on_hover_text("Weight of the task term of Eq. 1")
                .changed()
            {
                p.align.icp.w_task = w;
            }
            ui.end_row();
            ui.label("seed");
            ui.add(egui::DragValue::new(&mut p.seed))
                .on_hover_text("Seed of every random choice");
            ui.end_row();
            let name = ui.label("generator").id;
            ui.horizontal(|ui| generator(ui, name, &mut p, panel));
            ui.end_row();
            let name = ui.label("regions").id;
            ui.horizontal(|ui| regions(ui, name, &mut p));
            ui.end_row();
        });
    scales_editor(ui, &mut p.generate.scales);
    if p != s.params {
        push(out, PipelineCommand::EditParams(Box::new(p)));
    }
    run_controls(panel, ui, cx, out);
}

/// Task text G, committed when the field loses focus.
/// The category prompt: free text (committed when the field loses focus), with the families
/// one click away.
fn category_field(ui: &mut egui::Ui, prompt: &CategoryPrompt, out: &mut Vec<Command>) {
    ui.horizontal(|ui| {
        let id = ui.make_persistent_id("pipeline-category");
        let mut text = ui
            .data(|d| d.get_temp::<String>(id))
            .unwrap_or_else(|| prompt.text().to_owned());
        let r = ui.add(
            egui::TextEdit::singleline(&mut text)
                .hint_text("mug, cracker box, power drill …")
                .desired_width(160.0),
        );
        if r.lost_focus()
            && text != prompt.text()
            && let Ok(p) = CategoryPrompt::new(&text)
        {
            push(out, PipelineCommand::SetCategory(p));
        }
        if r.has_focus() {
            ui.data_mut(|d| d.insert_temp(id, text));
        } else {
            ui.data_mut(|d| d.remove::<String>(id));
        }
        r.on_hover_text(
            "Category C: any word or phrase (applied when the field loses focus or on Enter)",
        );
        ui.menu_button("families", |ui| {
            for c in Category::ALL {
                if ui
                    .selectable_label(prompt.family() == Some(c), c.name())
                    .clicked()
                {
                    push(out, PipelineCommand::SetCategory(c.into()));
                    ui.close();
                }
            }
        })
        .response
        .on_hover_text("The procedural families");
    });
}

fn task_field(ui: &mut egui::Ui, task: &str, out: &mut Vec<Command>) {
    let id = ui.make_persistent_id("pipeline-task");
    let mut text = ui
        .data(|d| d.get_temp::<String>(id))
        .unwrap_or_else(|| task.to_owned());
    let r = ui.add(
        egui::TextEdit::singleline(&mut text)
            .hint_text("pour water from the mug")
            .desired_width(200.0),
    );
    if r.lost_focus() && text != task {
        push(out, PipelineCommand::SetTask(text.clone()));
    }
    if r.has_focus() {
        ui.data_mut(|d| d.insert_temp(id, text));
    } else {
        ui.data_mut(|d| d.remove::<String>(id));
    }
    r.on_hover_text("Task text G (applied when the field loses focus or on Enter)");
}

/// The generator's kind and its one setting.
fn generator(ui: &mut egui::Ui, name: egui::Id, p: &mut PipelineParams, panel: &PipelinePanel) {
    let g = &mut p.generate.generator;
    let kind = match g {
        GeneratorSpec::Prior(_) => "prior",
        GeneratorSpec::Command(_) => "command",
        GeneratorSpec::Import(_) => "import",
    };
    egui::ComboBox::from_id_salt("pipeline-generator")
        .selected_text(kind)
        .show_ui(ui, |ui| {
            for k in ["prior", "command", "import"] {
                if ui.selectable_label(k == kind, k).clicked() && k != kind {
                    *g = match k {
                        "prior" => GeneratorSpec::Prior(PriorParams::default()),
                        "command" => {
                            GeneratorSpec::Command(crate::plugin::CommandParams::default())
                        }
                        _ => GeneratorSpec::Import(crate::generate::import::ImportParams {
                            dir: PathBuf::new(),
                        }),
                    };
                }
            }
        })
        .response
        .labelled_by(name);
    match g {
        GeneratorSpec::Command(c) => {
            if let Some(prog) =
                path_field(ui, &c.program, "The generator program (docs/plugins.md)")
            {
                c.program = prog;
            }
        }
        GeneratorSpec::Import(i) => {
            if let Some(dir) = path_field(ui, &i.dir, "Directory of precomputed candidates") {
                i.dir = dir;
            }
        }
        GeneratorSpec::Prior(prior) => sensor_editor(ui, prior, panel),
    }
}

/// The prior's sensor position (`PriorParams::sensor`): a checkbox, then x, y, z. Turned
/// on it starts at the depth view's camera when a run has one.
fn sensor_editor(ui: &mut egui::Ui, p: &mut PriorParams, panel: &PipelinePanel) {
    let mut on = p.sensor.is_some();
    let toggled = ui
        .checkbox(&mut on, "sensor")
        .on_hover_text(
            "Where the scanner was (the cloud's frame, metres): the prior's template fit \
             judges visibility from there and tries each template upside down (tosc run \
             --sensor). Off: from the estimated depth view, where a vessel's open end and \
             bottom can look alike.",
        )
        .changed();
    if toggled {
        p.sensor = on.then(|| match panel.result(Stage::Depth) {
            Some(StageResult::Depth(d)) => d.camera.pose.position,
            _ => [0.0, 0.0, 0.5],
        });
    }
    if let Some(v) = &mut p.sensor {
        for (axis, x) in ["x", "y", "z"].iter().zip(v.iter_mut()) {
            ui.add(
                egui::DragValue::new(x)
                    .speed(0.005)
                    .max_decimals(3)
                    .prefix(format!("{axis} ")),
            );
        }
    }
}

/// The task-region method and its one setting.
fn regions(ui: &mut egui::Ui, name: egui::Id, p: &mut PipelineParams) {
    let m = &mut p.regions.method;
    let kind = match m {
        RegionMethod::Parts => "parts",
        RegionMethod::Manual => "manual",
        RegionMethod::Import { .. } => "import",
        RegionMethod::Command(_) => "command",
    };
    egui::ComboBox::from_id_salt("pipeline-regions")
        .selected_text(kind)
        .show_ui(ui, |ui| {
            for k in ["parts", "manual", "import", "command"] {
                if ui.selectable_label(k == kind, k).clicked() && k != kind {
                    *m = match k {
                        "parts" => RegionMethod::Parts,
                        "manual" => RegionMethod::Manual,
                        "command" => RegionMethod::Command(crate::plugin::CommandParams::default()),
                        _ => RegionMethod::Import {
                            dir: PathBuf::new(),
                        },
                    };
                }
            }
        })
        .response
        .labelled_by(name)
        .on_hover_text(
            "parts: the prior's part labels and the task lexicon; manual: the active \
             cloud's painted selection; import: mask files; command: an external program \
             (docs/plugins.md)",
        );
    match m {
        RegionMethod::Command(c) => {
            if let Some(prog) = path_field(ui, &c.program, "The region program (docs/plugins.md)") {
                c.program = prog;
            }
        }
        RegionMethod::Import { dir } => {
            if let Some(d) = path_field(ui, dir, "Directory of mask files") {
                *dir = d;
            }
        }
        RegionMethod::Parts | RegionMethod::Manual => {}
    }
}

/// The control scales λ: a slider each (committed on release: every λ change re-runs
/// generation), add and remove.
fn scales_editor(ui: &mut egui::Ui, scales: &mut Vec<f32>) {
    ui.horizontal(|ui| {
        ui.label("control scales λ");
        if ui
            .small_button("+")
            .on_hover_text("Add a control scale")
            .clicked()
        {
            let next = scales.last().map_or(0.5, |&l| (l + 0.1).min(1.0));
            scales.push(next);
        }
    });
    let mut remove = None;
    let can_remove = scales.len() > 1;
    for (i, l) in scales.iter_mut().enumerate() {
        ui.push_id(("scale", i), |ui| {
            ui.horizontal(|ui| {
                let mut v = *l;
                let r = ui.add(egui::Slider::new(&mut v, 0.0..=1.0).text(format!("λ{i}")));
                if r.drag_stopped() || (r.changed() && !r.dragged()) {
                    *l = v;
                }
                if ui
                    .add_enabled(can_remove, egui::Button::new("x").small())
                    .on_hover_text("Remove this scale")
                    .clicked()
                {
                    remove = Some(i);
                }
            });
        });
    }
    if let Some(i) = remove {
        scales.remove(i);
    }
}

/// Run, Cancel, auto re-run, the model's state, Save session.
fn run_controls(
    panel: &PipelinePanel,
    ui: &mut egui::Ui,
    cx: &PanelContext<'_>,
    out: &mut Vec<Command>,
) {
    ui.horizontal(|ui| {
        let running = panel.running();
        if ui
            .add_enabled(cx.has_cloud, egui::Button::new("Run"))
            .on_hover_text("Run the pipeline on the active cloud (only what changed recomputes)")
            .clicked()
        {
            push(out, PipelineCommand::Run);
        }
        if ui
            .add_enabled(running, egui::Button::new("Cancel"))
            .clicked()
        {
            push(out, PipelineCommand::Cancel);
        }
        let mut auto = cx.settings.auto_rerun;
        if ui
            .checkbox(&mut auto, "auto re-run")
            .on_hover_text("Run again when a parameter changes")
            .changed()
        {
            push(out, PipelineCommand::SetAutoRerun(auto));
        }
        if running {
            ui.spinner();
        }
    });
    let small = |t: &str| egui::RichText::new(t.to_owned()).small();
    match &panel.model {
        ModelState::NotLoaded => {
            ui.label(small("DAE: loaded on the first run").weak());
        }
        ModelState::Loading => {
            ui.label(small("DAE: loading…"));
        }
        ModelState::Loaded(_) => {
            ui.label(small("DAE: loaded").weak());
        }
        ModelState::Failed(e) => {
            ui.label(small("DAE: not available").color(ui.visuals().error_fg_color))
                .on_hover_text(e.as_str());
        }
    }
    if ui
        .add_enabled(
            panel.pipeline.is_some() && panel.ran,
            egui::Button::new("Save session…"),
        )
        .on_hover_text("The run's inputs, parameters and result fingerprints (tosc replay)")
        .clicked()
    {
        out.push(Command::Dialog(DialogPurpose::SaveSession));
    }
}

/// Each stage's status; a click shows what it produced. The depth image under it when
/// the depth stage is shown.
pub(super) fn stepper(
    panel: &mut PipelinePanel,
    ui: &mut egui::Ui,
    cx: &PanelContext<'_>,
    out: &mut Vec<Command>,
) {
    ui.strong("Stages");
    let shown = panel.shown_stage();
    for stage in Stage::ALL {
        let status = &panel.steps[stage.index()];
        // (filled, detail, colour): a painted dot, as the default fonts lack symbol glyphs.
        let (mark, detail, color) = match status {
            StepStatus::Pending => (false, String::new(), ui.visuals().weak_text_color()),
            StepStatus::Running => (false, "running…".to_owned(), ui.visuals().text_color()),
            StepStatus::Done { cached: true, .. } => {
                (true, "cached".to_owned(), ui.visuals().weak_text_color())
            }
            StepStatus::Done { seconds, .. } => (
                true,
                if cx.deterministic {
                    "done".to_owned()
                } else {
                    format!("{seconds:.2} s")
                },
                egui::Color32::from_rgb(44, 160, 44),
            ),
            StepStatus::Cancelled => (true, "cancelled".to_owned(), ui.visuals().warn_fg_color),
            StepStatus::Failed(_) => (true, "failed".to_owned(), ui.visuals().error_fg_color),
        };
        ui.horizontal(|ui| {
            let (rect, _) = ui.allocate_exact_size(egui::vec2(10.0, 10.0), egui::Sense::hover());
            if mark {
                ui.painter().circle_filled(rect.center(), 4.5, color);
            } else {
                ui.painter()
                    .circle_stroke(rect.center(), 4.0, egui::Stroke::new(1.2, color));
            }
            let label = format!("{} {}", stage.index(), stage.label());
            let r = ui.selectable_label(shown == Some(stage), label);
            let r = match status {
                StepStatus::Failed(e) => r.on_hover_text(e.as_str()),
                _ => r.on_hover_text("Show what this stage produced"),
            };
            if r.clicked() {
                push(out, PipelineCommand::ShowStage(stage));
            }
            if *status == StepStatus::Running {
                ui.spinner();
            }
            ui.label(egui::RichText::new(detail).color(color).small());
        });
    }
    if shown == Some(Stage::Depth)
        && let Some(tex) = panel.depth_texture(ui.ctx())
    {
        let w = ui.available_width().min(300.0);
        let size = tex.size_vec2();
        ui.image((tex.id(), egui::vec2(w, w * size.y / size.x.max(1.0))));
    }
}

impl PipelinePanel {
    /// Uploads the depth image of the last run as a texture, when it changed.
    fn depth_texture(&mut self, ctx: &egui::Context) -> Option<egui::TextureHandle> {
        if self.depth_dirty || self.depth_texture.is_none() {
            self.depth_dirty = false;
            self.depth_texture = match self.result(Stage::Depth) {
                Some(StageResult::Depth(d)) => {
                    let img = &d.image;
                    let valid = img.depth.iter().copied().filter(|&z| z > 0.0);
                    let (lo, hi) =
                        valid.fold((f32::INFINITY, 0.0f32), |(a, b), z| (a.min(z), b.max(z)));
                    let span = (hi - lo).max(1e-6);
                    let pixels: Vec<egui::Color32> = img
                        .depth
                        .iter()
                        .map(|&z| {
                            if z > 0.0 {
                                // Near is bright, as depth viewers draw it.
                                let t = 1.0 - (z - lo) / span;
                                let c = crate::render::ColorMap::Viridis.eval(t);
                                egui::Color32::from_rgb(c[0], c[1], c[2])
                            } else {
                                egui::Color32::BLACK
                            }
                        })
                        .collect();
                    let image =
                        egui::ColorImage::new([img.width as usize, img.height as usize], pixels);
                    Some(ctx.load_texture("pipeline-depth", image, egui::TextureOptions::LINEAR))
                }
                _ => None,
            };
        }
        self.depth_texture.clone()
    }
}

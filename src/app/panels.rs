//! The panels around the viewport: menu bar and toolbar, layer panel, log, status bar, and
//! the keyboard shortcuts. They read the app and push [`Command`]s; nothing here changes
//! state directly except the persisted UI settings bound to widgets.

use egui::{Key, KeyboardShortcut, Modifiers, RichText};

use super::cases::CasesCommand;
use super::command::Command;
use super::inspector::InspectorApp;
use super::jobs::DialogPurpose;
use super::log::Level;
use super::selection::Op;
use super::state::{Reach, Tool};
use crate::cloud::io::Geometry;
use crate::render::Preset;

/// Actions with a keyboard shortcut.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Open files.
    Open,
    /// Save the active cloud with its selection.
    SaveCloud,
    /// Save a screenshot.
    Screenshot,
    /// Redo (before undo: its shortcut adds Shift).
    Redo,
    /// Redo, the other common binding.
    RedoY,
    /// Undo.
    Undo,
    /// Invert the selection.
    Invert,
    /// Clear the selection.
    Clear,
    /// Fit the view.
    Fit,
    /// A camera preset.
    Preset(Preset),
    /// A tool.
    Tool(Tool),
    /// Start or stop streaming to Rerun.
    Stream,
    /// Start recording to an `.rrd` file, or stop.
    Record,
    /// Show or hide the Pipeline panel.
    Pipeline,
    /// Show or hide the Grasp panel.
    Grasps,
    /// Open the next failure of the open batch (the Cases panel).
    NextFailure,
    /// Open the previous failure (before the next: its shortcut adds Shift).
    PreviousFailure,
}

/// The shortcut of `action`.
#[must_use]
pub fn shortcut(action: Action) -> KeyboardShortcut {
    let cmd = Modifiers::COMMAND;
    let (m, k) = match action {
        Action::Open => (cmd, Key::O),
        Action::SaveCloud => (cmd, Key::S),
        Action::Screenshot => (cmd | Modifiers::SHIFT, Key::S),
        Action::Redo => (cmd | Modifiers::SHIFT, Key::Z),
        Action::RedoY => (cmd, Key::Y),
        Action::Undo => (cmd, Key::Z),
        Action::Invert => (cmd, Key::I),
        Action::Clear => (cmd, Key::D),
        Action::Fit => (Modifiers::NONE, Key::F),
        Action::Stream => (cmd | Modifiers::SHIFT, Key::R),
        Action::Record => (cmd, Key::R),
        Action::Pipeline => (cmd, Key::P),
        Action::Grasps => (cmd, Key::G),
        // As an IDE steps through its problems.
        Action::NextFailure => (Modifiers::NONE, Key::F8),
        Action::PreviousFailure => (Modifiers::SHIFT, Key::F8),
        Action::Preset(p) => (
            Modifiers::NONE,
            match p {
                Preset::Front => Key::Num1,
                Preset::Back => Key::Num2,
                Preset::Side => Key::Num3,
                Preset::Left => Key::Num4,
                Preset::Top => Key::Num5,
                Preset::Bottom => Key::Num6,
                Preset::Iso => Key::Num7,
            },
        ),
        Action::Tool(t) => (
            Modifiers::NONE,
            match t {
                Tool::Navigate => Key::N,
                Tool::Pick => Key::P,
                Tool::Brush => Key::B,
                Tool::Erase => Key::E,
                Tool::Lasso => Key::L,
                Tool::Box => Key::R,
            },
        ),
    };
    KeyboardShortcut::new(m, k)
}

/// Every action with a shortcut, the more specific shortcuts first (so Ctrl+Shift+Z is
/// not taken for Ctrl+Z).
fn actions() -> Vec<Action> {
    let mut v = vec![
        Action::Screenshot,
        Action::Redo,
        Action::PreviousFailure,
        Action::NextFailure,
        Action::Stream,
        Action::Record,
        Action::Pipeline,
        Action::Grasps,
        Action::Open,
        Action::SaveCloud,
        Action::RedoY,
        Action::Undo,
        Action::Invert,
        Action::Clear,
        Action::Fit,
    ];
    v.extend(Preset::ALL.map(Action::Preset));
    v.extend(Tool::ALL.map(Action::Tool));
    v
}

fn command_of(action: Action, app: &InspectorApp) -> Command {
    match action {
        Action::Stream => Command::SetStreaming(app.stream.streaming().is_none()),
        Action::Record => match app.stream.recording() {
            Some(_) => Command::StopRecording,
            None => Command::Dialog(DialogPurpose::Record),
        },
        Action::Pipeline => Command::Pipeline(super::pipeline::PipelineCommand::Show(
            !app.state.show_pipeline,
        )),
        Action::Grasps => Command::Grasp(super::grasp::GraspCommand::Show(!app.state.show_grasps)),
        Action::NextFailure => Command::Cases(CasesCommand::NextFailure),
        Action::PreviousFailure => Command::Cases(CasesCommand::PreviousFailure),
        Action::Open => Command::Dialog(DialogPurpose::Open),
        Action::SaveCloud => Command::Dialog(DialogPurpose::SaveCloud),
        Action::Screenshot => Command::Dialog(DialogPurpose::Screenshot),
        Action::Redo | Action::RedoY => Command::Redo,
        Action::Undo => Command::Undo,
        Action::Invert => Command::InvertSelection,
        Action::Clear => Command::ClearSelection,
        Action::Fit => Command::FitView,
        Action::Preset(p) => Command::Preset(p),
        Action::Tool(t) => Command::SetTool(t),
    }
}

/// Commands of the shortcuts pressed this frame (none while a text field has focus).
pub fn shortcuts(ui: &egui::Ui, app: &InspectorApp) -> Vec<Command> {
    if ui.ctx().egui_wants_keyboard_input() {
        return Vec::new();
    }
    ui.ctx().input_mut(|i| {
        actions()
            .into_iter()
            .filter(|&a| i.consume_shortcut(&shortcut(a)))
            .map(|a| command_of(a, app))
            .collect()
    })
}

/// Files dropped on the window become layers.
pub fn dropped_files(ui: &egui::Ui, commands: &mut Vec<Command>) {
    let dropped = ui.ctx().input(|i| i.raw.dropped_files.clone());
    for f in dropped {
        commands.push(Command::Open(vec![f.path().to_path_buf()]));
    }
}

/// The shortcut of `action` as this platform writes it ("Ctrl+Z" or Cmd+Z).
fn keys(ui: &egui::Ui, action: Action) -> String {
    ui.ctx().format_shortcut(&shortcut(action))
}

/// A menu entry with its shortcut shown beside it and in its tooltip.
fn item(ui: &mut egui::Ui, label: &str, action: Action, enabled: bool) -> bool {
    let keys = keys(ui, action);
    ui.add_enabled(
        enabled,
        egui::Button::new(label).shortcut_text(keys.clone()),
    )
    .on_hover_text(format!("{label} ({keys})"))
    .clicked()
}

/// The menu bar and the toolbar.
pub fn menu_bar(app: &mut InspectorApp, ui: &mut egui::Ui) {
    egui::Panel::top("menu").show(ui, |ui| {
        egui::MenuBar::new().ui(ui, |ui| {
            file_menu(app, ui);
            view_menu(app, ui);
            selection_menu(app, ui);
            rerun_menu(app, ui);
            ui.separator();
            for t in Tool::ALL {
                let keys = keys(ui, Action::Tool(t));
                if ui
                    .selectable_label(app.state.tool == t, t.label())
                    .on_hover_text(format!("{} ({keys})", t.help()))
                    .clicked()
                {
                    app.queue(Command::SetTool(t));
                }
            }
        });
    });
}

fn file_menu(app: &mut InspectorApp, ui: &mut egui::Ui) {
    ui.menu_button("File", |ui| {
        if item(ui, "Open…", Action::Open, true) {
            app.queue(Command::Dialog(DialogPurpose::Open));
        }
        ui.menu_button("Open recent", |ui| {
            if app.state.recent.is_empty() {
                ui.label(RichText::new("nothing yet").weak());
            }
            for p in app.state.recent.clone() {
                if ui.button(p.display().to_string()).clicked() {
                    app.queue(Command::Open(vec![p]));
                }
            }
            ui.separator();
            if ui.button("Forget recent files").clicked() {
                app.queue(Command::ClearRecent);
            }
        });
        if ui
            .button("Open batch…")
            .on_hover_text(
                "List the cases of a `tosc batch` run directory in the Cases panel; \
                 F8 opens the next failure",
            )
            .clicked()
        {
            app.queue(Command::Dialog(DialogPurpose::OpenBatch));
        }
        ui.separator();
        let cloud = app.active_layer().is_some_and(|l| l.selection.is_some());
        if item(ui, "Save cloud with selection…", Action::SaveCloud, cloud) {
            app.queue(Command::Dialog(DialogPurpose::SaveCloud));
        }
        if item(ui, "Save screenshot…", Action::Screenshot, true) {
            app.queue(Command::Dialog(DialogPurpose::Screenshot));
        }
        ui.separator();
        if ui.button("Save view…").clicked() {
            app.queue(Command::Dialog(DialogPurpose::SaveView));
        }
        if ui.button("Load view…").clicked() {
            app.queue(Command::Dialog(DialogPurpose::LoadView));
        }
    });
}

fn rerun_menu(app: &mut InspectorApp, ui: &mut egui::Ui) {
    ui.menu_button("Rerun", |ui| {
        let streaming = app.stream.streaming().is_some();
        let keys = keys(ui, Action::Stream);
        let mut on = streaming;
        if ui
            .checkbox(&mut on, "Stream to Rerun")
            .on_hover_text(format!(
                "Send the scene to a running Rerun viewer (start one with `rerun`; \
                 `pip install rerun-sdk=={}` ships it) ({keys})",
                crate::record::SDK_VERSION
            ))
            .changed()
        {
            app.queue(Command::SetStreaming(on));
        }
        ui.horizontal(|ui| {
            ui.label("Viewer");
            ui.add_enabled(
                !streaming,
                egui::TextEdit::singleline(&mut app.state.rerun_url).desired_width(260.0),
            )
            .on_hover_text("The viewer's gRPC address (rerun+http://HOST:PORT/proxy)");
        });
        ui.separator();
        match app.stream.recording().map(std::path::Path::to_path_buf) {
            Some(path) => {
                if item(ui, "Stop recording", Action::Record, true) {
                    app.queue(Command::StopRecording);
                }
                ui.label(RichText::new(format!("to {}", path.display())).weak());
            }
            None => {
                if item(ui, "Record to file…", Action::Record, true) {
                    app.queue(Command::Dialog(DialogPurpose::Record));
                }
            }
        }
    });
}

fn view_menu(app: &mut InspectorApp, ui: &mut egui::Ui) {
    ui.menu_button("View", |ui| {
        if item(ui, "Fit to bounds", Action::Fit, true) {
            app.queue(Command::FitView);
        }
        ui.separator();
        for p in Preset::ALL {
            let label = format!("{} view", capitalise(p.name()));
            if item(ui, &label, Action::Preset(p), true) {
                app.queue(Command::Preset(p));
            }
        }
        ui.separator();
        ui.checkbox(&mut app.state.edl, "Eye-dome lighting")
            .on_hover_text("Darkens depth edges so dense clouds read as surfaces");
        let mut on = app.state.show_layers;
        if ui.checkbox(&mut on, "Layer panel").changed() {
            app.queue(Command::ShowLayers(on));
        }
        let mut on = app.state.show_log;
        if ui.checkbox(&mut on, "Log panel").changed() {
            app.queue(Command::ShowLog(on));
        }
        let keys = keys(ui, Action::Pipeline);
        let mut on = app.state.show_pipeline;
        if ui
            .checkbox(&mut on, "Pipeline panel")
            .on_hover_text(format!(
                "Run the completion pipeline on the active cloud and inspect each stage ({keys})"
            ))
            .changed()
        {
            app.queue(Command::Pipeline(super::pipeline::PipelineCommand::Show(
                on,
            )));
        }
        let grasp_keys = self::keys(ui, Action::Grasps);
        let mut on = app.state.show_grasps;
        if ui
            .checkbox(&mut on, "Grasp panel")
            .on_hover_text(format!(
                "Sample FlowGrasp's grasps on the restored shape or the active cloud ({grasp_keys})"
            ))
            .changed()
        {
            app.queue(Command::Grasp(super::grasp::GraspCommand::Show(on)));
        }
        let mut on = app.state.show_cases;
        if ui
            .checkbox(&mut on, "Cases panel")
            .on_hover_text("The cases of a batch run (File > Open batch…), failure by failure")
            .changed()
        {
            app.queue(Command::Cases(CasesCommand::Show(on)));
        }
        ui.separator();
        if ui
            .button("Reset layout")
            .on_hover_text(
                "Put every tab back where it starts (tabs can be dragged to split or stack)",
            )
            .clicked()
        {
            app.queue(Command::ResetLayout);
        }
    });
}

fn selection_menu(app: &mut InspectorApp, ui: &mut egui::Ui) {
    let sel = app.active_layer().and_then(|l| l.selection.as_ref());
    let (undo, redo, any) = sel.map_or((false, false, false), |s| {
        (s.can_undo(), s.can_redo(), !s.is_empty())
    });
    ui.menu_button("Selection", |ui| {
        if item(ui, "Undo", Action::Undo, undo) {
            app.queue(Command::Undo);
        }
        if item(ui, "Redo", Action::Redo, redo) {
            app.queue(Command::Redo);
        }
        ui.separator();
        if item(ui, "Invert", Action::Invert, any) {
            app.queue(Command::InvertSelection);
        }
        if item(ui, "Clear", Action::Clear, any) {
            app.queue(Command::ClearSelection);
        }
    });
}

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().chain(c).collect())
        .unwrap_or_default()
}

/// Points, selection, tool, running jobs and frame time.
pub fn status_bar(app: &InspectorApp, ui: &mut egui::Ui) {
    egui::Panel::bottom("status").show(ui, |ui| {
        ui.horizontal(|ui| {
            ui.label(format!("{} points", app.visible_points()));
            ui.separator();
            ui.label(format!("{} selected", app.selected_count()));
            ui.separator();
            ui.label(format!("tool: {}", app.state.tool.label()));
            if let Some(text) = rerun_status(app) {
                ui.separator();
                ui.label(text);
            }
            if let Some(job) = app.jobs.running().first() {
                ui.separator();
                ui.spinner();
                let more = app.jobs.running().len() - 1;
                ui.label(if more > 0 {
                    format!("{} (+{more})", job.label)
                } else {
                    job.label.clone()
                });
            }
            if let Some(ms) = app.frame_ms {
                ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                    // The update's own time, and the frame rate of the last frames drawn
                    // back to back (an orbit), drawing included.
                    let rate = app
                        .frame_period_ms
                        .filter(|p| *p > 0.0)
                        .map_or_else(String::new, |p| format!(" · {:.1} fps", 1e3 / p));
                    ui.label(format!("{ms:.1} ms/update{rate}")).on_hover_text(
                        "ms/update: this app's work per frame; fps: frames drawn back \
                             to back (an orbit), the GPU's drawing included",
                    );
                });
            }
        });
    });
}

/// The status bar's Rerun part: where the scene goes and whether it gets there.
fn rerun_status(app: &InspectorApp) -> Option<String> {
    use crate::record::ViewerState;
    let viewer = app.stream.streaming().map(|url| {
        let state = app
            .stream
            .status()
            .viewer
            .map_or(ViewerState::Connecting, |v| v.state);
        match state {
            ViewerState::Connecting => format!("Rerun: connecting to {url}"),
            ViewerState::Connected => "Rerun: streaming".to_owned(),
            ViewerState::Unreachable => "Rerun: no viewer".to_owned(),
            ViewerState::Disconnected { .. } => "Rerun: viewer gone".to_owned(),
        }
    });
    let file = app.stream.recording().map(|p| {
        format!(
            "● recording {}",
            p.file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
        )
    });
    match (viewer, file) {
        (None, None) => None,
        (Some(v), None) => Some(v),
        (None, Some(f)) => Some(f),
        (Some(v), Some(f)) => Some(format!("{v} · {f}")),
    }
}

/// Warnings and errors from loading and computing.
pub fn log_panel(app: &mut InspectorApp, ui: &mut egui::Ui) {
    ui.horizontal(|ui| {
        ui.strong("Log");
        if ui.small_button("Clear").clicked() {
            app.queue(Command::ClearLog);
        }
    });
    egui::ScrollArea::vertical()
        .id_salt("log-scroll")
        .stick_to_bottom(true)
        .auto_shrink([false, false])
        .show(ui, |ui| {
            for e in app.log.entries() {
                let (tag, color) = match e.level {
                    Level::Info => ("info", ui.visuals().weak_text_color()),
                    Level::Warn => ("warn", ui.visuals().warn_fg_color),
                    Level::Error => ("error", ui.visuals().error_fg_color),
                };
                ui.label(RichText::new(format!("{tag}: {}", e.text)).color(color));
            }
        });
}

/// Layers, selection tools and the picked point.
pub fn layer_panel(app: &mut InspectorApp, ui: &mut egui::Ui) {
    egui::ScrollArea::vertical()
        .id_salt("layers-scroll")
        .show(ui, |ui| {
            if app.scene.slots.is_empty() {
                ui.label(RichText::new("No layers: File > Open, or drop files").weak());
            }
            for i in 0..app.scene.slots.len() {
                layer_row(app, ui, i);
            }
            ui.separator();
            selection_tools(app, ui);
            if let Some(p) = app.picked.clone() {
                ui.separator();
                ui.strong("Picked point");
                egui::Grid::new("picked").num_columns(2).show(ui, |ui| {
                    ui.label("layer");
                    ui.label(&p.layer);
                    ui.end_row();
                    ui.label("index");
                    ui.label(p.index.to_string());
                    ui.end_row();
                    ui.label("position");
                    let [x, y, z] = p.position;
                    ui.label(format!("{x:.4}, {y:.4}, {z:.4}"));
                    ui.end_row();
                    for (name, value) in &p.attributes {
                        ui.label(name);
                        ui.label(value);
                        ui.end_row();
                    }
                });
            }
        });
}

fn layer_row(app: &mut InspectorApp, ui: &mut egui::Ui, i: usize) {
    let layer = &app.scene.slots[i].layer;
    let active = app.scene.active == Some(i);
    let mut visible = layer.visible;
    let name = layer.name.clone();
    let is_mesh = matches!(layer.geometry, Geometry::Mesh(_));
    let modes = layer.color_modes();
    let current = layer.color.clone();
    let mut size = layer.point_size;
    let selected = layer
        .selection
        .as_ref()
        .map(super::selection::Selection::count);
    let count = layer.point_count();
    ui.push_id(i, |ui| {
        ui.horizontal(|ui| {
            if ui
                .checkbox(&mut visible, "")
                .on_hover_text("Show or hide")
                .changed()
            {
                app.queue(Command::SetVisible(i, visible));
            }
            if ui
                .selectable_label(active, &name)
                .on_hover_text("Selection tools act on the active layer")
                .clicked()
            {
                app.queue(Command::SetActive(i));
            }
            if ui
                .small_button("x")
                .on_hover_text("Remove the layer")
                .clicked()
            {
                app.queue(Command::RemoveLayer(i));
            }
        });
        ui.indent("details", |ui| {
            let what = if is_mesh { "vertices" } else { "points" };
            ui.label(RichText::new(format!("{count} {what}")).weak());
            egui::ComboBox::from_label("colour")
                .selected_text(current.label())
                .show_ui(ui, |ui| {
                    for m in modes {
                        let label = m.label();
                        if ui.selectable_label(m == current, label).clicked() && m != current {
                            app.queue(Command::SetColor(i, m));
                        }
                    }
                });
            if is_mesh {
                if ui
                    .button("Sample to cloud")
                    .on_hover_text("Area-weighted surface samples, for selecting points")
                    .clicked()
                {
                    app.queue(Command::SampleMesh(i));
                }
            } else {
                if ui
                    .add(egui::Slider::new(&mut size, 0.5..=16.0).text("point size"))
                    .changed()
                {
                    app.queue(Command::SetPointSize(i, size));
                }
                if let Some(n) = selected {
                    ui.label(format!("{n} selected"));
                }
            }
        });
    });
}

fn selection_tools(app: &mut InspectorApp, ui: &mut egui::Ui) {
    ui.strong("Selection");
    ui.horizontal_wrapped(|ui| {
        for t in Tool::ALL
            .into_iter()
            .filter(|t| t.selects() || *t == Tool::Pick)
        {
            let keys = keys(ui, Action::Tool(t));
            if ui
                .selectable_label(app.state.tool == t, t.label())
                .on_hover_text(format!("{} ({keys})", t.help()))
                .clicked()
            {
                app.queue(Command::SetTool(t));
            }
        }
    });
    ui.add(egui::Slider::new(&mut app.state.brush_radius, 2.0..=100.0).text("brush radius"));
    egui::ComboBox::from_label("reach")
        .selected_text(app.state.reach.label())
        .show_ui(ui, |ui| {
            for r in Reach::ALL {
                if ui
                    .selectable_label(app.state.reach == r, r.label())
                    .clicked()
                {
                    app.queue(Command::SetReach(r));
                }
            }
        })
        .response
        .on_hover_text(
            "Front (depth): only points drawn in front; Front (HPR): hidden point removal \
             from the eye, for sparse clouds; Through: hidden points too",
        );
    ui.horizontal(|ui| {
        ui.label("lasso/box:");
        for (op, label) in [
            (Op::Add, "add"),
            (Op::Remove, "remove"),
            (Op::Replace, "replace"),
        ] {
            ui.selectable_value(&mut app.state.region_op, op, label);
        }
    });
    let sel = app.active_layer().and_then(|l| l.selection.as_ref());
    let (undo, redo) = sel.map_or((false, false), |s| (s.can_undo(), s.can_redo()));
    let cloud = sel.is_some();
    ui.horizontal_wrapped(|ui| {
        for (label, action, command, enabled) in [
            ("Undo", Action::Undo, Command::Undo, undo),
            ("Redo", Action::Redo, Command::Redo, redo),
            ("Invert", Action::Invert, Command::InvertSelection, cloud),
            ("Clear", Action::Clear, Command::ClearSelection, cloud),
        ] {
            let keys = keys(ui, action);
            if ui
                .add_enabled(enabled, egui::Button::new(label))
                .on_hover_text(format!("{label} ({keys})"))
                .clicked()
            {
                app.queue(command);
            }
        }
    });
}

/// The Pipeline tab: the panel's own drawing with what it reads of the app.
pub fn pipeline_tab(app: &mut InspectorApp, ui: &mut egui::Ui) -> Vec<Command> {
    let cx = super::pipeline::PanelContext {
        settings: &app.state.pipeline,
        has_cloud: app
            .scene
            .active_layer()
            .is_some_and(|l| l.selection.is_some()),
        deterministic: app.is_deterministic(),
    };
    app.pipeline.ui(ui, &cx)
}

/// The Grasp tab: the panel's own drawing with what it reads of the app.
pub fn grasp_tab(app: &mut InspectorApp, ui: &mut egui::Ui) -> Vec<Command> {
    let cx = super::grasp::PanelContext {
        settings: &app.state.grasp,
        params: &app.state.pipeline.params.grasp,
    };
    app.grasp.ui(ui, &cx)
}

/// The Cases tab: the panel's own drawing.
pub fn cases_tab(app: &mut InspectorApp, ui: &mut egui::Ui) -> Vec<Command> {
    let cx = super::cases::PanelContext {
        deterministic: app.is_deterministic(),
    };
    app.cases.ui(ui, &cx)
}

//! The 3D views: a renderer each, drawn through an `egui_wgpu` paint callback, mouse
//! navigation (one camera for both, so the views stay linked), and in the main view the
//! selection gestures (which become [`Command`]s).

use egui::{Color32, PointerButton, Pos2, Rect, Sense, Stroke, Vec2};

use super::command::Command;
use super::inspector::InspectorApp;
use super::scene::ViewId;
use super::selection::{Op, Region};
use super::state::Tool;
use crate::geom::camera::Camera;
use crate::render::{Legend, Renderer, View};

/// What lives in egui's `callback_resources`: a renderer per 3D view (each holds its
/// layers' GPU buffers and its own offscreen targets, so both views draw in one frame).
pub struct ViewportResources {
    /// The renderers, in [`ViewId::index`] order, built from egui's device and surface
    /// format.
    pub renderers: [Renderer; 2],
    /// Pixels per point the uploaded point sizes were computed for.
    pub pixels_per_point: f32,
}

/// A selection gesture in progress.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Gesture {
    /// None.
    #[default]
    None,
    /// A brush or eraser stroke; the last brush centre, pixels.
    Stroke([f32; 2]),
    /// A lasso outline, pixels.
    Lasso(Vec<[f32; 2]>),
    /// A box from this corner, pixels.
    Box([f32; 2]),
}

/// The paint callback: renders the scene in `prepare`, composites it in `paint`.
struct ViewportCallback {
    view: View,
    which: ViewId,
    /// The level of detail while the camera moves ([`Renderer::set_point_budget`]).
    point_budget: Option<usize>,
}

/// Points a view draws at most while its camera moves; at rest every point is drawn. On
/// llvmpipe through GL (the adapter the app takes without a GPU), an offscreen 800×600
/// frame of a 10M-point cloud costs 182 ms moving against 2.5 s at rest, the same as a
/// 1M-point cloud's moving frame (`benches/render.rs`, `render_lod_800x600`; the read-back
/// included, which the app does not pay).
pub const MOVING_POINT_BUDGET: usize = 500_000;

/// How long after the last camera move the views stay at the moving level of detail.
const SETTLE: std::time::Duration = std::time::Duration::from_millis(200);

impl eframe::egui_wgpu::CallbackTrait for ViewportCallback {
    fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen: &eframe::egui_wgpu::ScreenDescriptor,
        encoder: &mut wgpu::CommandEncoder,
        resources: &mut eframe::egui_wgpu::CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        if let Some(r) = resources.get_mut::<ViewportResources>() {
            let renderer = &mut r.renderers[self.which.index()];
            renderer.set_point_budget(self.point_budget);
            renderer.prepare(device, queue, encoder, &self.view);
        }
        Vec::new()
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        pass: &mut wgpu::RenderPass<'static>,
        resources: &eframe::egui_wgpu::CallbackResources,
    ) {
        if let Some(r) = resources.get::<ViewportResources>() {
            r.renderers[self.which.index()].paint(pass);
        }
    }
}

/// Pointer position → pixel coordinates of the viewport camera's image.
fn to_px(rect: Rect, pos: Pos2, ppp: f32) -> [f32; 2] {
    [(pos.x - rect.min.x) * ppp, (pos.y - rect.min.y) * ppp]
}

fn to_pos(rect: Rect, px: [f32; 2], ppp: f32) -> Pos2 {
    Pos2::new(rect.min.x + px[0] / ppp, rect.min.y + px[1] / ppp)
}

/// Draws the viewport and turns pointer input into camera moves and commands.
pub fn show(app: &mut InspectorApp, ui: &mut egui::Ui) {
    let (rect, response, ppp) = allocate(ui);
    let (w, h) = pixels(rect, ppp);
    app.viewport_px = (w, h);

    navigate(app, ui, &response, h);
    let camera = app.camera.to_camera(w, h);
    gestures(app, &response, rect, ppp, &camera);
    let painter = ui.painter_at(rect);
    paint(app, ui, &painter, rect, camera, ViewId::Main);
    if app.layers().next().is_none() {
        hint(
            ui,
            &painter,
            rect,
            "Open a cloud or mesh (Ctrl+O) or drop files here",
        );
    }
    overlay(app, ui, &painter, &response, rect, ppp);
}

/// The second view: the side-by-side candidate under the main view's camera (moving
/// either view moves both); navigation only, selections act in the main view.
pub fn show_second(app: &mut InspectorApp, ui: &mut egui::Ui) {
    let (rect, response, ppp) = allocate(ui);
    let (w, h) = pixels(rect, ppp);
    navigate(app, ui, &response, h);
    let camera = app.camera.to_camera(w, h);
    let painter = ui.painter_at(rect);
    paint(app, ui, &painter, rect, camera, ViewId::Second);
    if !app.scene.draws(ViewId::Second) {
        hint(ui, &painter, rect, "no candidate: Pipeline > side by side");
    }
}

/// The whole of `ui` as a view: its rectangle, its response, pixels per point.
fn allocate(ui: &mut egui::Ui) -> (Rect, egui::Response, f32) {
    let rect = ui.available_rect_before_wrap();
    let response = ui.allocate_rect(rect, Sense::click_and_drag());
    (rect, response, ui.ctx().pixels_per_point())
}

/// A view's size in pixels.
fn pixels(rect: Rect, ppp: f32) -> (u32, u32) {
    (
        (rect.width() * ppp).round().max(1.0) as u32,
        (rect.height() * ppp).round().max(1.0) as u32,
    )
}

/// A grey line of text in the middle of a view.
fn hint(ui: &egui::Ui, painter: &egui::Painter, rect: Rect, text: &str) {
    painter.text(
        rect.center(),
        egui::Align2::CENTER_CENTER,
        text,
        egui::FontId::proportional(16.0),
        ui.visuals().weak_text_color(),
    );
}

/// The view's renderer through a paint callback, or a note where there is no GPU.
fn paint(
    app: &InspectorApp,
    ui: &egui::Ui,
    painter: &egui::Painter,
    rect: Rect,
    camera: Camera,
    which: ViewId,
) {
    let bg = ui.visuals().extreme_bg_color;
    let mut view = View::new(camera);
    view.background = [bg.r(), bg.g(), bg.b(), 255];
    view.edl = app.edl();
    // While the camera moves (and shortly after), a stable subsample; then one more frame
    // at full detail.
    let point_budget = app.camera_moved.and_then(|at| {
        let left = SETTLE.checked_sub(at.elapsed())?;
        ui.ctx().request_repaint_after(left);
        Some(MOVING_POINT_BUDGET)
    });
    if app.has_gpu() {
        painter.add(eframe::egui_wgpu::Callback::new_paint_callback(
            rect,
            ViewportCallback {
                view,
                which,
                point_budget,
            },
        ));
    } else {
        painter.rect_filled(rect, 0.0, bg);
        painter.text(
            rect.center(),
            egui::Align2::CENTER_CENTER,
            "no GPU: the 3D view needs the wgpu renderer",
            egui::FontId::proportional(14.0),
            ui.visuals().warn_fg_color,
        );
    }
}

/// Orbit, pan and zoom.
fn navigate(app: &mut InspectorApp, ui: &egui::Ui, response: &egui::Response, h: u32) {
    let delta = response.drag_delta();
    let orbit_button = response.dragged_by(PointerButton::Middle)
        || (app.state.tool == Tool::Navigate && response.dragged_by(PointerButton::Primary));
    let ppp = ui.ctx().pixels_per_point();
    let mut moved = false;
    if orbit_button && delta != Vec2::ZERO {
        // 0.4° per point: a drag across a 900-point-wide view turns it once.
        app.camera.orbit(-0.4 * delta.x, 0.4 * delta.y);
        moved = true;
    }
    if response.dragged_by(PointerButton::Secondary) && delta != Vec2::ZERO {
        app.camera.pan(delta.x * ppp, delta.y * ppp, h);
        moved = true;
    }
    if response.hovered() {
        let scroll = ui.input(|i| i.smooth_scroll_delta.y);
        if scroll != 0.0 {
            app.camera.zoom((-0.002 * scroll).exp());
            moved = true;
        }
    }
    if moved {
        app.camera_moved = Some(std::time::Instant::now());
    }
}

/// Selection gestures of the active tool.
fn gestures(
    app: &mut InspectorApp,
    response: &egui::Response,
    rect: Rect,
    ppp: f32,
    camera: &Camera,
) {
    let tool = app.state.tool;
    let pos = response.interact_pointer_pos().map(|p| to_px(rect, p, ppp));
    let radius_px = app.state.brush_radius * ppp;
    match tool {
        Tool::Navigate => {}
        Tool::Pick => {
            if response.clicked_by(PointerButton::Primary)
                && let Some(at) = pos
            {
                app.push(Command::Pick {
                    at,
                    camera: *camera,
                });
            }
        }
        Tool::Brush | Tool::Erase => {
            let op = if tool == Tool::Brush {
                Op::Add
            } else {
                Op::Remove
            };
            let brush = |path| Command::Select {
                region: Region::Brush { path, radius_px },
                op,
                camera: *camera,
            };
            if response.clicked_by(PointerButton::Primary)
                && let Some(at) = pos
            {
                app.push(brush(vec![at]));
            }
            if response.drag_started_by(PointerButton::Primary)
                && let Some(at) = pos
            {
                app.push(Command::BeginStroke);
                app.push(brush(vec![at]));
                app.gesture = Gesture::Stroke(at);
            } else if response.dragged_by(PointerButton::Primary)
                && let Some(at) = pos
                && let Gesture::Stroke(last) = app.gesture.clone()
                && at != last
            {
                app.push(brush(vec![last, at]));
                app.gesture = Gesture::Stroke(at);
            }
            if response.drag_stopped_by(PointerButton::Primary) {
                app.push(Command::EndStroke);
                app.gesture = Gesture::None;
            }
        }
        Tool::Lasso => {
            if response.drag_started_by(PointerButton::Primary)
                && let Some(at) = pos
            {
                app.gesture = Gesture::Lasso(vec![at]);
            } else if response.dragged_by(PointerButton::Primary)
                && let (Some(at), Gesture::Lasso(path)) = (pos, &mut app.gesture)
                && path
                    .last()
                    .is_none_or(|l| (l[0] - at[0]).hypot(l[1] - at[1]) >= 2.0)
            {
                path.push(at);
            }
            if response.drag_stopped_by(PointerButton::Primary)
                && let Gesture::Lasso(path) = std::mem::take(&mut app.gesture)
            {
                let op = app.state.region_op;
                app.push(Command::Select {
                    region: Region::Lasso(path),
                    op,
                    camera: *camera,
                });
            }
        }
        Tool::Box => {
            if response.drag_started_by(PointerButton::Primary)
                && let Some(at) = pos
            {
                app.gesture = Gesture::Box(at);
            }
            if response.drag_stopped_by(PointerButton::Primary)
                && let (Gesture::Box(a), Some(b)) = (std::mem::take(&mut app.gesture), pos)
            {
                let op = app.state.region_op;
                app.push(Command::Select {
                    region: Region::Rect { a, b },
                    op,
                    camera: *camera,
                });
            }
        }
    }
}

/// The brush cursor, the gesture outline, the legend and the picked point.
fn overlay(
    app: &InspectorApp,
    ui: &egui::Ui,
    painter: &egui::Painter,
    response: &egui::Response,
    rect: Rect,
    ppp: f32,
) {
    let accent = Color32::from_rgb(255, 127, 14);
    let stroke = Stroke::new(1.5, accent);
    if matches!(app.state.tool, Tool::Brush | Tool::Erase)
        && let Some(p) = response.hover_pos()
    {
        painter.circle_stroke(p, app.state.brush_radius, stroke);
    }
    match &app.gesture {
        Gesture::Lasso(path) if path.len() > 1 => {
            let pts: Vec<Pos2> = path.iter().map(|&q| to_pos(rect, q, ppp)).collect();
            painter.add(egui::Shape::closed_line(pts, stroke));
        }
        Gesture::Box(a) => {
            if let Some(b) = response.interact_pointer_pos() {
                painter.rect_stroke(
                    Rect::from_two_pos(to_pos(rect, *a, ppp), b),
                    0.0,
                    stroke,
                    egui::StrokeKind::Middle,
                );
            }
        }
        _ => {}
    }
    if let Some(legend) = app.active_legend() {
        draw_legend(ui, painter, rect, legend);
    }
}

/// The active layer's legend, top right of the viewport.
fn draw_legend(ui: &egui::Ui, painter: &egui::Painter, rect: Rect, legend: &Legend) {
    let font = egui::FontId::proportional(12.0);
    let text = ui.visuals().text_color();
    let x = rect.max.x - 150.0;
    let mut y = rect.min.y + 10.0;
    let swatch = |y: f32, c: [u8; 3], label: String| {
        painter.rect_filled(
            Rect::from_min_size(Pos2::new(x, y), Vec2::splat(12.0)),
            2.0,
            Color32::from_rgb(c[0], c[1], c[2]),
        );
        painter.text(
            Pos2::new(x + 18.0, y + 6.0),
            egui::Align2::LEFT_CENTER,
            label,
            font.clone(),
            text,
        );
    };
    match legend {
        Legend::Labels(entries) => {
            for e in entries.iter().take(16) {
                let label = if e.name.is_empty() {
                    e.value.to_string()
                } else {
                    e.name.clone()
                };
                swatch(y, e.color, label);
                y += 16.0;
            }
        }
        Legend::Mask => {
            swatch(
                y,
                crate::render::color::MASK_SELECTED,
                "selected".to_owned(),
            );
            swatch(
                y + 16.0,
                crate::render::color::MASK_OTHER,
                "other".to_owned(),
            );
        }
        Legend::Scalar { map, min, max } => {
            for (k, t) in [1.0f32, 0.75, 0.5, 0.25, 0.0].into_iter().enumerate() {
                let v = min + t * (max - min);
                swatch(y + 16.0 * k as f32, map.eval(t), format!("{v:.4}"));
            }
        }
    }
}

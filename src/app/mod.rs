//! The inspector app (`tosc view`): an eframe window with a menu, a layer panel, the 3D
//! viewport drawn by [`crate::render`] through an `egui_wgpu` paint callback, selection
//! tools, a log and a status bar.
//!
//! - [`state`]: what persists between runs (recent files, panel and tool settings).
//! - [`command`]: what the UI asks for; applied after each frame is drawn, so the logic
//!   runs and is tested without a window.
//! - [`inspector`]: the app: runtime data and the command loop, which lends its parts to
//!   the panels as a [`host::Host`].
//! - [`scene`]: the layers of the two 3D views and their GPU and Rerun copies; [`log`]:
//!   the log panel's lines.
//! - [`layer`]: one layer per loaded cloud or mesh, its colouring and selection.
//! - [`selection`]: brush, lasso, box and pick through a `geom::camera::Camera`,
//!   front-only tests (rendered depth or HPR), undo and redo; no UI type.
//! - [`jobs`]: loading, sampling, screenshots and file dialogs on worker threads.
//! - [`pipeline`]: the Pipeline panel, the completion pipeline on the active cloud (a
//!   worker thread, the stepper, stage results as layers, the candidate gallery and
//!   plots); [`grasp`]: the Grasp panel (stage 9); [`cases`]: the Cases panel (a `tosc
//!   batch` run's cases, stepped failure by failure). Each is a struct that owns its state,
//!   draws itself returning [`Command`]s and applies its own commands.
//! - [`tiles`]: the dockable tiles (`egui_tiles`): the 3D views and the panels as tabs.
//! - `panels`, `viewport`: the menu, status bar, layer and log panels, the 3D views'
//!   drawing and input, shortcuts.
//!
//! egui and wgpu types stay inside this module and `render`.

pub mod cases;
pub mod command;
pub mod grasp;
pub mod host;
pub mod inspector;
pub mod jobs;
pub mod layer;
pub mod log;
mod panels;
pub mod pipeline;
pub mod scene;
pub mod selection;
pub mod state;
pub mod stream;
pub mod tiles;
mod viewport;

pub use command::Command;
pub use inspector::{InspectorApp, Picked};
pub use layer::{ColorMode, Layer};
pub use log::{Level, LogEntry};
pub use panels::{Action, shortcut};
pub use pipeline::{PipelineCommand, PipelinePanel, PipelineSettings, StepStatus};
pub use state::{AppState, Reach, Tool};
pub use tiles::{Layout, Pane};
pub use viewport::ViewportResources;

/// Why the window could not run.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// eframe could not open a window or a wgpu surface.
    #[error("cannot open the inspector window: {0}")]
    Window(String),
}

/// egui's wgpu set-up with the adapter [`crate::render::gpu::for_long_running`] picks
/// (on a machine without a GPU, llvmpipe through GL rather than lavapipe, which keeps memory
/// after every frame an orbit draws), and a device with the adapter's own limits (egui's
/// default asks GL for WebGL 2's, which have no storage buffers for the point splats).
/// `WGPU_BACKEND` still narrows the backends.
fn wgpu_options() -> eframe::egui_wgpu::WgpuConfiguration {
    use eframe::egui_wgpu::{WgpuConfiguration, WgpuSetup, WgpuSetupCreateNew};
    let mut setup = WgpuSetupCreateNew::without_display_handle();
    setup.native_adapter_selector = Some(std::sync::Arc::new(|adapters, surface| {
        crate::render::gpu::for_long_running(adapters, surface).ok_or_else(|| {
            "no adapter draws into this window with storage buffers in the vertex stage \
             (install Mesa's mesa-vulkan-drivers or libegl-mesa0 for a software one)"
                .to_owned()
        })
    }));
    setup.device_descriptor = std::sync::Arc::new(|adapter| wgpu::DeviceDescriptor {
        label: Some("tosc app"),
        required_limits: adapter.limits(),
        ..wgpu::DeviceDescriptor::default()
    });
    WgpuConfiguration {
        wgpu_setup: WgpuSetup::CreateNew(setup),
        ..WgpuConfiguration::default()
    }
}

/// Opens the inspector window, applying `start` first (files to open, a batch), and returns
/// when it closes (by itself after `quit_after_frames` frames, when given).
///
/// # Errors
/// [`AppError::Window`] when no window or GPU surface can be had (no display, no GPU
/// adapter: `tosc render` works without either).
pub fn run(start: Vec<Command>, quit_after_frames: Option<u32>) -> Result<(), AppError> {
    // Start-up is timed from here: argument parsing and the binary's loading come before.
    let since = std::time::Instant::now();
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("TOSC Inspector")
            .with_inner_size([1280.0, 800.0])
            .with_drag_and_drop(true),
        renderer: eframe::Renderer::Wgpu,
        // The renderer composites into egui's pass with no depth buffer and one sample.
        depth_buffer: 0,
        multisampling: 1,
        wgpu_options: wgpu_options(),
        ..eframe::NativeOptions::default()
    };
    eframe::run_native(
        "tosc-inspector",
        options,
        Box::new(move |cc| {
            let mut app = InspectorApp::from_creation(cc);
            if let Some(n) = quit_after_frames {
                app.quit_after_frames(n, since);
            }
            for c in start {
                app.push(c);
            }
            Ok(Box::new(app))
        }),
    )
    .map_err(|e| AppError::Window(e.to_string()))
}

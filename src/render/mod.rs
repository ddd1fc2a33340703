//! The renderer of the app and of headless pictures: point clouds as screen-space splats
//! (optionally with eye-dome lighting), lit triangle meshes (smooth or flat, opaque or
//! translucent), thick lines (frames, correspondences, skeletons, axes, a ground grid),
//! coloured by attribute with a legend.
//!
//! - [`camera`]: the orbit controller and presets; it yields the crate's one pinhole type,
//!   [`geom::camera::Camera`](crate::geom::camera::Camera), which the renderer draws with.
//! - [`scene`]: CPU-side items and builders from clouds, meshes and files.
//! - [`color`]: colour by label, mask, scalar (viridis, turbo), normal, file colour.
//! - [`renderer`]: wgpu pipelines built once per device and target format, with a
//!   `prepare` / `paint` split for an `egui_wgpu` paint callback or a headless frame.
//! - [`offscreen`], [`gpu`]: headless device choice and render-to-PNG.
//! - [`legend`]: colour bars and swatches drawn into images.
//!
//! WGSL lives in `shaders/` at the crate root. Rendering is deterministic: no
//! multisampling, no time-dependent state, items drawn in insertion order.
//!
//! # Headless
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use tosc::render::{CameraSpec, Offscreen, Preset, View, scene};
//! let mesh = tosc::shapes::generate(tosc::shapes::Category::Mug, 0).mesh;
//! let item = scene::mesh_item(&mesh, &scene::Style::default())?.item;
//! let mut off = Offscreen::new()?;
//! off.add(&item);
//! let camera = CameraSpec::Preset(Preset::Iso).resolve(&mesh.bounds().unwrap(), 320, 240);
//! off.render(&View::new(camera))?.write_png("mug.png".as_ref())?;
//! # Ok(()) }
//! ```
//!
//! # In an egui viewport
//! Build one [`Renderer`] from egui's render state (`Renderer::new(&rs.device,
//! Target::color(rs.target_format))`), put it in `callback_resources`, and paint through
//! an `egui_wgpu::CallbackTrait` whose `prepare` calls [`Renderer::prepare`] with egui's
//! encoder and a [`View`] whose camera is `OrbitCamera::to_camera(w, h)` at the widget's
//! pixel size, and whose `paint` calls [`Renderer::paint`]. One renderer holds one set of
//! scene targets, so it serves one viewport per frame.

pub mod camera;
pub mod color;
pub mod gpu;
pub mod legend;
pub mod offscreen;
pub mod renderer;
pub mod scene;

pub use camera::{CameraSpec, OrbitCamera, Preset};
pub use color::{ColorBy, ColorMap, Legend};
pub use gpu::Gpu;
pub use offscreen::{Image, OFFSCREEN_FORMAT, Offscreen};
pub use renderer::{Edl, ItemId, Renderer, Target, View};
pub use scene::{Item, Lines, Mesh, PointShading, PointSize, Points, SceneOptions, Shading};

/// What went wrong while rendering.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// No GPU adapter, not even a software one.
    #[error(
        "no GPU adapter found (backends tried: {tried}). Headless rendering needs a software \
         rasteriser: `apt-get install mesa-vulkan-drivers libvulkan1` (lavapipe, Vulkan) or \
         `apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri` (llvmpipe, GL); \
         WGPU_BACKEND=vulkan|gl picks one"
    )]
    NoAdapter {
        /// The backends asked.
        tried: String,
    },
    /// The adapter exists but refused a device.
    #[error("cannot open a device on {adapter}: {source}")]
    Device {
        /// Adapter name.
        adapter: String,
        /// wgpu's reason.
        source: wgpu::RequestDeviceError,
    },
    /// An image size of zero or beyond the adapter's texture limit.
    #[error("image size {width}x{height} is invalid (each side must be 1..={max} pixels)")]
    InvalidSize {
        /// Requested width.
        width: u32,
        /// Requested height.
        height: u32,
        /// The adapter's largest texture side.
        max: u32,
    },
    /// A colouring asks for what the geometry lacks.
    #[error("cannot colour by {name}: {detail}")]
    Attribute {
        /// What was asked for.
        name: String,
        /// Why it cannot be used.
        detail: String,
    },
    /// A GPU validation error or a failed read-back (a bug, or a broken driver).
    #[error("GPU error: {0}")]
    Gpu(String),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_adapter_says_what_to_install() {
        let e = RenderError::NoAdapter {
            tried: "VULKAN | GL".to_owned(),
        };
        let msg = e.to_string();
        assert!(msg.contains("mesa-vulkan-drivers") && msg.contains("libgl1-mesa-dri"));
        assert!(msg.contains("WGPU_BACKEND"));
    }
}

//! Headless rendering: the same [`Renderer`] painting into an offscreen texture that is
//! copied back to memory, then to a PNG. No window, no display; any adapter.

use std::path::Path;

use super::RenderError;
use super::gpu::Gpu;
use super::renderer::{ItemId, Renderer, Target, View};
use super::scene::Item;
use crate::cloud::io::{IoError, atomic_write};

/// Colour format of offscreen images. Linear `Rgba8Unorm` with sRGB bytes written by the
/// composite shader, the path egui's non-sRGB surfaces take too, so the PNGs show exactly
/// what the app would.
pub const OFFSCREEN_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;

/// An 8-bit sRGBA image, rows top to bottom.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `4 · width · height` bytes, RGBA.
    pub rgba: Vec<u8>,
}

impl Image {
    /// A `width` × `height` image filled with `color`.
    #[must_use]
    pub fn filled(width: u32, height: u32, color: [u8; 4]) -> Self {
        Self {
            width,
            height,
            rgba: color.repeat(width as usize * height as usize),
        }
    }

    /// The pixel at (x, y), `None` outside.
    #[must_use]
    pub fn pixel(&self, x: u32, y: u32) -> Option<[u8; 4]> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = 4 * (y as usize * self.width as usize + x as usize);
        self.rgba.get(i..i + 4).and_then(|s| s.try_into().ok())
    }

    /// Sets the pixel at (x, y); outside the image nothing happens.
    pub fn set_pixel(&mut self, x: u32, y: u32, color: [u8; 4]) {
        if x < self.width && y < self.height {
            let i = 4 * (y as usize * self.width as usize + x as usize);
            if let Some(p) = self.rgba.get_mut(i..i + 4) {
                p.copy_from_slice(&color);
            }
        }
    }

    /// PNG bytes (RGBA 8-bit, default compression: the same image gives the same bytes).
    ///
    /// # Errors
    /// The encoder's error, which only a zero-sized image causes.
    pub fn encode_png(&self) -> std::io::Result<Vec<u8>> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width, self.height);
            enc.set_color(png::ColorType::Rgba);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().map_err(std::io::Error::other)?;
            w.write_image_data(&self.rgba)
                .map_err(std::io::Error::other)?;
        }
        Ok(out)
    }

    /// Writes the image as a PNG, atomically.
    ///
    /// # Errors
    /// An [`IoError`] naming `path`.
    pub fn write_png(&self, path: &Path) -> Result<(), IoError> {
        let bytes = self.encode_png().map_err(|e| IoError::new(path, e))?;
        atomic_write(path, |w| w.write_all(&bytes))
    }

    /// Reads a PNG as 8-bit RGBA (golden images; `cloud::io::png::read_rgba8`).
    ///
    /// # Errors
    /// An [`IoError`] naming `path`: unreadable, or not a PNG.
    pub fn read_png(path: &Path) -> Result<Self, IoError> {
        let (width, height, rgba) = crate::cloud::io::png::read_rgba8(path)?;
        Ok(Self {
            width,
            height,
            rgba,
        })
    }
}

/// The offscreen texture and the buffer it is copied into.
struct Readback {
    size: (u32, u32),
    texture: wgpu::Texture,
    view: wgpu::TextureView,
    buffer: wgpu::Buffer,
    padded_row: u32,
}

/// A headless GPU, a renderer on it, and an offscreen target.
pub struct Offscreen {
    /// The device.
    pub gpu: Gpu,
    /// The renderer (add items through [`Offscreen::add`] or directly).
    pub renderer: Renderer,
    readback: Option<Readback>,
}

impl std::fmt::Debug for Offscreen {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Offscreen")
            .field("gpu", &self.gpu)
            .field("renderer", &self.renderer)
            .finish_non_exhaustive()
    }
}

impl Offscreen {
    /// Opens a headless device ([`Gpu::headless`]) and builds the renderer.
    ///
    /// # Errors
    /// What [`Gpu::headless`] returns when no adapter or device can be had.
    pub fn new() -> Result<Self, RenderError> {
        Self::with_gpu(Gpu::headless()?)
    }

    /// Builds the renderer on an open device.
    ///
    /// # Errors
    /// [`RenderError::Gpu`] when the adapter rejects a pipeline (a shader its backend
    /// cannot translate).
    pub fn with_gpu(gpu: Gpu) -> Result<Self, RenderError> {
        let scope = gpu.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let renderer = Renderer::new(&gpu.device, Target::color(OFFSCREEN_FORMAT));
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(RenderError::Gpu(format!(
                "building the pipelines on {}: {e}",
                gpu.describe()
            )));
        }
        Ok(Self {
            gpu,
            renderer,
            readback: None,
        })
    }

    /// Uploads an item.
    pub fn add(&mut self, item: &Item) -> ItemId {
        self.renderer.add(&self.gpu.device, item)
    }

    fn ensure_readback(&mut self, size: (u32, u32)) {
        if self.readback.as_ref().is_some_and(|r| r.size == size) {
            return;
        }
        let device = &self.gpu.device;
        let texture = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("tosc offscreen"),
            size: wgpu::Extent3d {
                width: size.0,
                height: size.1,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: OFFSCREEN_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
        let padded_row = (4 * size.0).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
        let buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("tosc readback"),
            size: u64::from(padded_row) * u64::from(size.1),
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        self.readback = Some(Readback {
            size,
            texture,
            view,
            buffer,
            padded_row,
        });
    }

    /// Renders one frame and copies it back.
    ///
    /// # Errors
    /// [`RenderError::InvalidSize`] for a zero or over-limit image size;
    /// [`RenderError::Gpu`] for a validation error or a failed read-back.
    pub fn render(&mut self, view: &View) -> Result<Image, RenderError> {
        let k = &view.camera.intrinsics;
        let max = self.gpu.device.limits().max_texture_dimension_2d;
        if k.width == 0 || k.height == 0 || k.width > max || k.height > max {
            return Err(RenderError::InvalidSize {
                width: k.width,
                height: k.height,
                max,
            });
        }
        let size = (k.width, k.height);
        self.ensure_readback(size);
        let device = &self.gpu.device;
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("tosc offscreen frame"),
        });
        self.renderer
            .prepare(device, &self.gpu.queue, &mut encoder, view);
        let Some(rb) = &self.readback else {
            return Err(RenderError::Gpu("offscreen target missing".to_owned()));
        };
        {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("tosc offscreen composite"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &rb.view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            self.renderer.paint(&mut pass);
        }
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &rb.texture,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &rb.buffer,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(rb.padded_row),
                    rows_per_image: Some(size.1),
                },
            },
            wgpu::Extent3d {
                width: size.0,
                height: size.1,
                depth_or_array_layers: 1,
            },
        );
        self.gpu.queue.submit([encoder.finish()]);
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(RenderError::Gpu(e.to_string()));
        }

        let (tx, rx) = std::sync::mpsc::channel();
        rb.buffer.map_async(wgpu::MapMode::Read, .., move |r| {
            // The receiver lives until after the poll below, so a send cannot fail
            // in a way that matters.
            let _ = tx.send(r);
        });
        device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::Gpu(format!("waiting for the frame: {e}")))?;
        match rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(RenderError::Gpu(format!("mapping the frame: {e}"))),
            Err(_) => return Err(RenderError::Gpu("the frame was never mapped".to_owned())),
        }
        let row = 4 * size.0 as usize;
        let mut rgba = Vec::with_capacity(row * size.1 as usize);
        {
            let data = rb
                .buffer
                .get_mapped_range(..)
                .map_err(|e| RenderError::Gpu(format!("reading the frame: {e}")))?;
            for r in data.chunks(rb.padded_row as usize).take(size.1 as usize) {
                rgba.extend_from_slice(&r[..row]);
            }
        }
        rb.buffer.unmap();
        Ok(Image {
            width: size.0,
            height: size.1,
            rgba,
        })
    }
}

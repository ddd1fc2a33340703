//! The renderer: pipelines built once from a device and a target description, GPU copies
//! of scene items, and a `prepare` / `paint` split that fits an `egui_wgpu` paint
//! callback as well as a headless frame.
//!
//! `prepare` records the scene into the renderer's own colour + depth targets (sized to
//! the camera's image) in the caller's command encoder; `paint` records one full-screen
//! triangle into the caller's render pass that copies that image there, applying
//! eye-dome lighting. The caller's pass needs no depth buffer, and may be of any colour
//! format and sample count given at construction ([`Target`]).

use std::collections::BTreeMap;

use bytemuck::{Pod, Zeroable};
use glam::{Mat4, Vec3};
use wgpu::util::DeviceExt;

use super::camera::{projection_matrix, view_matrix};
use super::scene::{Item, Lines, Mesh, MeshColors, PointShading, PointSize, Points, Shading};
use crate::cloud::Bounds;
use crate::geom::camera::Camera;

/// The colour format of the scene target: sRGB-encoded values in a linear format, so
/// unlit colours pass through bit-exactly and the composite controls the encoding.
pub const SCENE_COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
/// Depth format of the scene target (reverse Z).
pub const SCENE_DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// Points per GPU buffer: 4 Mi points are 48 MiB of positions, under wgpu's default
/// 128 MiB storage binding limit; bigger clouds use several buffers.
const POINTS_PER_CHUNK: usize = 1 << 22;

/// The render pass `paint` will record into.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Target {
    /// Its colour format (egui's surface format, or the offscreen one).
    pub format: wgpu::TextureFormat,
    /// Its depth attachment's format, if it has one (the composite neither tests nor
    /// writes it).
    pub depth_format: Option<wgpu::TextureFormat>,
    /// Its sample count.
    pub sample_count: u32,
}

impl Target {
    /// A single-sample pass with a colour attachment only.
    #[must_use]
    pub fn color(format: wgpu::TextureFormat) -> Self {
        Self {
            format,
            depth_format: None,
            sample_count: 1,
        }
    }
}

/// Eye-dome lighting settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Edl {
    /// Darkening per unit of log2 depth step (0 turns it off).
    pub strength: f32,
    /// Distance to the neighbours compared, pixels.
    pub radius_px: f32,
}

impl Default for Edl {
    fn default() -> Self {
        Self {
            strength: 40.0,
            radius_px: 1.5,
        }
    }
}

/// Everything about one frame that is not scene content.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// The camera; its intrinsics give the image size.
    pub camera: Camera,
    /// Background, sRGBA.
    pub background: [u8; 4],
    /// Eye-dome lighting, or none.
    pub edl: Option<Edl>,
}

impl View {
    /// A view through `camera` on a white background, without eye-dome lighting.
    #[must_use]
    pub fn new(camera: Camera) -> Self {
        Self {
            camera,
            background: [255, 255, 255, 255],
            edl: None,
        }
    }
}

/// Handle of an uploaded item.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ItemId(u64);

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct FrameUniform {
    view: [[f32; 4]; 4],
    proj: [[f32; 4]; 4],
    viewport: [f32; 4],
    light: [f32; 4],
    params: [f32; 4],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct ItemUniform {
    model_view: [[f32; 4]; 4],
    params: [f32; 4],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct CompositeUniform {
    size: [f32; 4],
    edl: [f32; 4],
    flags: [f32; 4],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct MeshVertex {
    position: [f32; 3],
    normal: [f32; 3],
    color: [u8; 4],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct LineInstance {
    a: [f32; 3],
    b: [f32; 3],
    color: [u8; 4],
}

/// GPU side of one item.
enum GpuKind {
    Points {
        /// Colours (for recolouring), the bind group of positions + colours, and the
        /// count, per chunk.
        chunks: Vec<(wgpu::Buffer, wgpu::BindGroup, u32)>,
        size: PointSize,
        shading: PointShading,
    },
    Mesh {
        vertices: wgpu::Buffer,
        count: u32,
        shading: Shading,
        opacity: f32,
    },
    Lines {
        instances: wgpu::Buffer,
        count: u32,
        width_px: f32,
    },
}

struct GpuItem {
    kind: GpuKind,
    uniform: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    transform: Mat4,
    visible: bool,
    bounds: Option<Bounds>,
}

/// Scene-sized textures, rebuilt when the image size changes.
struct SceneTargets {
    size: (u32, u32),
    color: wgpu::TextureView,
    depth: wgpu::TextureView,
    composite: wgpu::BindGroup,
}

/// Point, mesh and line renderer; see the module docs.
pub struct Renderer {
    target: Target,
    frame_buffer: wgpu::Buffer,
    frame_group: wgpu::BindGroup,
    item_layout: wgpu::BindGroupLayout,
    points_layout: wgpu::BindGroupLayout,
    points: wgpu::RenderPipeline,
    mesh_opaque: wgpu::RenderPipeline,
    mesh_blend: wgpu::RenderPipeline,
    lines: wgpu::RenderPipeline,
    composite: wgpu::RenderPipeline,
    composite_layout: wgpu::BindGroupLayout,
    composite_buffer: wgpu::Buffer,
    scene: Option<SceneTargets>,
    items: BTreeMap<ItemId, GpuItem>,
    next_id: u64,
    /// Points drawn per frame at most ([`Self::set_point_budget`]); `None`: every point.
    point_budget: Option<usize>,
    /// Every `stride`-th point of each chunk is drawn this frame (1: all).
    stride: u32,
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer")
            .field("target", &self.target)
            .field("items", &self.items.len())
            .finish_non_exhaustive()
    }
}

fn uniform_layout(device: &wgpu::Device, label: &str) -> wgpu::BindGroupLayout {
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(label),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }],
    })
}

fn uniform_buffer(device: &wgpu::Device, label: &str, size: usize) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: size as u64,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

/// How a scene pipeline blends and writes depth.
#[derive(Clone, Copy)]
enum Blend {
    Opaque,
    /// Alpha blending, depth tested and written (lines).
    AlphaWrite,
    /// Alpha blending, depth tested only (translucent meshes).
    AlphaTestOnly,
}

struct PipelineSpec<'a> {
    label: &'a str,
    shader: &'a wgpu::ShaderModule,
    vs: &'a str,
    fs: &'a str,
    buffers: &'a [Option<wgpu::VertexBufferLayout<'a>>],
    topology: wgpu::PrimitiveTopology,
    blend: Blend,
}

fn scene_pipeline(
    device: &wgpu::Device,
    layout: &wgpu::PipelineLayout,
    spec: &PipelineSpec<'_>,
) -> wgpu::RenderPipeline {
    let (blend, write) = match spec.blend {
        Blend::Opaque => (None, true),
        Blend::AlphaWrite => (Some(wgpu::BlendState::ALPHA_BLENDING), true),
        Blend::AlphaTestOnly => (Some(wgpu::BlendState::ALPHA_BLENDING), false),
    };
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(spec.label),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module: spec.shader,
            entry_point: Some(spec.vs),
            compilation_options: wgpu::PipelineCompilationOptions::default(),
            buffers: spec.buffers,
        },
        primitive: wgpu::PrimitiveState {
            topology: spec.topology,
            cull_mode: None,
            ..wgpu::PrimitiveState::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: SCENE_DEPTH_FORMAT,
            depth_write_enabled: Some(write),
            // Reverse Z: nearer is larger.
            depth_compare: Some(wgpu::CompareFunction::Greater),
            stencil: wgpu::StencilState::default(),
            bias: wgpu::DepthBiasState::default(),
        }),
        multisample: wgpu::MultisampleState::default(),
        fragment: Some(wgpu::FragmentState {
            module: spec.shader,
            entry_point: Some(spec.fs),
            compilation_options: wgpu::PipelineCompilationOptions::default(),
            targets: &[Some(wgpu::ColorTargetState {
                format: SCENE_COLOR_FORMAT,
                blend,
                write_mask: wgpu::ColorWrites::ALL,
            })],
        }),
        multiview_mask: None,
        cache: None,
    })
}

/// The pipeline that copies the scene target into the caller's pass, and its layout.
fn composite_pipeline(
    device: &wgpu::Device,
    shader: &wgpu::ShaderModule,
    target: Target,
) -> (wgpu::RenderPipeline, wgpu::BindGroupLayout) {
    let composite_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("tosc composite"),
        entries: &[
            wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            },
            wgpu::BindGroupLayoutEntry {
                binding: 1,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Texture {
                    sample_type: wgpu::TextureSampleType::Float { filterable: false },
                    view_dimension: wgpu::TextureViewDimension::D2,
                    multisampled: false,
                },
                count: None,
            },
            wgpu::BindGroupLayoutEntry {
                binding: 2,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Texture {
                    // Depth read as unfilterable float (see composite.wgsl).
                    sample_type: wgpu::TextureSampleType::Float { filterable: false },
                    view_dimension: wgpu::TextureViewDimension::D2,
                    multisampled: false,
                },
                count: None,
            },
        ],
    });
    let composite_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("tosc composite"),
        bind_group_layouts: &[Some(&composite_layout)],
        immediate_size: 0,
    });
    let composite = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("tosc composite"),
        layout: Some(&composite_pl),
        vertex: wgpu::VertexState {
            module: shader,
            entry_point: Some("vs_full"),
            compilation_options: wgpu::PipelineCompilationOptions::default(),
            buffers: &[],
        },
        primitive: wgpu::PrimitiveState::default(),
        depth_stencil: target.depth_format.map(|format| wgpu::DepthStencilState {
            format,
            depth_write_enabled: Some(false),
            depth_compare: Some(wgpu::CompareFunction::Always),
            stencil: wgpu::StencilState::default(),
            bias: wgpu::DepthBiasState::default(),
        }),
        multisample: wgpu::MultisampleState {
            count: target.sample_count.max(1),
            ..wgpu::MultisampleState::default()
        },
        fragment: Some(wgpu::FragmentState {
            module: shader,
            entry_point: Some("fs_composite"),
            compilation_options: wgpu::PipelineCompilationOptions::default(),
            targets: &[Some(wgpu::ColorTargetState {
                format: target.format,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            })],
        }),
        multiview_mask: None,
        cache: None,
    });
    (composite, composite_layout)
}

fn shader(device: &wgpu::Device, label: &str, source: &str) -> wgpu::ShaderModule {
    device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    })
}

const COMMON_WGSL: &str = include_str!("../../shaders/common.wgsl");

impl Renderer {
    /// Builds every pipeline for passes described by `target`.
    ///
    /// Points are pulled from storage buffers in the vertex shader, so the device needs
    /// vertex-stage storage buffers (`DownlevelFlags::VERTEX_STORAGE`): every Vulkan,
    /// Metal, DX12 and desktop GL 4.3+ adapter has them, lavapipe and llvmpipe included;
    /// WebGL 2 does not.
    #[must_use]
    #[allow(clippy::too_many_lines)] // one pipeline after another, each spelled out
    pub fn new(device: &wgpu::Device, target: Target) -> Self {
        let frame_layout = uniform_layout(device, "tosc frame");
        let item_layout = uniform_layout(device, "tosc item");
        let frame_buffer = uniform_buffer(device, "tosc frame", size_of::<FrameUniform>());
        let frame_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("tosc frame"),
            layout: &frame_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: frame_buffer.as_entire_binding(),
            }],
        });
        let scene_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("tosc scene"),
            bind_group_layouts: &[Some(&frame_layout), Some(&item_layout)],
            immediate_size: 0,
        });
        let storage = |binding| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::VERTEX,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only: true },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let points_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("tosc point data"),
            entries: &[storage(0), storage(1)],
        });
        let points_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("tosc points"),
            bind_group_layouts: &[
                Some(&frame_layout),
                Some(&item_layout),
                Some(&points_layout),
            ],
            immediate_size: 0,
        });
        let points_src = format!(
            "{COMMON_WGSL}\n{}",
            include_str!("../../shaders/points.wgsl")
        );
        let mesh_src = format!("{COMMON_WGSL}\n{}", include_str!("../../shaders/mesh.wgsl"));
        let lines_src = format!(
            "{COMMON_WGSL}\n{}",
            include_str!("../../shaders/lines.wgsl")
        );
        let points_sh = shader(device, "tosc points", &points_src);
        let mesh_sh = shader(device, "tosc mesh", &mesh_src);
        let lines_sh = shader(device, "tosc lines", &lines_src);
        let composite_sh = shader(
            device,
            "tosc composite",
            include_str!("../../shaders/composite.wgsl"),
        );

        let mesh_buffers = [Some(wgpu::VertexBufferLayout {
            array_stride: size_of::<MeshVertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Unorm8x4],
        })];
        let line_buffers = [Some(wgpu::VertexBufferLayout {
            array_stride: size_of::<LineInstance>() as u64,
            step_mode: wgpu::VertexStepMode::Instance,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Unorm8x4],
        })];
        let spec = |label, sh, vs, fs, buffers, topology, blend| PipelineSpec {
            label,
            shader: sh,
            vs,
            fs,
            buffers,
            topology,
            blend,
        };
        let strip = wgpu::PrimitiveTopology::TriangleStrip;
        let list = wgpu::PrimitiveTopology::TriangleList;
        let points = scene_pipeline(
            device,
            &points_pl,
            &spec(
                "tosc points",
                &points_sh,
                "vs_point",
                "fs_point",
                &[],
                list,
                Blend::Opaque,
            ),
        );
        let mesh_opaque = scene_pipeline(
            device,
            &scene_layout,
            &spec(
                "tosc mesh",
                &mesh_sh,
                "vs_mesh",
                "fs_mesh",
                &mesh_buffers,
                list,
                Blend::Opaque,
            ),
        );
        let mesh_blend = scene_pipeline(
            device,
            &scene_layout,
            &spec(
                "tosc mesh translucent",
                &mesh_sh,
                "vs_mesh",
                "fs_mesh",
                &mesh_buffers,
                list,
                Blend::AlphaTestOnly,
            ),
        );
        let lines = scene_pipeline(
            device,
            &scene_layout,
            &spec(
                "tosc lines",
                &lines_sh,
                "vs_line",
                "fs_line",
                &line_buffers,
                strip,
                Blend::AlphaWrite,
            ),
        );

        let (composite, composite_layout) = composite_pipeline(device, &composite_sh, target);
        let composite_buffer =
            uniform_buffer(device, "tosc composite", size_of::<CompositeUniform>());
        Self {
            target,
            frame_buffer,
            frame_group,
            item_layout,
            points_layout,
            points,
            mesh_opaque,
            mesh_blend,
            lines,
            composite,
            composite_layout,
            composite_buffer,
            scene: None,
            items: BTreeMap::new(),
            next_id: 0,
            point_budget: None,
            stride: 1,
        }
    }

    /// The pass description this renderer paints into.
    #[must_use]
    pub fn target(&self) -> Target {
        self.target
    }

    /// Uploads `item`; it is drawn from the next frame on, in the order items were added
    /// (translucent meshes after everything opaque). The copy happens with the queue's next
    /// submit (which every frame makes); until then wgpu holds a staging copy.
    pub fn add(&mut self, device: &wgpu::Device, item: &Item) -> ItemId {
        let kind = match item {
            Item::Points(p) => upload_points(device, &self.points_layout, p),
            Item::Mesh(m) => upload_mesh(device, m),
            Item::Lines(l) => upload_lines(device, l),
        };
        let uniform = uniform_buffer(device, "tosc item", size_of::<ItemUniform>());
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("tosc item"),
            layout: &self.item_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: uniform.as_entire_binding(),
            }],
        });
        let id = ItemId(self.next_id);
        self.next_id += 1;
        self.items.insert(
            id,
            GpuItem {
                kind,
                uniform,
                bind_group,
                transform: Mat4::IDENTITY,
                visible: true,
                bounds: item.bounds(),
            },
        );
        id
    }

    /// Removes an item (unknown ids are ignored).
    pub fn remove(&mut self, id: ItemId) {
        self.items.remove(&id);
    }

    /// Level of detail: from the next [`Self::prepare`] on, draw at most about `budget`
    /// points over all point items: every k-th point of each, the same points every frame
    /// (a stable subsample), k the smallest stride that fits. `None` draws every point.
    /// Only drawing changes: the items, their colours and everything selected stay whole.
    /// The app asks for it while the camera moves (a cloud of ten million points orbits at
    /// a subsample, and rests at full detail).
    pub fn set_point_budget(&mut self, budget: Option<usize>) {
        self.point_budget = budget.map(|b| b.max(1));
    }

    /// The stride of the last prepared frame: every `stride`-th point was drawn.
    #[must_use]
    pub fn point_stride(&self) -> u32 {
        self.stride
    }

    /// Removes every item.
    pub fn clear(&mut self) {
        self.items.clear();
    }

    /// Number of items.
    #[must_use]
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// Whether there is no item.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Shows or hides an item. Returns false for an unknown id.
    pub fn set_visible(&mut self, id: ItemId, visible: bool) -> bool {
        self.items.get_mut(&id).is_some_and(|i| {
            i.visible = visible;
            true
        })
    }

    /// Places an item with a model-to-world similarity (rotation, translation, uniform
    /// scale: the aligned candidates of Eq. 1). Returns false for an unknown id.
    pub fn set_transform(&mut self, id: ItemId, transform: Mat4) -> bool {
        self.items.get_mut(&id).is_some_and(|i| {
            i.transform = transform;
            true
        })
    }

    /// Replaces a point item's colours (a new colour-by) without re-uploading positions.
    /// Returns false for an unknown id, a non-point item or a length mismatch.
    pub fn set_point_colors(
        &mut self,
        queue: &wgpu::Queue,
        id: ItemId,
        colors: &[[u8; 4]],
    ) -> bool {
        let Some(GpuItem {
            kind: GpuKind::Points { chunks, .. },
            ..
        }) = self.items.get(&id)
        else {
            return false;
        };
        let total: usize = chunks.iter().map(|c| c.2 as usize).sum();
        if total != colors.len() {
            return false;
        }
        for ((buf, _, _), part) in chunks.iter().zip(colors.chunks(POINTS_PER_CHUNK)) {
            queue.write_buffer(buf, 0, bytemuck::cast_slice(part));
        }
        true
    }

    /// World bounds of the visible items (their transforms applied), `None` when nothing
    /// is visible.
    #[must_use]
    pub fn bounds(&self) -> Option<Bounds> {
        let mut out = None;
        for item in self.items.values().filter(|i| i.visible) {
            if let Some(b) = item.bounds {
                let corners =
                    box_corners(&b).map(|c| item.transform.transform_point3(c).to_array());
                out = super::scene::union(out, Bounds::of(&corners));
            }
        }
        out
    }

    /// A near plane that keeps everything visible in front of it: 90 % of the nearest
    /// bounds corner's depth, or a thousandth of the scene size when the camera is inside
    /// the bounds. Reverse Z makes precision depend little on it.
    fn near_plane(&self, camera: &Camera) -> f32 {
        let Some(b) = self.bounds() else { return 0.01 };
        let min_z = box_corners(&b)
            .iter()
            .map(|&c| camera.pose.world_to_camera(c).z)
            .fold(f32::INFINITY, f32::min);
        let floor = (1e-3 * b.diagonal()).max(1e-5);
        if min_z > floor { 0.9 * min_z } else { floor }
    }

    fn ensure_targets(&mut self, device: &wgpu::Device, size: (u32, u32)) {
        if self.scene.as_ref().is_some_and(|s| s.size == size) {
            return;
        }
        let extent = wgpu::Extent3d {
            width: size.0,
            height: size.1,
            depth_or_array_layers: 1,
        };
        let texture = |label, format| {
            device
                .create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size: extent,
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage: wgpu::TextureUsages::RENDER_ATTACHMENT
                        | wgpu::TextureUsages::TEXTURE_BINDING,
                    view_formats: &[],
                })
                .create_view(&wgpu::TextureViewDescriptor::default())
        };
        let color = texture("tosc scene colour", SCENE_COLOR_FORMAT);
        let depth = texture("tosc scene depth", SCENE_DEPTH_FORMAT);
        let composite = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("tosc composite"),
            layout: &self.composite_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: self.composite_buffer.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(&color),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: wgpu::BindingResource::TextureView(&depth),
                },
            ],
        });
        self.scene = Some(SceneTargets {
            size,
            color,
            depth,
            composite,
        });
    }

    /// Records the scene as seen by `view` into the renderer's own targets, in
    /// `encoder` (egui's encoder in a paint callback's `prepare`, or a headless one).
    /// Follow with [`Self::paint`] in a pass on the caller's target.
    pub fn prepare(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        encoder: &mut wgpu::CommandEncoder,
        view: &View,
    ) {
        let k = &view.camera.intrinsics;
        let size = (k.width.max(1), k.height.max(1));
        self.ensure_targets(device, size);
        let near = self.near_plane(&view.camera);
        // Light from above left, slightly behind the eye (camera frame: y down, z forward).
        let light = Vec3::new(-0.35, -0.55, -1.0).normalize();
        let frame = FrameUniform {
            view: view_matrix(&view.camera.pose).to_cols_array_2d(),
            proj: projection_matrix(k, near).to_cols_array_2d(),
            viewport: [
                size.0 as f32,
                size.1 as f32,
                1.0 / size.0 as f32,
                1.0 / size.1 as f32,
            ],
            light: [light.x, light.y, light.z, 0.3],
            params: [near, 0.12, 0.0, 0.0],
        };
        queue.write_buffer(&self.frame_buffer, 0, bytemuck::bytes_of(&frame));
        let view_from_world = view_matrix(&view.camera.pose);
        let points: usize = self
            .items
            .values()
            .filter(|i| i.visible)
            .map(|i| match &i.kind {
                GpuKind::Points { chunks, .. } => chunks.iter().map(|c| c.2 as usize).sum(),
                _ => 0,
            })
            .sum();
        self.stride = self.point_budget.map_or(1, |b| {
            u32::try_from(points.div_ceil(b).max(1)).unwrap_or(u32::MAX)
        });
        let stride = self.stride as f32;
        for item in self.items.values() {
            let params = match &item.kind {
                GpuKind::Points { size, shading, .. } => {
                    let (d, metres) = match *size {
                        PointSize::Pixels(d) => (d, 0.0),
                        PointSize::Metres(d) => (d, 1.0),
                    };
                    let sphere = f32::from(u8::from(*shading == PointShading::Sphere));
                    [d, metres, sphere, stride]
                }
                GpuKind::Mesh {
                    shading, opacity, ..
                } => [
                    f32::from(u8::from(*shading == Shading::Flat)),
                    *opacity,
                    0.0,
                    0.0,
                ],
                GpuKind::Lines { width_px, .. } => [*width_px, 0.0, 0.0, 0.0],
            };
            let u = ItemUniform {
                model_view: (view_from_world * item.transform).to_cols_array_2d(),
                params,
            };
            queue.write_buffer(&item.uniform, 0, bytemuck::bytes_of(&u));
        }
        let edl = view.edl.unwrap_or(Edl {
            strength: 0.0,
            radius_px: 0.0,
        });
        let comp = CompositeUniform {
            size: [
                size.0 as f32,
                size.1 as f32,
                1.0 / size.0 as f32,
                1.0 / size.1 as f32,
            ],
            // Steps beyond 0.03 in log2 depth (2 %) count as 0.03, so a pixel darkens to
            // no less than exp(-0.03 · strength) (30 % at the default strength): edges
            // read firmly, and the far side seen through gaps between splats does not go
            // black.
            edl: [edl.strength.max(0.0), edl.radius_px.max(0.0), 0.03, 0.0],
            flags: [
                f32::from(u8::from(self.target.format.is_srgb())),
                0.0,
                0.0,
                0.0,
            ],
        };
        queue.write_buffer(&self.composite_buffer, 0, bytemuck::bytes_of(&comp));

        self.record_scene(encoder, view.background);
    }

    /// The scene pass: opaque items in insertion order, then translucent meshes.
    fn record_scene(&self, encoder: &mut wgpu::CommandEncoder, background: [u8; 4]) {
        let Some(targets) = &self.scene else { return };
        let bg = background.map(|c| f64::from(c) / 255.0);
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("tosc scene"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &targets.color,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    // The target holds sRGB-encoded values, so the bytes go in as they are.
                    load: wgpu::LoadOp::Clear(wgpu::Color {
                        r: bg[0],
                        g: bg[1],
                        b: bg[2],
                        a: bg[3],
                    }),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &targets.depth,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(0.0),
                    store: wgpu::StoreOp::Store,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_bind_group(0, &self.frame_group, &[]);
        let visible = || self.items.values().filter(|i| i.visible);
        // Opaque first, in insertion order; then translucent meshes, in insertion order.
        for item in visible() {
            pass.set_bind_group(1, &item.bind_group, &[]);
            match &item.kind {
                GpuKind::Points { chunks, .. } => {
                    pass.set_pipeline(&self.points);
                    for (_, data, n) in chunks {
                        pass.set_bind_group(2, data, &[]);
                        pass.draw(0..3 * n.div_ceil(self.stride), 0..1);
                    }
                }
                GpuKind::Mesh {
                    vertices,
                    count,
                    opacity,
                    ..
                } if *opacity >= 1.0 => {
                    pass.set_pipeline(&self.mesh_opaque);
                    pass.set_vertex_buffer(0, vertices.slice(..));
                    pass.draw(0..*count, 0..1);
                }
                GpuKind::Lines {
                    instances, count, ..
                } => {
                    pass.set_pipeline(&self.lines);
                    pass.set_vertex_buffer(0, instances.slice(..));
                    pass.draw(0..4, 0..*count);
                }
                GpuKind::Mesh { .. } => {}
            }
        }
        for item in visible() {
            if let GpuKind::Mesh {
                vertices,
                count,
                opacity,
                ..
            } = &item.kind
                && *opacity < 1.0
            {
                pass.set_bind_group(1, &item.bind_group, &[]);
                pass.set_pipeline(&self.mesh_blend);
                pass.set_vertex_buffer(0, vertices.slice(..));
                pass.draw(0..*count, 0..1);
            }
        }
    }

    /// Records the composite of the last prepared frame into `pass` (whose viewport the
    /// caller sets: egui sets it to the widget's rectangle). Does nothing before the
    /// first [`Self::prepare`].
    pub fn paint(&self, pass: &mut wgpu::RenderPass<'_>) {
        let Some(targets) = &self.scene else { return };
        pass.set_pipeline(&self.composite);
        pass.set_bind_group(0, &targets.composite, &[]);
        pass.draw(0..3, 0..1);
    }
}

fn box_corners(b: &Bounds) -> [Vec3; 8] {
    std::array::from_fn(|i| {
        Vec3::new(
            if i & 1 == 0 { b.min[0] } else { b.max[0] },
            if i & 2 == 0 { b.min[1] } else { b.max[1] },
            if i & 4 == 0 { b.min[2] } else { b.max[2] },
        )
    })
}

/// A vertex buffer holding `bytes`; wgpu rejects zero-sized vertex buffers in draws, so an
/// empty item gets 4 zero bytes and a count of 0.
fn vertex_buffer(device: &wgpu::Device, label: &str, bytes: &[u8]) -> wgpu::Buffer {
    let zero = [0u8; 4];
    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: if bytes.is_empty() { &zero } else { bytes },
        usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
    })
}

fn storage_buffer(device: &wgpu::Device, label: &str, bytes: &[u8]) -> wgpu::Buffer {
    let zero = [0u8; 16];
    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: if bytes.is_empty() { &zero } else { bytes },
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
    })
}

fn upload_points(device: &wgpu::Device, layout: &wgpu::BindGroupLayout, p: &Points) -> GpuKind {
    let n = p.positions.len().min(p.colors.len());
    if n != p.positions.len() || n != p.colors.len() {
        tracing::warn!(
            "{} positions but {} colours: drawing {n} points",
            p.positions.len(),
            p.colors.len()
        );
    }
    let chunks = p.positions[..n]
        .chunks(POINTS_PER_CHUNK)
        .zip(p.colors[..n].chunks(POINTS_PER_CHUNK))
        .map(|(pos, col)| {
            let xyz = storage_buffer(device, "tosc point positions", bytemuck::cast_slice(pos));
            let rgba = storage_buffer(device, "tosc point colours", bytemuck::cast_slice(col));
            let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("tosc point data"),
                layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: xyz.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: rgba.as_entire_binding(),
                    },
                ],
            });
            (rgba, group, pos.len() as u32)
        })
        .collect();
    GpuKind::Points {
        chunks,
        size: p.size,
        shading: p.shading,
    }
}

fn upload_mesh(device: &wgpu::Device, m: &Mesh) -> GpuKind {
    let computed;
    let normals: &[[f32; 3]] = match &m.normals {
        Some(n) if n.len() == m.vertices.len() => n,
        _ => {
            computed = crate::cloud::TriMesh {
                vertices: m.vertices.clone(),
                faces: m.faces.clone(),
                ..crate::cloud::TriMesh::default()
            }
            .vertex_normals();
            &computed
        }
    };
    let grey = {
        let c = super::color::MESH_DEFAULT;
        [c[0], c[1], c[2], 255]
    };
    // Unshared vertices: per-face colours (part labels) need their own corners, and a
    // software rasteriser gains nothing from an index buffer here.
    let mut vertices = Vec::with_capacity(3 * m.faces.len());
    for (fi, f) in m.faces.iter().enumerate() {
        if f.iter().any(|&i| i as usize >= m.vertices.len()) {
            continue;
        }
        for &i in f {
            let i = i as usize;
            let color = match &m.colors {
                MeshColors::Uniform(c) => *c,
                MeshColors::PerVertex(c) => c.get(i).copied().unwrap_or(grey),
                MeshColors::PerFace(c) => c.get(fi).copied().unwrap_or(grey),
            };
            vertices.push(MeshVertex {
                position: m.vertices[i],
                normal: normals[i],
                color,
            });
        }
    }
    GpuKind::Mesh {
        vertices: vertex_buffer(device, "tosc mesh", bytemuck::cast_slice(&vertices)),
        count: vertices.len() as u32,
        shading: m.shading,
        opacity: m.opacity,
    }
}

fn upload_lines(device: &wgpu::Device, l: &Lines) -> GpuKind {
    let instances: Vec<LineInstance> = l
        .segments
        .iter()
        .zip(l.colors.iter().chain(std::iter::repeat(&[0, 0, 0, 255])))
        .map(|(s, &color)| LineInstance {
            a: s[0],
            b: s[1],
            color,
        })
        .collect();
    GpuKind::Lines {
        instances: vertex_buffer(device, "tosc lines", bytemuck::cast_slice(&instances)),
        count: instances.len() as u32,
        width_px: l.width_px,
    }
}

//! A headless GPU device for offscreen rendering (the CLI, tests, benches).
//!
//! The app does not use this: it gets its device from `egui_wgpu` and hands it to
//! [`super::Renderer::new`] directly.

use super::RenderError;

/// A device and queue with the adapter they came from.
pub struct Gpu {
    /// Kept alive for the adapter's sake (GL adapters hold their EGL display through it).
    _instance: wgpu::Instance,
    /// The chosen adapter.
    pub adapter: wgpu::Adapter,
    /// The logical device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gpu")
            .field("adapter", &self.describe())
            .finish_non_exhaustive()
    }
}

/// Preference among adapters of one backend: real GPUs first, software last; then by
/// name so the choice is the same on every run.
fn rank(info: &wgpu::AdapterInfo) -> u8 {
    match info.device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

/// The adapter for a process that draws frames without end (the app's window, a batch's
/// thumbnails), among `adapters`, compatible with `surface` when one is given. Real GPUs
/// first; among software adapters llvmpipe through GL before Vulkan's lavapipe, which
/// keeps about 280 KB after every frame of point splats and never frees it (Mesa 22.3,
/// Debian 12's: an orbit in the app or a thousand-case batch grows by hundreds of
/// megabytes; meshes alone do not leak). Adapters whose vertex stage cannot read storage
/// buffers (the point splats pull their points from two) are left out. `None` when no
/// adapter qualifies.
#[must_use]
pub fn for_long_running(
    adapters: &[wgpu::Adapter],
    surface: Option<&wgpu::Surface<'_>>,
) -> Option<wgpu::Adapter> {
    adapters
        .iter()
        .filter(|a| surface.is_none_or(|s| a.is_surface_supported(s)))
        .filter(|a| {
            a.get_downlevel_capabilities()
                .flags
                .contains(wgpu::DownlevelFlags::VERTEX_STORAGE)
                && a.limits().max_storage_buffers_per_shader_stage >= 2
        })
        .min_by_key(|a| {
            let info = a.get_info();
            let backend = match (info.device_type, info.backend) {
                // Software: GL first. Hardware: GL last.
                (wgpu::DeviceType::Cpu, wgpu::Backend::Gl) => 0,
                (wgpu::DeviceType::Cpu, _) | (_, wgpu::Backend::Gl) => 1,
                _ => 0,
            };
            (rank(&info), backend, info.name)
        })
        .cloned()
}

/// What a device is opened for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Purpose {
    /// A few frames (a screenshot, a test).
    OneOff,
    /// Frames without end in one process (a batch's thumbnails).
    LongRunning,
}

impl Gpu {
    /// Opens a device with no window and no display.
    ///
    /// Order: the backends `WGPU_BACKEND` names (`vulkan`, `gl`, ...) when it is set,
    /// else Vulkan, then GL. Within a backend real GPUs beat software ones (lavapipe on
    /// Vulkan, llvmpipe on GL), which are accepted. As a last resort wgpu's own choice is
    /// asked for, first without and then with `force_fallback_adapter`.
    ///
    /// # Errors
    /// [`RenderError::NoAdapter`] (saying which packages provide a software adapter) when
    /// no adapter exists; [`RenderError::Device`] when the adapter refuses a device.
    pub fn headless() -> Result<Self, RenderError> {
        Self::open(Purpose::OneOff)
    }

    /// Opens a device for a process that renders many frames, as a batch does for its
    /// thumbnails: the adapter [`for_long_running`] picks, so llvmpipe through GL rather
    /// than lavapipe where both exist (llvmpipe keeps nothing per frame and draws small
    /// frames at least as fast; `docs/batch.md`, Memory). `WGPU_BACKEND` still decides
    /// when it is set, and without a qualifying adapter this is [`Self::headless`].
    ///
    /// # Errors
    /// As [`Self::headless`].
    pub fn headless_long_running() -> Result<Self, RenderError> {
        Self::open(Purpose::LongRunning)
    }

    fn open(purpose: Purpose) -> Result<Self, RenderError> {
        let from_env = wgpu::Backends::from_env();
        let order: Vec<wgpu::Backends> = match from_env {
            Some(b) => vec![b],
            None => vec![wgpu::Backends::VULKAN, wgpu::Backends::GL],
        };
        let all = order
            .iter()
            .fold(wgpu::Backends::empty(), |acc, &b| acc | b);
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = all;
        // No validation layers by default (they are slow and absent on CI); WGPU_VALIDATION=1 and
        // WGPU_DEBUG=1 turn them on.
        desc.flags = wgpu::InstanceFlags::empty().with_env();
        let instance = wgpu::Instance::new(desc);

        let best = |backends: wgpu::Backends| {
            let mut adapters = pollster::block_on(instance.enumerate_adapters(backends));
            adapters.sort_by_cached_key(|a| {
                let info = a.get_info();
                (rank(&info), info.name)
            });
            adapters.into_iter().next()
        };
        let long_running = (purpose == Purpose::LongRunning && from_env.is_none())
            .then(|| {
                let adapters = pollster::block_on(instance.enumerate_adapters(all));
                for_long_running(&adapters, None)
            })
            .flatten();
        let mut chosen = long_running.or_else(|| order.iter().find_map(|&b| best(b)));
        if chosen.is_none() {
            for force_fallback_adapter in [false, true] {
                let options = wgpu::RequestAdapterOptions {
                    power_preference: wgpu::PowerPreference::HighPerformance,
                    force_fallback_adapter,
                    compatible_surface: None,
                    apply_limit_buckets: false,
                };
                if let Ok(a) = pollster::block_on(instance.request_adapter(&options)) {
                    chosen = Some(a);
                    break;
                }
            }
        }
        let Some(adapter) = chosen else {
            return Err(RenderError::NoAdapter {
                tried: format!("{all:?}"),
            });
        };
        let info = adapter.get_info();
        tracing::debug!(
            "render adapter: {} ({:?}, {:?}, {})",
            info.name,
            info.backend,
            info.device_type,
            info.driver_info
        );
        // Everything the adapter offers: headless renders of millions of points want the
        // large buffers software adapters allow.
        let descriptor = wgpu::DeviceDescriptor {
            label: Some("tosc headless"),
            required_features: wgpu::Features::empty(),
            required_limits: adapter.limits(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        };
        let (device, queue) =
            pollster::block_on(adapter.request_device(&descriptor)).map_err(|source| {
                RenderError::Device {
                    adapter: info.name.clone(),
                    source,
                }
            })?;
        Ok(Self {
            _instance: instance,
            adapter,
            device,
            queue,
        })
    }

    /// "name (backend, device type)", for logs and reports.
    #[must_use]
    pub fn describe(&self) -> String {
        let info = self.adapter.get_info();
        format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type)
    }

    /// Whether the adapter is a software rasteriser (lavapipe, llvmpipe, WARP...).
    #[must_use]
    pub fn is_software(&self) -> bool {
        self.adapter.get_info().device_type == wgpu::DeviceType::Cpu
    }
}

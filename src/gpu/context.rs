//! The one place a wgpu device is made: headless instance → adapter → capability check →
//! device with only the limits starplate uses.

use std::fmt;
use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};
use crate::gpu::shaders::ShaderCaps;

/// Which GPU API to ask wgpu for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GpuBackend {
    /// Vulkan first, then OpenGL ES.
    Auto,
    /// Vulkan only (lavapipe in CI).
    Vulkan,
    /// OpenGL (ES) only.
    Gl,
}

impl fmt::Display for GpuBackend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Auto => "auto",
            Self::Vulkan => "vulkan",
            Self::Gl => "gl",
        })
    }
}

/// A device and queue with the adapter's description, kept for logs, headers and reports.
pub struct GpuContext {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// Name, driver and backend of the adapter.
    pub info: wgpu::AdapterInfo,
    /// The limits the device was created with.
    pub limits: wgpu::Limits,
    /// What the shaders may use on this device.
    pub caps: ShaderCaps,
    /// Storage buffers may be mapped for reading (`wgpu::Features::MAPPABLE_PRIMARY_BUFFERS`),
    /// asked for only where the adapter is the CPU (lavapipe), whose buffers are host memory
    /// anyway: the renderer then reads a band's frame from the detector's own buffer instead
    /// of copying it into a staging buffer first (on a discrete GPU that would be slow).
    pub map_storage: bool,
    /// `Rgba32Float` textures may be storage-written and render-pass cleared, so that the
    /// star pass can write the detector's signal texture itself (`gpu::renderer`); not on
    /// downlevel adapters (wgpu's GL backend).
    pub signal_storage: bool,
    /// Set once the device is lost (driver reset, `destroy`), with wgpu's reason, and for
    /// errors outside any error scope: read by [`GpuContext::fault`].
    fault: Arc<Mutex<Option<String>>>,
}

/// Mesa's implicit Vulkan layer `VK_LAYER_MESA_device_select` asks the display server (Wayland,
/// then X11) which GPU drives the screen, to list that one first. Headless, with no
/// `XDG_RUNTIME_DIR`, libwayland prints "error: XDG_RUNTIME_DIR is invalid or not set in the
/// environment." on every adapter probe, an error where there is none. With no display session
/// there is nothing for the layer to ask, so we switch it off through its own documented
/// switch (`NODEVICE_SELECT=1`, its manifest's `disable_environment`), unless the user chose a
/// device through it (`MESA_VK_DEVICE_SELECT`) or set the switch either way. Adapter order is
/// then the driver's, and our choice (high-performance first) is unchanged.
fn quiet_device_select() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let var = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty());
        let runtime_dir_ok =
            var("XDG_RUNTIME_DIR").is_some_and(|d| std::path::Path::new(&d).is_dir());
        let display = var("WAYLAND_DISPLAY").is_some() || var("DISPLAY").is_some();
        if !runtime_dir_ok
            && !display
            && var("NODEVICE_SELECT").is_none()
            && var("MESA_VK_DEVICE_SELECT").is_none()
        {
            // Set once, before any Vulkan instance exists in this process.
            std::env::set_var("NODEVICE_SELECT", "1");
        }
    });
}

impl GpuContext {
    /// Opens the best adapter of `backend` and a device on it.
    pub fn new(backend: GpuBackend) -> Result<Self> {
        // STARPLATE_NO_INT64=1 forces the 32-bit-word shaders (for comparisons and old drivers).
        let int64 = !std::env::var("STARPLATE_NO_INT64").is_ok_and(|v| v == "1");
        Self::with_int64(backend, int64)
    }

    /// As [`GpuContext::new`]; `allow_int64` false keeps u64 out of the shaders even where the
    /// adapter has it (tests compare the two variants bit for bit).
    pub fn with_int64(backend: GpuBackend, allow_int64: bool) -> Result<Self> {
        Self::with_options(backend, allow_int64, true)
    }

    /// As [`GpuContext::with_int64`]; `allow_map_storage` false keeps the staging-buffer
    /// readback even on a CPU adapter (tests compare the two readbacks bit for bit).
    pub fn with_options(
        backend: GpuBackend,
        allow_int64: bool,
        allow_map_storage: bool,
    ) -> Result<Self> {
        pollster::block_on(Self::new_async(backend, allow_int64, allow_map_storage))
    }

    async fn new_async(
        backend: GpuBackend,
        allow_int64: bool,
        allow_map_storage: bool,
    ) -> Result<Self> {
        quiet_device_select();
        let backends = match backend {
            GpuBackend::Auto => wgpu::Backends::VULKAN | wgpu::Backends::GL,
            GpuBackend::Vulkan => wgpu::Backends::VULKAN,
            GpuBackend::Gl => wgpu::Backends::GL,
        };
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = backends;
        let instance = wgpu::Instance::new(desc);
        let no_adapter = |message: String| Error::NoAdapter {
            backend: backend.to_string(),
            message,
        };
        let adapter = instance
            .request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                force_fallback_adapter: false,
                compatible_surface: None,
                apply_limit_buckets: false,
            })
            .await
            .map_err(|e| no_adapter(e.to_string()))?;
        let info = adapter.get_info();
        let have = adapter.limits();
        if !adapter
            .get_downlevel_capabilities()
            .flags
            .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS)
        {
            return Err(no_adapter(format!(
                "adapter `{}` has no compute shaders",
                info.name
            )));
        }
        // Only what the passes use: 3–4 storage buffers, 256-wide workgroups, ~1 KiB of
        // workgroup memory, and as much buffer size as the adapter allows (frames are split
        // into bands that fit).
        let limits = wgpu::Limits {
            max_storage_buffer_binding_size: have.max_storage_buffer_binding_size,
            max_buffer_size: have.max_buffer_size,
            max_compute_workgroups_per_dimension: have.max_compute_workgroups_per_dimension,
            // The detector reads a band's signal and pattern as textures of pixel pairs.
            max_texture_dimension_2d: have.max_texture_dimension_2d,
            ..wgpu::Limits::downlevel_defaults()
        };
        // u64 makes Philox's 32x32 -> 64-bit products one instruction (BENCHMARKS.md); the
        // shaders fall back to 16-bit halves without it.
        let mut features =
            if allow_int64 && adapter.features().contains(wgpu::Features::SHADER_INT64) {
                wgpu::Features::SHADER_INT64
            } else {
                wgpu::Features::empty()
            };
        if allow_map_storage
            && info.device_type == wgpu::DeviceType::Cpu
            && adapter
                .features()
                .contains(wgpu::Features::MAPPABLE_PRIMARY_BUFFERS)
        {
            features |= wgpu::Features::MAPPABLE_PRIMARY_BUFFERS;
        }
        let signal_storage = adapter
            .get_texture_format_features(wgpu::TextureFormat::Rgba32Float)
            .allowed_usages
            .contains(
                wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::RENDER_ATTACHMENT,
            );
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("starplate.device"),
                required_features: features,
                required_limits: limits.clone(),
                memory_hints: wgpu::MemoryHints::Performance,
                ..Default::default()
            })
            .await
            .map_err(|e| no_adapter(format!("device request failed: {e}")))?;
        // A lost device or an error outside an error scope is recorded, never a panic in
        // wgpu's default handler: the frame that meets it returns `Error::Gpu`.
        let fault = Arc::new(Mutex::new(None));
        let record = |fault: &Arc<Mutex<Option<String>>>, message: String| {
            let mut f = fault
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            f.get_or_insert(message);
        };
        {
            let fault = fault.clone();
            device.set_device_lost_callback(move |reason, message| {
                let m = if message.is_empty() {
                    format!("device lost ({reason:?})")
                } else {
                    format!("device lost ({reason:?}): {message}")
                };
                record(&fault, m);
            });
        }
        {
            let fault = fault.clone();
            device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
                record(&fault, format!("uncaptured GPU error: {e}"));
            }));
        }
        Ok(Self {
            fault,
            device,
            queue,
            info,
            limits,
            caps: ShaderCaps {
                int64: features.contains(wgpu::Features::SHADER_INT64),
            },
            map_storage: features.contains(wgpu::Features::MAPPABLE_PRIMARY_BUFFERS),
            signal_storage,
        })
    }

    /// The backend this device runs on, as a [`GpuBackend`] choice that reopens it.
    pub fn backend(&self) -> GpuBackend {
        match self.info.backend {
            wgpu::Backend::Gl => GpuBackend::Gl,
            wgpu::Backend::Vulkan => GpuBackend::Vulkan,
            _ => GpuBackend::Auto,
        }
    }

    /// "name (driver driver_info, backend[, int64])", for logs and headers.
    pub fn describe(&self) -> String {
        format!(
            "{} ({} {}, {:?}{})",
            self.info.name,
            self.info.driver,
            self.info.driver_info,
            self.info.backend,
            if self.caps.int64 { ", int64" } else { "" }
        )
    }

    /// The first device loss or uncaptured error on this device, if any. A device that has
    /// one is not used again: a batch reopens a fresh one.
    pub fn fault(&self) -> Option<String> {
        self.fault
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }

    /// Loses the device on purpose (wgpu's `Device::destroy`, the same path a driver reset
    /// takes): the fault-injection tests use it.
    pub fn lose_device(&self) {
        self.device.destroy();
    }

    /// Blocks until all submitted work is done.
    pub fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| Error::Gpu {
                frame: 0,
                message: e.to_string(),
            })
    }
}

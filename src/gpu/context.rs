//! The one place a wgpu device is made: headless instance → adapter → capability check →
//! device with only the limits starplate uses.

use std::fmt;

use crate::error::{Error, Result};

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
}

impl GpuContext {
    /// Opens the best adapter of `backend` and a device on it.
    pub fn new(backend: GpuBackend) -> Result<Self> {
        pollster::block_on(Self::new_async(backend))
    }

    async fn new_async(backend: GpuBackend) -> Result<Self> {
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
            ..wgpu::Limits::downlevel_defaults()
        };
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("starplate.device"),
                required_features: wgpu::Features::empty(),
                required_limits: limits.clone(),
                memory_hints: wgpu::MemoryHints::Performance,
                ..Default::default()
            })
            .await
            .map_err(|e| no_adapter(format!("device request failed: {e}")))?;
        Ok(Self {
            device,
            queue,
            info,
            limits,
        })
    }

    /// "name (driver driver_info, backend)", for logs and headers.
    pub fn describe(&self) -> String {
        format!(
            "{} ({} {}, {:?})",
            self.info.name, self.info.driver, self.info.driver_info, self.info.backend
        )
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

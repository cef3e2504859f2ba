//! Shared construction of compute pipelines: bind-group layouts from a list of binding kinds,
//! the shader compiled inside a validation error scope, bind groups in binding order.

use crate::error::{Error, Result};
use crate::gpu::context::GpuContext;
use crate::gpu::shaders::ShaderSource;

/// What a binding is, in binding order.
#[derive(Clone, Copy, Debug)]
pub enum Binding {
    /// `var<uniform>`.
    Uniform,
    /// `var<storage, read>`.
    StorageRead,
    /// `var<storage, read_write>`.
    StorageReadWrite,
    /// `texture_2d<f32>` read by `textureLoad` (unfilterable: 32-bit float formats).
    TextureFloat,
    /// `texture_2d<u32>` read by `textureLoad`.
    TextureUint,
    /// `texture_storage_2d<rgba32float, write>` written by `textureStore`.
    StorageTextureRgba32Float,
}

/// A compiled compute stage and its bind-group layout.
pub struct Stage {
    /// The pipeline.
    pub pipeline: wgpu::ComputePipeline,
    /// Layout of bind group 0.
    pub layout: wgpu::BindGroupLayout,
    /// The stage's label.
    pub label: &'static str,
    /// Binding numbers of group 0, in the order `bind` takes its buffers.
    bindings: Vec<u32>,
}

impl Stage {
    /// Compiles `src` (entry point `main`) with bind group 0 laid out as `bindings`.
    pub fn new(ctx: &GpuContext, src: &ShaderSource, bindings: &[Binding]) -> Result<Self> {
        Self::with_entry(ctx, src, bindings, "main")
    }

    /// Compiles entry point `entry` of `src` with bind group 0 laid out as `bindings`.
    pub fn with_entry(
        ctx: &GpuContext,
        src: &ShaderSource,
        bindings: &[Binding],
        entry: &str,
    ) -> Result<Self> {
        let numbered: Vec<(u32, Binding)> = (0..).zip(bindings.iter().copied()).collect();
        Self::with_bindings(ctx, src, &numbered, entry)
    }

    /// Compiles entry point `entry` of `src` with bind group 0 holding just `bindings`
    /// (number, kind): entry points of one module that use different subsets of its
    /// variables (downlevel adapters allow 4 storage buffers a stage).
    pub fn with_bindings(
        ctx: &GpuContext,
        src: &ShaderSource,
        bindings: &[(u32, Binding)],
        entry: &str,
    ) -> Result<Self> {
        let device = &ctx.device;
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let entries: Vec<wgpu::BindGroupLayoutEntry> = bindings
            .iter()
            .map(|&(i, b)| {
                let buffer = |ty| wgpu::BindingType::Buffer {
                    ty,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                };
                let texture = |sample_type| wgpu::BindingType::Texture {
                    sample_type,
                    view_dimension: wgpu::TextureViewDimension::D2,
                    multisampled: false,
                };
                wgpu::BindGroupLayoutEntry {
                    binding: i,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: match b {
                        Binding::Uniform => buffer(wgpu::BufferBindingType::Uniform),
                        Binding::StorageRead => {
                            buffer(wgpu::BufferBindingType::Storage { read_only: true })
                        }
                        Binding::StorageReadWrite => {
                            buffer(wgpu::BufferBindingType::Storage { read_only: false })
                        }
                        Binding::TextureFloat => {
                            texture(wgpu::TextureSampleType::Float { filterable: false })
                        }
                        Binding::TextureUint => texture(wgpu::TextureSampleType::Uint),
                        Binding::StorageTextureRgba32Float => wgpu::BindingType::StorageTexture {
                            access: wgpu::StorageTextureAccess::WriteOnly,
                            format: wgpu::TextureFormat::Rgba32Float,
                            view_dimension: wgpu::TextureViewDimension::D2,
                        },
                    },
                    count: None,
                }
            })
            .collect();
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(src.label),
            entries: &entries,
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(src.label),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(src.label),
            source: wgpu::ShaderSource::Wgsl(src.source.as_str().into()),
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(src.label),
            layout: Some(&pipeline_layout),
            module: &module,
            entry_point: Some(entry),
            compilation_options: Default::default(),
            cache: None,
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Shader {
                name: src.label.to_owned(),
                message: e.to_string(),
            });
        }
        Ok(Self {
            pipeline,
            layout,
            label: src.label,
            bindings: bindings.iter().map(|b| b.0).collect(),
        })
    }

    /// A bind group of `buffers`, whole, in the order of the stage's bindings.
    pub fn bind(&self, ctx: &GpuContext, buffers: &[&wgpu::Buffer]) -> wgpu::BindGroup {
        let resources: Vec<wgpu::BindingResource> =
            buffers.iter().map(|b| b.as_entire_binding()).collect();
        self.bind_resources(ctx, resources)
    }

    /// A bind group of `resources` (buffers, texture views), in the order of the stage's
    /// bindings.
    pub fn bind_resources(
        &self,
        ctx: &GpuContext,
        resources: Vec<wgpu::BindingResource>,
    ) -> wgpu::BindGroup {
        assert_eq!(
            resources.len(),
            self.bindings.len(),
            "{}: resources",
            self.label
        );
        let entries: Vec<wgpu::BindGroupEntry> = resources
            .into_iter()
            .zip(&self.bindings)
            .map(|(resource, &binding)| wgpu::BindGroupEntry { binding, resource })
            .collect();
        ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(self.label),
            layout: &self.layout,
            entries: &entries,
        })
    }

    /// Records one dispatch of `groups` workgroups with `bind_group`.
    pub fn dispatch(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        bind_group: &wgpu::BindGroup,
        groups: [u32; 3],
    ) {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(self.label),
            timestamp_writes: None,
        });
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, bind_group, &[]);
        pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
    }
}

/// A GPU buffer that grows on demand and is otherwise reused across frames.
pub struct GrowBuffer {
    label: &'static str,
    usage: wgpu::BufferUsages,
    buffer: Option<wgpu::Buffer>,
}

impl GrowBuffer {
    /// An empty buffer slot.
    pub fn new(label: &'static str, usage: wgpu::BufferUsages) -> Self {
        Self {
            label,
            usage,
            buffer: None,
        }
    }

    /// [`Self::get`], and whether the buffer was (re)allocated by this call (its contents
    /// are then undefined).
    pub fn get_grown(&mut self, ctx: &GpuContext, size: u64) -> (wgpu::Buffer, bool) {
        let before = self.buffer.as_ref().map(wgpu::Buffer::size);
        let had = self.buffer.is_some();
        let b = self.get(ctx, size).clone();
        // `get` only ever replaces a buffer by a larger one.
        (b.clone(), !had || before != Some(b.size()))
    }

    /// A buffer of at least `size` bytes (at least 256, so that a binding always holds one struct; rounded up to 16).
    pub fn get(&mut self, ctx: &GpuContext, size: u64) -> &wgpu::Buffer {
        // Multiples of 16 bytes: shaders may read the last element as a vec2 or vec4.
        let size = size.max(256).next_multiple_of(16);
        if self.buffer.as_ref().is_none_or(|b| b.size() < size) {
            self.buffer = Some(ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(self.label),
                size,
                usage: self.usage,
                mapped_at_creation: false,
            }));
        }
        self.buffer.as_ref().expect("allocated above")
    }
}

/// A buffer holding `bytes` (padded to a multiple of 4), written through the queue. Not
/// `create_buffer_init`: its mapped-at-creation path panics inside wgpu once the device is
/// lost, where a queue write becomes an error the frame's error scope reports.
pub fn buffer_init(
    ctx: &GpuContext,
    label: &str,
    usage: wgpu::BufferUsages,
    bytes: &[u8],
) -> wgpu::Buffer {
    let size = (bytes.len() as u64)
        .max(4)
        .next_multiple_of(wgpu::COPY_BUFFER_ALIGNMENT);
    let b = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size,
        usage: usage | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    if bytes.len() as u64 == size {
        ctx.queue.write_buffer(&b, 0, bytes);
    } else {
        let mut v = bytes.to_vec();
        v.resize(size as usize, 0);
        ctx.queue.write_buffer(&b, 0, &v);
    }
    b
}

/// A uniform buffer holding `value`.
pub fn uniform<T: bytemuck::Pod>(ctx: &GpuContext, label: &str, value: &T) -> wgpu::Buffer {
    buffer_init(
        ctx,
        label,
        wgpu::BufferUsages::UNIFORM,
        bytemuck::bytes_of(value),
    )
}

/// Workgroup counts for `n` one-dimensional workgroups, folded into x·y so that neither exceeds
/// `max_per_dim` (the shader recovers the linear index from `num_workgroups`).
pub fn fold_groups(n: u32, max_per_dim: u32) -> [u32; 3] {
    if n == 0 {
        return [0, 1, 1];
    }
    let x = n.min(max_per_dim);
    [x, n.div_ceil(x), 1]
}

/// Copies a mapped-readable buffer's first `bytes` bytes to the host.
pub fn read_back(
    ctx: &GpuContext,
    buffer: &wgpu::Buffer,
    bytes: u64,
    out: &mut [u8],
) -> Result<()> {
    let slice = buffer.slice(..bytes);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    ctx.wait()?;
    let gpu_err = |message: String| Error::Gpu { frame: 0, message };
    rx.recv()
        .map_err(|e| gpu_err(e.to_string()))?
        .map_err(|e| gpu_err(format!("map failed: {e}")))?;
    // Unmapped whether or not the view could be had (the renderer may map its frame buffer
    // itself, which the next band and frame write again).
    let copied = slice
        .get_mapped_range()
        .map(|view| out.copy_from_slice(&view[..out.len()]));
    buffer.unmap();
    copied.map_err(|e| gpu_err(e.to_string()))
}

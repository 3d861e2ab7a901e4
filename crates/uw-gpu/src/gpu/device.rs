//! The wgpu device, device tensors, and the row-tiling machinery shared by every kernel.

use std::collections::HashMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use wgpu::util::DeviceExt;

use super::DeviceInfo;
use crate::error::{Error, Result, invalid};
use crate::shaders;
use crate::tensor::{Tensor, check_feature_shape};

/// Options of [`GpuContext::with_options`].
#[derive(Clone, Debug, Default)]
pub struct GpuOptions {
    /// Tile as if the device allowed at most this many bytes per storage binding (tests force a
    /// small value to exercise tiling quickly). `None`: the device's limit.
    pub max_binding_bytes: Option<u64>,
}

/// A batch-1 NCHW `f32` tensor in device memory.
#[derive(Clone, Debug)]
pub struct GpuTensor {
    pub(crate) buffer: wgpu::Buffer,
    pub(crate) shape: [usize; 4],
}

impl GpuTensor {
    /// Shape `[1, c, h, w]`.
    pub fn shape(&self) -> [usize; 4] {
        self.shape
    }
    /// Size in bytes.
    pub fn byte_len(&self) -> u64 {
        (self.shape.iter().product::<usize>() * 4) as u64
    }
}

/// A GPU device and queue with the compiled pipelines.
#[derive(Debug)]
pub struct GpuContext {
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    info: DeviceInfo,
    pipelines: Mutex<HashMap<String, wgpu::ComputePipeline>>,
    bands_run: AtomicUsize,
    pub(crate) uniform_align: u64,
}

/// Row geometry of one tile (mirrors `Tile` in `shaders/common/tile.wgsl`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct TileRows {
    pub in_w: u32,
    pub in_h: u32,
    pub in_y0: u32,
    pub in_rows: u32,
    pub out_w: u32,
    pub out_h: u32,
    pub out_y0: u32,
    pub out_rows: u32,
}

impl TileRows {
    pub(crate) fn words(&self) -> Vec<u32> {
        vec![
            self.in_w,
            self.in_h,
            self.in_y0,
            self.in_rows,
            self.out_w,
            self.out_h,
            self.out_y0,
            self.out_rows,
        ]
    }
}

/// A buffer bound to a kernel: the whole tensor buffer (one tile) or a temporary band copy.
pub(crate) type Band = wgpu::Buffer;

impl GpuContext {
    /// Opens the first Vulkan adapter (a hardware GPU if there is one, else lavapipe).
    /// Errors with [`Error::NoAdapter`] (saying what to install) if there is none.
    pub fn new() -> Result<Self> {
        Self::with_options(&GpuOptions::default())
    }

    /// Like [`new`](Self::new), with options.
    pub fn with_options(opts: &GpuOptions) -> Result<Self> {
        // Set XDG_RUNTIME_DIR in the environment to silence Mesa's warning (scripts/test.sh
        // does); a library cannot set it without unsafe code.
        let mut idesc = wgpu::InstanceDescriptor::new_without_display_handle();
        idesc.backends = wgpu::Backends::VULKAN;
        let instance = wgpu::Instance::new(idesc);
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            // We want the real limits (tiling depends on them), not privacy buckets.
            apply_limit_buckets: false,
        }))
        .map_err(|e| Error::NoAdapter { details: e.to_string() })?;
        let ai = adapter.get_info();
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("uw-gpu"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| Error::RequestDevice { adapter: ai.name.clone(), details: e.to_string() })?;
        let dev_limit = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
        let tile_binding_limit =
            opts.max_binding_bytes.map_or(dev_limit, |m| m.min(dev_limit)).max(1024);
        let info = DeviceInfo {
            name: ai.name.clone(),
            device_type: format!("{:?}", ai.device_type),
            driver: ai.driver.clone(),
            driver_info: ai.driver_info.clone(),
            backend: format!("{:?}", ai.backend),
            vendor: ai.vendor,
            device: ai.device,
            max_storage_buffer_binding_size: limits.max_storage_buffer_binding_size,
            max_buffer_size: limits.max_buffer_size,
            max_uniform_buffer_binding_size: limits.max_uniform_buffer_binding_size,
            max_storage_buffers_per_shader_stage: limits.max_storage_buffers_per_shader_stage,
            max_compute_workgroups_per_dimension: limits.max_compute_workgroups_per_dimension,
            max_compute_invocations_per_workgroup: limits.max_compute_invocations_per_workgroup,
            max_compute_workgroup_storage_size: limits.max_compute_workgroup_storage_size,
            tile_binding_limit,
        };
        Ok(Self {
            device,
            queue,
            info,
            pipelines: Mutex::new(HashMap::new()),
            bands_run: AtomicUsize::new(0),
            uniform_align: u64::from(limits.min_uniform_buffer_offset_alignment),
        })
    }

    /// Adapter description and limits.
    pub fn info(&self) -> &DeviceInfo {
        &self.info
    }

    /// How many row bands (tiles) kernels have been dispatched over so far; an untiled op
    /// counts one. Diagnostics for tests and benchmarks.
    pub fn bands_run(&self) -> usize {
        self.bands_run.load(Ordering::Relaxed)
    }

    /// Bytes one tile buffer may have.
    pub(crate) fn tile_limit(&self) -> u64 {
        self.info.tile_binding_limit
    }

    /// Blocks until all submitted work has finished (benchmarks stop the clock after this).
    pub fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::Wait { submission_index: None, timeout: None })
            .map(|_| ())
            .map_err(|e| Error::Readback(e.to_string()))
    }

    pub(crate) fn check_buffer(&self, what: &str, bytes: u64) -> Result<()> {
        if bytes > self.info.max_buffer_size {
            return Err(Error::TooLarge {
                what: what.to_string(),
                bytes,
                limit: self.info.max_buffer_size,
            });
        }
        Ok(())
    }

    /// Copies a host tensor (batch 1) to the device.
    pub fn upload(&self, t: &Tensor) -> Result<GpuTensor> {
        check_feature_shape(t.shape(), "tensor")?;
        self.check_buffer("tensor", t.byte_len())?;
        Ok(GpuTensor {
            buffer: self.storage_init("tensor", bytemuck::cast_slice(t.data())),
            shape: t.shape(),
        })
    }

    /// Copies a device tensor back to the host.
    pub fn download(&self, t: &GpuTensor) -> Result<Tensor> {
        let data = self.read_f32(&t.buffer, 0, t.byte_len())?;
        Tensor::new(t.shape, data)
    }

    pub(crate) fn storage_init(&self, label: &str, bytes: &[u8]) -> wgpu::Buffer {
        // Zero-length buffers cannot be bound; keep at least one word.
        let padded;
        let contents = if bytes.len() < 16 {
            let mut v = bytes.to_vec();
            v.resize(16, 0);
            padded = v;
            &padded[..]
        } else {
            bytes
        };
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
        })
    }

    pub(crate) fn storage(&self, label: &str, bytes: u64) -> wgpu::Buffer {
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: bytes.max(16).div_ceil(4) * 4,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    pub(crate) fn uniform(&self, words: &[u32]) -> wgpu::Buffer {
        let mut w = words.to_vec();
        w.resize(words.len().div_ceil(4).max(1) * 4, 0);
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("params"),
            contents: bytemuck::cast_slice(&w),
            usage: wgpu::BufferUsages::UNIFORM,
        })
    }

    /// Reads `bytes` at `offset` of `buf` as `f32`s (blocking).
    pub(crate) fn read_f32(&self, buf: &wgpu::Buffer, offset: u64, bytes: u64) -> Result<Vec<f32>> {
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: bytes.max(4),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self.device.create_command_encoder(&Default::default());
        if bytes > 0 {
            enc.copy_buffer_to_buffer(buf, offset, &staging, 0, bytes);
        }
        self.queue.submit([enc.finish()]);
        self.map_read(&staging, bytes)
    }

    pub(crate) fn map_read(&self, staging: &wgpu::Buffer, bytes: u64) -> Result<Vec<f32>> {
        let (tx, rx) = std::sync::mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        self.wait()?;
        rx.recv()
            .map_err(|e| Error::Readback(e.to_string()))?
            .map_err(|e| Error::Readback(e.to_string()))?;
        let out = {
            let view =
                staging.get_mapped_range(..).map_err(|e| Error::Readback(format!("{e:?}")))?;
            bytemuck::cast_slice::<u8, f32>(&view[..bytes as usize]).to_vec()
        };
        staging.unmap();
        Ok(out)
    }

    /// The pipeline of kernel `path` with pipeline-overridable constants `consts`, compiled once.
    pub(crate) fn pipeline(
        &self,
        path: &str,
        consts: &[(&str, f64)],
    ) -> Result<wgpu::ComputePipeline> {
        let key = format!("{path}{consts:?}");
        let mut cache =
            self.pipelines.lock().map_err(|_| Error::Readback("pipeline cache poisoned".into()))?;
        if let Some(p) = cache.get(&key) {
            return Ok(p.clone());
        }
        let src = shaders::kernel_source(path)
            .ok_or_else(|| invalid("kernel", format!("no shader {path}")))?;
        let module = self.device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(path),
            source: wgpu::ShaderSource::Wgsl(src.into()),
        });
        let pipe = self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(path),
            layout: None,
            module: &module,
            entry_point: Some("main"),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants: consts,
                zero_initialize_workgroup_memory: false,
            },
            cache: None,
        });
        cache.insert(key, pipe.clone());
        Ok(pipe)
    }

    /// Records one dispatch of `pipe` with `buffers` bound at bindings 0.. (params first).
    pub(crate) fn dispatch(
        &self,
        enc: &mut wgpu::CommandEncoder,
        pipe: &wgpu::ComputePipeline,
        buffers: &[&wgpu::Buffer],
        groups: [u32; 3],
    ) -> Result<()> {
        self.dispatch_res(
            enc,
            pipe,
            buffers.iter().map(|b| b.as_entire_binding()).collect(),
            groups,
        )
    }

    /// [`dispatch`](Self::dispatch) with arbitrary buffer bindings (ranges).
    pub(crate) fn dispatch_res(
        &self,
        enc: &mut wgpu::CommandEncoder,
        pipe: &wgpu::ComputePipeline,
        res: Vec<wgpu::BindingResource<'_>>,
        groups: [u32; 3],
    ) -> Result<()> {
        let maxg = self.info.max_compute_workgroups_per_dimension;
        if groups.iter().any(|&g| g > maxg) {
            return Err(invalid(
                "input",
                format!(
                    "dispatch {groups:?} exceeds {maxg} workgroups per dimension; the tensor is too large"
                ),
            ));
        }
        if groups.contains(&0) {
            return Ok(());
        }
        let layout = pipe.get_bind_group_layout(0);
        let entries: Vec<wgpu::BindGroupEntry> = res
            .into_iter()
            .enumerate()
            .map(|(i, resource)| wgpu::BindGroupEntry { binding: i as u32, resource })
            .collect();
        let bg = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &layout,
            entries: &entries,
        });
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: None,
            timestamp_writes: None,
        });
        pass.set_pipeline(pipe);
        pass.set_bind_group(0, &bg, &[]);
        pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
        Ok(())
    }

    /// Rows `[y0, y1)` of every channel of `t` as a band buffer `[c][y1-y0][w]`; the tensor's own
    /// buffer when the band is the whole tensor.
    pub(crate) fn band(
        &self,
        enc: &mut wgpu::CommandEncoder,
        t: &GpuTensor,
        y0: usize,
        y1: usize,
    ) -> Band {
        let [_, c, h, w] = t.shape;
        if y0 == 0 && y1 == h {
            return t.buffer.clone();
        }
        let rows = y1 - y0;
        let buf = self.storage("band", (c * rows * w * 4) as u64);
        for ch in 0..c {
            enc.copy_buffer_to_buffer(
                &t.buffer,
                ((ch * h + y0) * w * 4) as u64,
                &buf,
                (ch * rows * w * 4) as u64,
                (rows * w * 4) as u64,
            );
        }
        buf
    }

    /// Copies a band `[c][rows][w]` into rows `[y0, y0+rows)` of `out` (no-op for the whole tensor).
    pub(crate) fn unband(
        &self,
        enc: &mut wgpu::CommandEncoder,
        band: &Band,
        out: &GpuTensor,
        y0: usize,
        rows: usize,
    ) {
        let [_, c, h, w] = out.shape;
        if y0 == 0 && rows == h {
            return;
        }
        for ch in 0..c {
            enc.copy_buffer_to_buffer(
                band,
                (ch * rows * w * 4) as u64,
                &out.buffer,
                ((ch * h + y0) * w * 4) as u64,
                (rows * w * 4) as u64,
            );
        }
    }

    /// Splits `out_h` output rows into bands: the largest band height `r` such that for every
    /// band `bytes(y0, y1)` (all buffers the kernel binds for it) stays within the tile limit.
    /// `bytes` returns the largest single binding of the band.
    pub(crate) fn plan_bands(
        &self,
        what: &str,
        out_h: usize,
        bytes: impl Fn(usize, usize) -> u64,
    ) -> Result<Vec<(usize, usize)>> {
        let limit = self.tile_limit();
        let bands = |r: usize| -> Vec<(usize, usize)> {
            (0..out_h).step_by(r).map(|y| (y, (y + r).min(out_h))).collect()
        };
        let fits = |r: usize| bands(r).iter().all(|&(a, b)| bytes(a, b) <= limit);
        let mut r = out_h;
        if !fits(r) {
            // Per-row cost is roughly linear: start from the proportional guess, then shrink.
            r = ((out_h as u64 * limit / bytes(0, out_h).max(1)) as usize).clamp(1, out_h);
            while r > 1 && !fits(r) {
                r = (r * 7 / 8).min(r - 1);
            }
            if !fits(r) {
                return Err(Error::TooLarge {
                    what: format!("{what} (one row)"),
                    bytes: bytes(0, 1),
                    limit,
                });
            }
        }
        let b = bands(r);
        self.bands_run.fetch_add(b.len(), Ordering::Relaxed);
        Ok(b)
    }

    #[allow(clippy::too_many_arguments)]
    /// Runs a row-local kernel: input `x`, output of `out_shape`; output rows `[a, b)` need input
    /// rows `in_rows(a, b)`. Each band runs every pass of `passes` (bindings: params = tile +
    /// the pass's words, input band, the pass's extra bindings, output band) with dispatch size
    /// `[groups_xy(rows), pass.z]`.
    pub(crate) fn run_rows(
        &self,
        path: &str,
        consts: &[(&str, f64)],
        x: &GpuTensor,
        out_shape: [usize; 4],
        in_rows: impl Fn(usize, usize) -> (usize, usize),
        passes: &[Pass<'_>],
        groups_xy: impl Fn(usize) -> [u32; 2],
    ) -> Result<GpuTensor> {
        let [_, cin, h, w] = x.shape;
        let [_, cout, oh, ow] = out_shape;
        let out_bytes = (cout * oh * ow * 4) as u64;
        self.check_buffer(path, out_bytes)?;
        // Only storage bindings are limited by the storage-binding size (uniform weights have
        // their own, fixed 64 KiB window).
        let extra_max = passes
            .iter()
            .flat_map(|p| p.extra.iter())
            .filter(|e| !e.buffer.usage().contains(wgpu::BufferUsages::UNIFORM))
            .map(|e| e.size.map_or(e.buffer.size(), |s| s.get()))
            .max()
            .unwrap_or(0);
        let bands = self.plan_bands(path, oh, |a, b| {
            let (i0, i1) = in_rows(a, b);
            ((cin * (i1 - i0) * w * 4) as u64).max((cout * (b - a) * ow * 4) as u64).max(extra_max)
        })?;
        let pipe = self.pipeline(path, consts)?;
        let out = GpuTensor { buffer: self.storage("output", out_bytes), shape: out_shape };
        let whole = bands.len() == 1;
        for &(a, b) in &bands {
            let (i0, i1) = in_rows(a, b);
            let tile = TileRows {
                in_w: w as u32,
                in_h: h as u32,
                in_y0: i0 as u32,
                in_rows: (i1 - i0) as u32,
                out_w: ow as u32,
                out_h: oh as u32,
                out_y0: a as u32,
                out_rows: (b - a) as u32,
            };
            let mut enc = self.device.create_command_encoder(&Default::default());
            let inb = self.band(&mut enc, x, i0, i1);
            let outb = if whole {
                out.buffer.clone()
            } else {
                self.storage("out band", (cout * (b - a) * ow * 4) as u64)
            };
            let [gx, gy] = groups_xy(b - a);
            for pass in passes {
                let mut words = tile.words();
                words.extend_from_slice(&pass.params);
                let ubuf = self.uniform(&words);
                let mut res = vec![ubuf.as_entire_binding(), inb.as_entire_binding()];
                res.extend(pass.extra.iter().map(|e| wgpu::BindingResource::Buffer(e.clone())));
                res.push(outb.as_entire_binding());
                self.dispatch_res(&mut enc, &pipe, res, [gx, gy, pass.z])?;
            }
            if !whole {
                self.unband(&mut enc, &outb, &out, a, b - a);
            }
            self.queue.submit([enc.finish()]);
            if !whole {
                // Bounds the temporaries alive at once to one band.
                self.wait()?;
            }
        }
        Ok(out)
    }
}

/// One dispatch per band of [`GpuContext::run_rows`]: parameter words after the tile, extra
/// bindings after the input, and the dispatch's z size.
#[derive(Debug)]
pub(crate) struct Pass<'a> {
    pub params: Vec<u32>,
    pub extra: Vec<wgpu::BufferBinding<'a>>,
    pub z: u32,
}

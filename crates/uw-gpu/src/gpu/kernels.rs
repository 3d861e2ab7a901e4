//! GPU implementations of the operations (WGSL kernels in `shaders/`), tiled by rows when a
//! tensor exceeds the storage-binding limit. Each has the CPU reference of the same name in
//! [`crate::cpu`]; `tests/parity.rs` holds them to it.

use wgpu::util::DeviceExt;

use crate::cost::{
    CostVolume, CostVolumeSpec, Direction, DisparityRange, HeadOutput, MatchOutput, Similarity, Wta,
};
use crate::error::{Result, invalid};
use crate::gpu::device::{GpuContext, GpuTensor, Pass, TileRows};
use crate::ops::{
    AvgPool, Conv2d, MaxPool, Upsample, center_offset, crop_output_shape, upsample_output_shape,
};
use crate::shaders::{CONV_VARIANTS, ConvWeights, conv_shader_path};
use crate::tensor::Tensor;

/// Default conv register blocking: pixels per invocation and vec4 output-channel groups.
pub const CONV_PX: u32 = 8;
/// See [`CONV_PX`].
pub const CONV_COV: u32 = 4;

const CONV_WG: [u32; 2] = [8, 8];
/// Size of the uniform weight array of conv2d_uw*.wgsl (4096 vec4).
const UW_BYTES: u64 = 65536;
/// Largest square kernel of the GPU conv.
pub const GPU_MAX_KERNEL: usize = 7;
/// Largest dilation of the GPU conv.
pub const GPU_MAX_DILATION: usize = 8;
/// Largest `dilation * (k - 1)` of the GPU conv (rows of halo a tile carries).
pub const GPU_MAX_HALO: usize = 12;
/// Largest stride of the GPU conv (the importer's limit, [`crate::onnx::limits::MAX_STRIDE`]).
pub const GPU_MAX_STRIDE: usize = crate::onnx::limits::MAX_STRIDE;

fn div_up(a: usize, b: u32) -> u32 {
    a.div_ceil(b as usize) as u32
}

/// How the conv kernel is run; for tuning benchmarks (see [`GpuContext::conv2d_with`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvKernel {
    /// Output pixels per invocation.
    pub px: u32,
    /// vec4 groups of output channels per invocation; `(px, cov)` must be generated in the
    /// form chosen ([`CONV_VARIANTS`]).
    pub cov: u32,
    /// Put each channel block's weights in a uniform buffer (`conv2d_uw*`) when they fit
    /// 64 KiB; otherwise (or when `false`) read them from a storage buffer (`conv2d_sw_*`).
    pub uniform_weights: bool,
    /// For 3x3 kernels with uniform weights, use the variant with the kx loop unrolled.
    pub unroll_3x3: bool,
}

impl Default for ConvKernel {
    fn default() -> Self {
        Self { px: CONV_PX, cov: CONV_COV, uniform_weights: true, unroll_3x3: true }
    }
}

/// `(k, dilation, pad, stride)` of a conv the GPU kernel runs: square kernel up to 7, equal
/// stride (1..=16) on both axes, equal dilation (<= 8) and padding on all sides,
/// `dilation*(k-1) <= 12`; else an error naming the limit (the `cpu` and `ort` backends run any
/// conv).
pub fn gpu_conv_shape(conv: &Conv2d) -> Result<(usize, usize, usize, usize)> {
    let [kh, kw] = conv.kernel();
    let [p, ..] = conv.pads;
    if kh != kw || kh == 0 || kh > GPU_MAX_KERNEL {
        return Err(invalid(
            "conv",
            format!(
                "the GPU conv needs a square kernel of at most {GPU_MAX_KERNEL}x{GPU_MAX_KERNEL}, got {kh}x{kw}"
            ),
        ));
    }
    let s = conv.stride[0];
    if conv.stride[1] != s
        || !(1..=GPU_MAX_STRIDE).contains(&s)
        || conv.dilation[0] != conv.dilation[1]
        || conv.pads.iter().any(|&q| q != p)
    {
        return Err(invalid(
            "conv",
            format!(
                "the GPU conv needs the same stride (1..={GPU_MAX_STRIDE}) on both axes and equal dilation and padding on all sides, got stride {:?}, dilation {:?}, pads {:?}",
                conv.stride, conv.dilation, conv.pads
            ),
        ));
    }
    let dil = conv.dilation[0];
    if dil == 0 || dil > GPU_MAX_DILATION || dil * (kh - 1) > GPU_MAX_HALO {
        return Err(invalid(
            "conv",
            format!(
                "dilation {dil} with a {kh}x{kh} kernel exceeds the GPU conv's limits (dilation <= {GPU_MAX_DILATION}, dilation*(k-1) <= {GPU_MAX_HALO})"
            ),
        ));
    }
    Ok((kh, dil, p, s))
}

impl GpuContext {
    /// 2-D convolution ([`Conv2d`] gives the equation); the same result as [`crate::cpu::conv2d`].
    pub fn conv2d(&self, x: &GpuTensor, conv: &Conv2d) -> Result<GpuTensor> {
        self.conv2d_with(x, conv, ConvKernel::default())
    }

    /// [`conv2d`](Self::conv2d) with an explicit kernel choice; for tuning benchmarks and tests.
    pub fn conv2d_with(&self, x: &GpuTensor, conv: &Conv2d, kern: ConvKernel) -> Result<GpuTensor> {
        let ConvKernel { px, cov, .. } = kern;
        let os = conv.output_shape(x.shape)?;
        let (k, dil, pad, stride) = gpu_conv_shape(conv)?;
        let (cin, cout) = (conv.in_channels(), conv.out_channels());
        let cblock = (4 * cov) as usize;
        let nblocks = cout.div_ceil(cblock);
        let cout_pad = nblocks * cblock;
        let block_bytes = (cin * k * k * cblock * 4) as u64;
        let uniform = kern.uniform_weights
            && block_bytes <= UW_BYTES.min(self.info().max_uniform_buffer_binding_size);
        let wd = conv.weight.data();
        let mut bias = conv.bias.clone();
        bias.resize(cout_pad, 0.0);
        let bbuf = self.storage_init("conv bias", bytemuck::cast_slice(&bias));
        let h = x.shape[2];
        let halo = dil * (k - 1);
        let ow = os[3];
        let base = vec![cin as u32, cout as u32, cout_pad as u32, pad as u32, conv.relu as u32];
        let form = match (uniform, k == 3 && kern.unroll_3x3) {
            (true, true) => ConvWeights::Uniform3x3,
            (true, false) => ConvWeights::Uniform,
            (false, _) => ConvWeights::Storage,
        };
        if !CONV_VARIANTS.contains(&(form, px, cov)) {
            return Err(invalid(
                "blocking",
                format!(
                    "{form:?} px={px} cov={cov} is not generated (see CONV_VARIANTS; add it to shaders/conv/gen_conv.py to time it)"
                ),
            ));
        }
        let consts_all = [("DIL", dil as f64), ("STRIDE", stride as f64), ("K", k as f64)];
        let consts =
            if form == ConvWeights::Uniform3x3 { &consts_all[..2] } else { &consts_all[..] };
        // Output rows [a, b) read input rows [a*s - pad, (b-1)*s - pad + halo] (clamped to the
        // image; at least one row, so that a band lying wholly in the bottom padding still binds
        // something: the kernel reads it as zeros).
        let in_rows = |a: usize, b: usize| {
            let i0 = (a * stride).saturating_sub(pad).min(h - 1);
            (i0, ((b - 1) * stride + halo + 1).saturating_sub(pad).min(h).max(i0 + 1))
        };
        let groups = |rows: usize| [div_up(ow, px * CONV_WG[0]), div_up(rows, CONV_WG[1])];
        // Weights as [block][i][ky][kx][cblock]; for uniform weights each block starts at an
        // aligned offset with a full 64 KiB window behind it (the shader's array size).
        let stride = if uniform {
            block_bytes.div_ceil(self.uniform_align) * self.uniform_align
        } else {
            block_bytes
        };
        let words = if uniform {
            ((nblocks as u64 - 1) * stride + UW_BYTES) / 4
        } else {
            nblocks as u64 * stride / 4
        };
        let mut packed = vec![0f32; words as usize];
        for o in 0..cout {
            let (blk, j) = (o / cblock, o % cblock);
            let off = (blk as u64 * stride / 4) as usize;
            for i in 0..cin {
                for t in 0..k * k {
                    packed[off + (i * k * k + t) * cblock + j] = wd[(o * cin + i) * k * k + t];
                }
            }
        }
        let wbuf;
        let passes: Vec<Pass> = if uniform {
            wbuf = self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("conv weights (uniform)"),
                contents: bytemuck::cast_slice(&packed),
                usage: wgpu::BufferUsages::UNIFORM,
            });
            (0..nblocks)
                .map(|blk| {
                    let mut params = base.clone();
                    params.push(blk as u32);
                    Pass {
                        params,
                        extra: vec![
                            wgpu::BufferBinding {
                                buffer: &wbuf,
                                offset: blk as u64 * stride,
                                size: wgpu::BufferSize::new(UW_BYTES),
                            },
                            wgpu::BufferBinding { buffer: &bbuf, offset: 0, size: None },
                        ],
                        z: 1,
                    }
                })
                .collect()
        } else {
            wbuf = self.storage_init("conv weights", bytemuck::cast_slice(&packed));
            let mut params = base;
            params.push(0);
            vec![Pass {
                params,
                extra: vec![
                    wgpu::BufferBinding { buffer: &wbuf, offset: 0, size: None },
                    wgpu::BufferBinding { buffer: &bbuf, offset: 0, size: None },
                ],
                z: nblocks as u32,
            }]
        };
        self.run_rows(&conv_shader_path(form, px, cov), consts, x, os, in_rows, &passes, groups)
    }

    /// Max pooling ([`MaxPool`]); the GPU kernel does 2x2 windows with stride 1 or 2 and no
    /// padding (an error names the limit otherwise).
    pub fn max_pool(&self, x: &GpuTensor, pool: &MaxPool) -> Result<GpuTensor> {
        let stride = pool.stride[0];
        if pool.kernel != [2, 2]
            || pool.stride[1] != stride
            || !(1..=2).contains(&stride)
            || pool.pads != [0; 4]
        {
            return Err(invalid(
                "pool",
                format!("the GPU max-pool does 2x2, stride 1 or 2, unpadded; got {pool:?}"),
            ));
        }
        let os = pool.output_shape(x.shape)?;
        let h = x.shape[2];
        let (c, ow) = (os[1], os[3]);
        self.run_rows(
            "pool/maxpool2x2.wgsl",
            &[("STRIDE", stride as f64)],
            x,
            os,
            |a, b| (a * stride, ((b - 1) * stride + 2).min(h)),
            &[Pass { params: vec![c as u32], extra: vec![], z: c as u32 }],
            |rows| [div_up(ow, 64), rows as u32],
        )
    }

    /// The window `[y0, y0+h) x [x0, x0+w)`.
    pub fn crop(
        &self,
        x: &GpuTensor,
        y0: usize,
        x0: usize,
        h: usize,
        w: usize,
    ) -> Result<GpuTensor> {
        let os = crop_output_shape(x.shape, y0, x0, h, w)?;
        let c = os[1];
        self.run_rows(
            "layout/crop.wgsl",
            &[],
            x,
            os,
            |a, b| (a + y0, b + y0),
            &[Pass { params: vec![c as u32, y0 as u32, x0 as u32], extra: vec![], z: c as u32 }],
            |rows| [div_up(w, 64), rows as u32],
        )
    }

    /// Centre crop to `h` x `w` ([`center_offset`]).
    pub fn center_crop(&self, x: &GpuTensor, h: usize, w: usize) -> Result<GpuTensor> {
        let (oy, ox) = center_offset(x.shape, h, w);
        self.crop(x, oy, ox, h, w)
    }

    /// Concatenation along channels, in order. NCHW makes this one buffer copy per input (no
    /// binding limit applies to copies).
    pub fn concat(&self, xs: &[&GpuTensor]) -> Result<GpuTensor> {
        let Some(first) = xs.first() else {
            return Err(invalid("concat", "needs at least one input"));
        };
        if let Some(x) = xs.iter().find(|x| x.shape[2..] != first.shape[2..]) {
            return Err(invalid(
                "concat",
                format!("inputs differ in size: {:?} vs {:?}", first.shape, x.shape),
            ));
        }
        let shape = [1, xs.iter().map(|x| x.shape[1]).sum(), first.shape[2], first.shape[3]];
        let bytes: u64 = xs.iter().map(|x| x.byte_len()).sum();
        self.check_buffer("concat output", bytes)?;
        let out = GpuTensor { buffer: self.storage("concat", bytes), shape };
        let mut enc = self.device.create_command_encoder(&Default::default());
        let mut off = 0;
        for x in xs {
            enc.copy_buffer_to_buffer(&x.buffer, 0, &out.buffer, off, x.byte_len());
            off += x.byte_len();
        }
        self.queue.submit([enc.finish()]);
        Ok(out)
    }

    /// Upsampling by an integer factor.
    pub fn upsample(&self, x: &GpuTensor, factor: usize, mode: Upsample) -> Result<GpuTensor> {
        let os = upsample_output_shape(x.shape, factor)?;
        let [_, c, h, _] = x.shape;
        let ow = os[3];
        self.run_rows(
            "layout/upsample.wgsl",
            &[("MODE", if mode == Upsample::Nearest { 0.0 } else { 1.0 })],
            x,
            os,
            // Bilinear reads rows floor((y+0.5)/f-0.5) and the next: [a/f - 1, (b-1)/f + 2).
            |a, b| ((a / factor).saturating_sub(1), ((b - 1) / factor + 2).min(h)),
            &[Pass { params: vec![c as u32, factor as u32], extra: vec![], z: c as u32 }],
            |rows| [div_up(ow, 64), rows as u32],
        )
    }

    /// Per-pixel L2 normalisation over channels: `v / max(|v|, eps)`.
    pub fn l2_normalize(&self, x: &GpuTensor, eps: f32) -> Result<GpuTensor> {
        let [_, c, _, w] = x.shape;
        let pass = Pass { params: vec![c as u32, eps.to_bits()], extra: vec![], z: 1 };
        self.run_rows(
            "norm/l2_normalize.wgsl",
            &[],
            x,
            x.shape,
            |a, b| (a, b),
            &[pass],
            |rows| [div_up(w, 64), rows as u32],
        )
    }

    /// Average pooling without padding ([`AvgPool`]: any window and stride within its limits);
    /// the same result as [`crate::cpu::avg_pool`] up to rounding. Output rows `[a, b)` read
    /// input rows `[a*sy, (b-1)*sy + kh)`.
    pub fn avg_pool(&self, x: &GpuTensor, pool: &AvgPool) -> Result<GpuTensor> {
        let os = pool.output_shape(x.shape)?;
        let ([kh, kw], [sy, sx]) = (pool.kernel, pool.stride);
        let (c, ow) = (os[1], os[3]);
        self.run_rows(
            "pool/avgpool.wgsl",
            &[],
            x,
            os,
            |a, b| (a * sy, (b - 1) * sy + kh),
            &[Pass {
                params: vec![c as u32, kh as u32, kw as u32, sy as u32, sx as u32],
                extra: vec![],
                z: c as u32,
            }],
            |rows| [div_up(ow, 64), rows as u32],
        )
    }

    /// Softmax over channels at each pixel (the same as [`crate::cpu::softmax`] up to `exp`'s
    /// rounding).
    pub fn softmax(&self, x: &GpuTensor) -> Result<GpuTensor> {
        let [_, c, _, w] = x.shape;
        let pass = Pass { params: vec![c as u32], extra: vec![], z: 1 };
        self.run_rows(
            "norm/softmax.wgsl",
            &[],
            x,
            x.shape,
            |a, b| (a, b),
            &[pass],
            |rows| [div_up(w, 64), rows as u32],
        )
    }

    fn unary(&self, x: &GpuTensor, op: u32) -> Result<GpuTensor> {
        let [_, c, _, w] = x.shape;
        let pass = Pass { params: vec![c as u32], extra: vec![], z: c as u32 };
        self.run_rows(
            "pointwise/unary.wgsl",
            &[("OP", f64::from(op))],
            x,
            x.shape,
            |a, b| (a, b),
            &[pass],
            |rows| [div_up(w, 64), rows as u32],
        )
    }

    /// `max(0, x)`, element-wise.
    pub fn relu(&self, x: &GpuTensor) -> Result<GpuTensor> {
        self.unary(x, 0)
    }

    /// `1 / (1 + exp(-x))`, element-wise.
    pub fn sigmoid(&self, x: &GpuTensor) -> Result<GpuTensor> {
        self.unary(x, 1)
    }

    /// Element-wise `a + b` of two tensors of the same shape (no broadcasting); tiled by row
    /// bands of both inputs like every kernel.
    pub fn add(&self, a: &GpuTensor, b: &GpuTensor) -> Result<GpuTensor> {
        self.binary(a, b, 0, "add")
    }

    /// Element-wise `a * b` of two tensors of the same shape (no broadcasting), e.g. a gate
    /// times a fill; tiled like [`Self::add`].
    pub fn mul(&self, a: &GpuTensor, b: &GpuTensor) -> Result<GpuTensor> {
        self.binary(a, b, 1, "mul")
    }

    /// `pointwise/binary.wgsl` with `OP = op` (0 add, 1 multiply); `what` names it in errors.
    fn binary(&self, a: &GpuTensor, b: &GpuTensor, op: u32, what: &str) -> Result<GpuTensor> {
        const PATH: &str = "pointwise/binary.wgsl";
        if a.shape != b.shape {
            return Err(invalid(
                what,
                format!("inputs differ in shape: {:?} vs {:?} (no broadcasting)", a.shape, b.shape),
            ));
        }
        let [_, c, h, w] = a.shape;
        self.check_buffer(PATH, a.byte_len())?;
        let bands = self.plan_bands(PATH, h, |y0, y1| (c * (y1 - y0) * w * 4) as u64)?;
        let pipe = self.pipeline(PATH, &[("OP", f64::from(op))])?;
        let out = GpuTensor { buffer: self.storage(what, a.byte_len()), shape: a.shape };
        let whole = bands.len() == 1;
        for &(y0, y1) in &bands {
            let rows = y1 - y0;
            let tile = TileRows {
                in_w: w as u32,
                in_h: h as u32,
                in_y0: y0 as u32,
                in_rows: rows as u32,
                out_w: w as u32,
                out_h: h as u32,
                out_y0: y0 as u32,
                out_rows: rows as u32,
            };
            let mut words = tile.words();
            words.push(c as u32);
            let ubuf = self.uniform(&words);
            let mut enc = self.device.create_command_encoder(&Default::default());
            let (ab, bb) = (self.band(&mut enc, a, y0, y1), self.band(&mut enc, b, y0, y1));
            let outb = if whole {
                out.buffer.clone()
            } else {
                self.storage("out band", (c * rows * w * 4) as u64)
            };
            self.dispatch(
                &mut enc,
                &pipe,
                &[&ubuf, &ab, &bb, &outb],
                [div_up(w, 64), rows as u32, c as u32],
            )?;
            if !whole {
                self.unband(&mut enc, &outb, &out, y0, rows);
            }
            self.queue.submit([enc.finish()]);
            if !whole {
                self.wait()?;
            }
        }
        Ok(out)
    }

    /// Cost volume + winner-take-all on the GPU, the same result as
    /// [`crate::cpu::match_features`] ([`crate::cost`] has the convention). Tiled by bands of
    /// reference rows: the `[h][w][d]` volume of a row band is contiguous, so each band is
    /// computed, decided (WTA) and, when `keep_volume`, read back on its own; the full volume
    /// never has to exist on the device.
    pub fn match_features(
        &self,
        left: &GpuTensor,
        right: &GpuTensor,
        spec: &CostVolumeSpec,
        keep_volume: bool,
    ) -> Result<MatchOutput> {
        if left.shape != right.shape {
            return Err(invalid(
                "right",
                format!(
                    "left and right features differ in shape: {:?} vs {:?}",
                    left.shape, right.shape
                ),
            ));
        }
        let [_, c, h, w] = left.shape;
        let (dmin, dmax, nd) = spec.range.expand(h, w)?;
        let mut range_words: Vec<i32> = dmin.clone();
        range_words.extend_from_slice(&dmax);
        let range = GpuTensor {
            buffer: self.storage_init("range", bytemuck::cast_slice(&range_words)),
            shape: [1, 2, h, w],
        };

        // `Some((min, max))` for a global range (one dmin for every pixel).
        let global = match spec.range {
            DisparityRange::Global { min, max } => Some((min, max)),
            DisparityRange::PerPixel { .. } => None,
        };
        // Per-pixel inputs of the pair kernel and its constant buffers.
        let dir = if spec.direction == Direction::LeftToRight { 0.0 } else { 1.0 };
        type PairInputs<'a> =
            (GpuTensor, GpuTensor, usize, Vec<wgpu::Buffer>, &'a str, Vec<(&'a str, f64)>);
        let (fa, fb, chans, extra, path, consts): PairInputs = match &spec.similarity {
            // A global range shares partner loads between neighbouring pixels (dot_global.wgsl).
            Similarity::Dot if global.is_some() => {
                (left.clone(), right.clone(), c, vec![], "cost/dot_global.wgsl", vec![("DIR", dir)])
            }
            Similarity::Dot => {
                (left.clone(), right.clone(), c, vec![], "cost/dot.wgsl", vec![("DIR", dir)])
            }
            Similarity::Mlp(head) => {
                head.validate(c)?;
                let l0 = &head.layers[0];
                let h1 = l0.out_dim;
                // Split W1 [h1][2C] into its left and right halves, each a 1x1 conv.
                let mut wl = Vec::with_capacity(h1 * c);
                let mut wr = Vec::with_capacity(h1 * c);
                for o in 0..h1 {
                    wl.extend_from_slice(&l0.weight[o * 2 * c..o * 2 * c + c]);
                    wr.extend_from_slice(&l0.weight[o * 2 * c + c..(o + 1) * 2 * c]);
                }
                let ca = Conv2d::valid(Tensor::new([h1, c, 1, 1], wl)?, l0.bias.clone(), 1, false);
                let cb = Conv2d::valid(Tensor::new([h1, c, 1, 1], wr)?, vec![0.0; h1], 1, false);
                let fa = self.conv2d(left, &ca)?;
                let fb = self.conv2d(right, &cb)?;
                let mut rest = Vec::new();
                let mut dims = Vec::new();
                for l in &head.layers[1..] {
                    rest.extend_from_slice(&l.weight);
                    rest.extend_from_slice(&l.bias);
                    dims.push(l.out_dim as u32);
                }
                let extra = vec![
                    self.storage_init("head weights", bytemuck::cast_slice(&rest)),
                    self.storage_init("head dims", bytemuck::cast_slice(&dims)),
                ];
                let sig = if head.output == HeadOutput::Sigmoid { 1.0 } else { 0.0 };
                (fa, fb, h1, extra, "cost/mlp.wgsl", vec![("DIR", dir), ("SIGMOID", sig)])
            }
        };
        let n_rest = match &spec.similarity {
            Similarity::Dot => 0,
            Similarity::Mlp(head) => head.layers.len() as u32 - 1,
        };
        let extra_max = extra.iter().map(|b| b.size()).max().unwrap_or(0);
        let bands = self.plan_bands("cost volume", h, |a, b| {
            let r = b - a;
            ((r * w * nd * 4) as u64).max((chans * r * w * 4) as u64).max(extra_max)
        })?;
        let pipe = self.pipeline(path, &consts)?;
        let wta = self.pipeline("cost/wta.wgsl", &[])?;
        let result =
            GpuTensor { buffer: self.storage("wta", (2 * h * w * 4) as u64), shape: [1, 2, h, w] };
        let mut volume = if keep_volume { Vec::with_capacity(h * w * nd) } else { Vec::new() };
        for &(a, b) in &bands {
            let r = b - a;
            let tile = TileRows {
                in_w: w as u32,
                in_h: h as u32,
                in_y0: a as u32,
                in_rows: r as u32,
                out_w: w as u32,
                out_h: h as u32,
                out_y0: a as u32,
                out_rows: r as u32,
            };
            let mut words = tile.words();
            match &spec.similarity {
                Similarity::Dot => match global {
                    Some((dmin, dmax)) => {
                        words.extend_from_slice(&[c as u32, nd as u32, dmin as u32, dmax as u32])
                    }
                    None => words.extend_from_slice(&[c as u32, nd as u32]),
                },
                Similarity::Mlp(_) => words.extend_from_slice(&[chans as u32, nd as u32, n_rest]),
            }
            let ubuf = self.uniform(&words);
            let mut wwords = tile.words();
            wwords.push(nd as u32);
            let wubuf = self.uniform(&wwords);
            let vol_bytes = (r * w * nd * 4) as u64;
            let vol = self.storage("volume band", vol_bytes);
            let mut enc = self.device.create_command_encoder(&Default::default());
            let ab = self.band(&mut enc, &fa, a, b);
            let bb = self.band(&mut enc, &fb, a, b);
            let rb = self.band(&mut enc, &range, a, b);
            let mut bufs: Vec<&wgpu::Buffer> = vec![&ubuf, &ab, &bb];
            // dot_global.wgsl takes its range from the parameters.
            if !(global.is_some() && matches!(spec.similarity, Similarity::Dot)) {
                bufs.push(&rb);
            }
            bufs.extend(extra.iter());
            bufs.push(&vol);
            // dot_global.wgsl computes 8 pixels x 16 entries per invocation, dot.wgsl 8
            // entries, mlp.wgsl one.
            let groups = match (&spec.similarity, global) {
                (Similarity::Dot, Some(_)) => [div_up(w, 8 * 64), r as u32, div_up(nd, 16)],
                (Similarity::Dot, None) => [div_up(w, 64), r as u32, div_up(nd, 8)],
                (Similarity::Mlp(_), _) => [div_up(w, 64), r as u32, nd as u32],
            };
            self.dispatch(&mut enc, &pipe, &bufs, groups)?;
            let whole = bands.len() == 1;
            let outb = if whole {
                result.buffer.clone()
            } else {
                self.storage("wta band", (2 * r * w * 4) as u64)
            };
            self.dispatch(
                &mut enc,
                &wta,
                &[&wubuf, &vol, &rb, &outb],
                [div_up(w, 64), r as u32, 1],
            )?;
            if !whole {
                self.unband(&mut enc, &outb, &result, a, r);
            }
            let staging = keep_volume.then(|| {
                let s = self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("volume readback"),
                    size: vol_bytes,
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                });
                enc.copy_buffer_to_buffer(&vol, 0, &s, 0, vol_bytes);
                s
            });
            self.queue.submit([enc.finish()]);
            match staging {
                Some(s) => volume.extend(self.map_read(&s, vol_bytes)?),
                None if !whole => self.wait()?,
                None => {}
            }
        }
        let res = self.download(&result)?.into_data();
        let (dv, cv) = res.split_at(h * w);
        Ok(MatchOutput {
            wta: Wta { width: w, height: h, disparity: dv.to_vec(), cost: cv.to_vec() },
            volume: keep_volume.then_some(CostVolume {
                direction: spec.direction,
                height: h,
                width: w,
                num_disp: nd,
                dmin,
                data: volume,
            }),
        })
    }
}

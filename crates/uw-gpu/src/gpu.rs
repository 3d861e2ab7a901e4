//! GPU implementations of the operations (WGSL kernels in `shaders/`), tiled by rows when a
//! tensor exceeds the storage-binding limit.

use crate::cost::{CostVolume, CostVolumeSpec, Direction, HeadOutput, MatchOutput, Similarity};
use crate::device::{GpuContext, GpuTensor, TileRows};
use crate::error::{Result, invalid};
use crate::ops::{Conv2d, Upsample, crop_offset, crop_output_shape, maxpool_output_shape};
use crate::tensor::Tensor;

/// Conv register blocking: pixels per invocation and vec4 output-channel groups (see conv2d.wgsl).
pub(crate) const CONV_PX: u32 = 4;
pub(crate) const CONV_COV: u32 = 2;
const CONV_WG: [u32; 2] = [8, 8];

fn div_up(a: usize, b: u32) -> u32 {
    a.div_ceil(b as usize) as u32
}

impl GpuContext {
    /// 2-D convolution ([`Conv2d`] gives the equation); the same result as [`crate::cpu::conv2d`].
    pub fn conv2d(&self, x: &GpuTensor, conv: &Conv2d) -> Result<GpuTensor> {
        self.conv2d_blocked(x, conv, CONV_PX, CONV_COV)
    }

    /// [`conv2d`](Self::conv2d) with an explicit register blocking (`px` pixels x `4*cov`
    /// channels per invocation, `px <= 8`, `px*cov <= 16`); for tuning benchmarks.
    pub fn conv2d_blocked(&self, x: &GpuTensor, conv: &Conv2d, px: u32, cov: u32) -> Result<GpuTensor> {
        let os = conv.output_shape(x.shape)?;
        if conv.halo() > 12 {
            return Err(invalid("conv", format!("dilation*(k-1) = {} exceeds the 12 the GPU kernel supports", conv.halo())));
        }
        if !(1..=8).contains(&px) || cov == 0 || px * cov > 16 {
            return Err(invalid("blocking", format!("px={px}, cov={cov}: need 1 <= px <= 8 and px*cov <= 16")));
        }
        let (cin, cout, k) = (conv.in_channels(), conv.out_channels(), conv.kernel_size());
        let cblock = (4 * cov) as usize;
        let cout_pad = cout.div_ceil(cblock) * cblock;
        // Repack [o][i][ky][kx] -> [i][ky][kx][o_pad] so one vec4 load gives 4 output channels.
        let mut packed = vec![0f32; cin * k * k * cout_pad];
        let wd = conv.weight.data();
        for o in 0..cout {
            for i in 0..cin {
                for t in 0..k * k {
                    packed[(i * k * k + t) * cout_pad + o] = wd[(o * cin + i) * k * k + t];
                }
            }
        }
        let mut bias = conv.bias.clone();
        bias.resize(cout_pad, 0.0);
        let wbuf = self.storage_init("conv weights", bytemuck::cast_slice(&packed));
        let bbuf = self.storage_init("conv bias", bytemuck::cast_slice(&bias));
        let h = x.shape[2];
        let (pad, halo) = (conv.pad, conv.halo());
        let ow = os[3];
        let params = [cin as u32, cout as u32, cout_pad as u32, pad as u32, conv.relu as u32];
        let consts = [("K", k as f64), ("DIL", conv.dilation as f64), ("PX", px as f64), ("COV", cov as f64)];
        self.run_rows(
            "conv/conv2d.wgsl",
            &consts,
            x,
            os,
            |a, b| (a.saturating_sub(pad), (b + halo).saturating_sub(pad).min(h)),
            &[&wbuf, &bbuf],
            &params,
            |rows| [div_up(ow, px * CONV_WG[0]), div_up(rows, CONV_WG[1]), (cout_pad / cblock) as u32],
        )
    }

    /// 2x2 max pooling, stride 1 or 2.
    pub fn maxpool2x2(&self, x: &GpuTensor, stride: usize) -> Result<GpuTensor> {
        let os = maxpool_output_shape(x.shape, stride)?;
        let h = x.shape[2];
        let (c, ow) = (os[1], os[3]);
        self.run_rows(
            "pool/maxpool2x2.wgsl",
            &[("STRIDE", stride as f64)],
            x,
            os,
            |a, b| (a * stride, ((b - 1) * stride + 2).min(h)),
            &[],
            &[c as u32],
            |rows| [div_up(ow, 64), rows as u32, c as u32],
        )
    }

    /// Centre crop to `h` x `w`.
    pub fn center_crop(&self, x: &GpuTensor, h: usize, w: usize) -> Result<GpuTensor> {
        let os = crop_output_shape(x.shape, h, w)?;
        let (oy, ox) = crop_offset(x.shape, h, w);
        let c = os[1];
        self.run_rows(
            "layout/crop.wgsl",
            &[],
            x,
            os,
            |a, b| (a + oy, b + oy),
            &[],
            &[c as u32, oy as u32, ox as u32],
            |rows| [div_up(w, 64), rows as u32, c as u32],
        )
    }

    /// Concatenation along channels (`a` first). NCHW makes this two buffer copies (no binding
    /// limit applies to copies).
    pub fn concat(&self, a: &GpuTensor, b: &GpuTensor) -> Result<GpuTensor> {
        if a.shape[2..] != b.shape[2..] {
            return Err(invalid("b", format!("concat needs equal sizes: {:?} vs {:?}", a.shape, b.shape)));
        }
        let shape = [1, a.shape[1] + b.shape[1], a.shape[2], a.shape[3]];
        let bytes = a.byte_len() + b.byte_len();
        self.check_buffer("concat output", bytes)?;
        let out = GpuTensor { buffer: self.storage("concat", bytes), shape };
        let mut enc = self.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(&a.buffer, 0, &out.buffer, 0, a.byte_len());
        enc.copy_buffer_to_buffer(&b.buffer, 0, &out.buffer, a.byte_len(), b.byte_len());
        self.queue.submit([enc.finish()]);
        Ok(out)
    }

    /// Upsampling by an integer factor.
    pub fn upsample(&self, x: &GpuTensor, factor: usize, mode: Upsample) -> Result<GpuTensor> {
        if factor == 0 || factor > 16 {
            return Err(invalid("factor", format!("upsampling factor must be 1..=16, got {factor}")));
        }
        let [_, c, h, w] = x.shape;
        let os = [1, c, h * factor, w * factor];
        let ow = os[3];
        self.run_rows(
            "layout/upsample.wgsl",
            &[("MODE", if mode == Upsample::Nearest { 0.0 } else { 1.0 })],
            x,
            os,
            // Bilinear reads rows floor((y+0.5)/f-0.5) and the next: [a/f - 1, (b-1)/f + 2).
            |a, b| ((a / factor).saturating_sub(1), ((b - 1) / factor + 2).min(h)),
            &[],
            &[c as u32, factor as u32],
            |rows| [div_up(ow, 64), rows as u32, c as u32],
        )
    }

    /// Per-pixel L2 normalisation over channels: `v / max(|v|, eps)`.
    pub fn l2_normalize(&self, x: &GpuTensor, eps: f32) -> Result<GpuTensor> {
        let [_, c, _, w] = x.shape;
        self.run_rows("norm/l2_normalize.wgsl", &[], x, x.shape, |a, b| (a, b), &[], &[c as u32, eps.to_bits()], |rows| {
            [div_up(w, 64), rows as u32, 1]
        })
    }

    /// Cost volume + winner-take-all on the GPU ([`crate::cost`] has the layout and invalid
    /// value). Tiled by bands of reference rows: the `[h][w][d]` volume of a row band is
    /// contiguous, so each band is computed, decided (WTA) and, if asked, read back on its own;
    /// the full volume never has to exist on the device.
    pub fn match_features(&self, left: &GpuTensor, right: &GpuTensor, spec: &CostVolumeSpec) -> Result<MatchOutput> {
        if left.shape != right.shape {
            return Err(invalid("right", format!("left and right features differ in shape: {:?} vs {:?}", left.shape, right.shape)));
        }
        let [_, c, h, w] = left.shape;
        let (dmin, dmax, nd) = spec.range.expand(h, w)?;
        let mut range_words: Vec<i32> = dmin.clone();
        range_words.extend_from_slice(&dmax);
        let range = GpuTensor { buffer: self.storage_init("range", bytemuck::cast_slice(&range_words)), shape: [1, 2, h, w] };

        // Per-pixel inputs of the pair kernel and its constant buffers.
        let dir = if spec.direction == Direction::LeftToRight { 0.0 } else { 1.0 };
        type PairInputs<'a> = (GpuTensor, GpuTensor, usize, Vec<wgpu::Buffer>, &'a str, Vec<(&'a str, f64)>);
        let (fa, fb, chans, extra, path, consts): PairInputs = match &spec.similarity {
            Similarity::Dot => (left.clone(), right.clone(), c, vec![], "cost/dot.wgsl", vec![("DIR", dir)]),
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
                let extra = vec![self.storage_init("head weights", bytemuck::cast_slice(&rest)), self.storage_init("head dims", bytemuck::cast_slice(&dims))];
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
        let result = GpuTensor { buffer: self.storage("wta", (2 * h * w * 4) as u64), shape: [1, 2, h, w] };
        let mut volume = if spec.keep_volume { Vec::with_capacity(h * w * nd) } else { Vec::new() };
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
                Similarity::Dot => words.extend_from_slice(&[c as u32, nd as u32]),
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
            let mut bufs: Vec<&wgpu::Buffer> = vec![&ubuf, &ab, &bb, &rb];
            bufs.extend(extra.iter());
            bufs.push(&vol);
            // dot.wgsl computes 8 entries per invocation, mlp.wgsl one.
            let zgroups = if matches!(spec.similarity, Similarity::Dot) { nd.div_ceil(8) } else { nd };
            self.dispatch(&mut enc, &pipe, &bufs, [div_up(w, 64), r as u32, zgroups as u32])?;
            let whole = bands.len() == 1;
            let outb = if whole { result.buffer.clone() } else { self.storage("wta band", (2 * r * w * 4) as u64) };
            self.dispatch(&mut enc, &wta, &[&wubuf, &vol, &rb, &outb], [div_up(w, 64), r as u32, 1])?;
            if !whole {
                self.unband(&mut enc, &outb, &result, a, r);
            }
            let staging = spec.keep_volume.then(|| {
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
        let (dv, sv) = res.split_at(h * w);
        Ok(MatchOutput {
            disparity: Tensor::new([1, 1, h, w], dv.to_vec())?,
            score: Tensor::new([1, 1, h, w], sv.to_vec())?,
            volume: spec.keep_volume.then_some(CostVolume { height: h, width: w, num_disp: nd, dmin, data: volume }),
        })
    }
}

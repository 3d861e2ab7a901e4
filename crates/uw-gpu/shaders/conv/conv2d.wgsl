// Square 2-D convolution, stride 1, zero padding, bias, optional ReLU; NCHW.
// Register blocking: each invocation computes PX consecutive output pixels of one row for
// 4*COV output channels (accumulators acc[px*COV + j], a vec4 of channels each). Weights are
// pre-packed on the host as [cin][k][k][cout_pad] (cout_pad a multiple of 4*COV), read as vec4;
// their index depends only on loop counters and the workgroup's channel block, so the loads are
// uniform (one load, broadcast to all SIMD lanes on lavapipe). The input row segment needed by
// the PX pixels (PX + (K-1)*DIL values) is loaded once per (ci, ky) and reused for every kx.

override K: u32 = 3u;      // kernel size
override DIL: u32 = 1u;    // dilation
override PX: u32 = 4u;     // pixels per invocation (<= 8)
override COV: u32 = 2u;    // vec4 output-channel groups per invocation (PX*COV <= 16)

struct Params {
    t: Tile,
    cin: u32,
    cout: u32,
    cout_pad: u32,
    pad: u32,
    relu: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> inp: array<f32>;
@group(0) @binding(2) var<storage, read> wts: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> outp: array<f32>;

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let ox0 = gid.x * PX;
    let oyl = gid.y;
    let t = p.t;
    // No early return: every invocation runs the same loops (keeps weight loads uniform);
    // out-of-range pixels are masked at the store.
    let oy = t.out_y0 + min(oyl, t.out_rows - 1u);
    let cb = wid.z;
    let cv4 = p.cout_pad / 4u;
    let in_w = i32(t.in_w);

    var acc: array<vec4<f32>, 16>;
    for (var i = 0u; i < 16u; i++) {
        acc[i] = vec4<f32>(0.0);
    }
    var seg: array<f32, 20>;
    let x0 = i32(ox0) - i32(p.pad);
    for (var ci = 0u; ci < p.cin; ci++) {
        for (var ky = 0u; ky < K; ky++) {
            let iy = i32(oy) - i32(p.pad) + i32(ky * DIL);
            let row_ok = iy >= 0 && iy < i32(t.in_h);
            let iyc = u32(clamp(iy, i32(t.in_y0), i32(t.in_y0 + t.in_rows - 1u)));
            let rbase = (ci * t.in_rows + (iyc - t.in_y0)) * t.in_w;
            for (var s = 0u; s < PX + (K - 1u) * DIL; s++) {
                let ix = x0 + i32(s);
                let ixc = clamp(ix, 0, in_w - 1);
                let v = inp[rbase + u32(ixc)];
                seg[s] = select(0.0, v, row_ok && ix == ixc);
            }
            let wrow = (ci * K + ky) * K;
            for (var kx = 0u; kx < K; kx++) {
                let wb = (wrow + kx) * cv4 + cb * COV;
                for (var j = 0u; j < COV; j++) {
                    let w = wts[wb + j];
                    for (var px = 0u; px < PX; px++) {
                        acc[px * COV + j] = fma(vec4<f32>(seg[px + kx * DIL]), w, acc[px * COV + j]);
                    }
                }
            }
        }
    }

    if (oyl >= t.out_rows) {
        return;
    }
    for (var j = 0u; j < COV; j++) {
        let co = (cb * COV + j) * 4u;
        let b = bias[cb * COV + j];
        for (var px = 0u; px < PX; px++) {
            let ox = ox0 + px;
            if (ox >= t.out_w) {
                break;
            }
            var v = acc[px * COV + j] + b;
            if (p.relu != 0u) {
                v = max(v, vec4<f32>(0.0));
            }
            for (var e = 0u; e < 4u; e++) {
                if (co + e < p.cout) {
                    outp[((co + e) * t.out_rows + oyl) * t.out_w + ox] = v[e];
                }
            }
        }
    }
}

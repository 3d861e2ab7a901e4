// Integer-factor upsampling. MODE 0: nearest (source floor(o / f)); MODE 1: bilinear with
// half-pixel centres (source (o + 0.5)/f - 0.5, clamped to the image), like ONNX Resize.
override MODE: u32 = 0u;

struct Params {
    t: Tile,
    channels: u32,
    factor: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> inp: array<f32>;
@group(0) @binding(2) var<storage, read_write> outp: array<f32>;

// (i0, i1, weight of i1) for output coordinate o; matches cpu::bilinear_taps.
fn taps(o: u32, n: u32) -> vec3<f32> {
    let s = max((f32(o) + 0.5) / f32(p.factor) - 0.5, 0.0);
    let i0 = min(u32(floor(s)), n - 1u);
    let i1 = min(i0 + 1u, n - 1u);
    return vec3<f32>(f32(i0), f32(i1), s - f32(i0));
}

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let t = p.t;
    let ox = gid.x;
    let oyl = gid.y;
    let c = gid.z;
    if (ox >= t.out_w || oyl >= t.out_rows || c >= p.channels) {
        return;
    }
    let oy = t.out_y0 + oyl;
    var v: f32;
    if (MODE == 0u) {
        v = inp[band_index(c, oy / p.factor, ox / p.factor, t.in_y0, t.in_rows, t.in_w)];
    } else {
        let ty = taps(oy, t.in_h);
        let tx = taps(ox, t.in_w);
        let y0 = u32(ty.x);
        let y1 = u32(ty.y);
        let x0 = u32(tx.x);
        let x1 = u32(tx.y);
        let a = inp[band_index(c, y0, x0, t.in_y0, t.in_rows, t.in_w)];
        let b = inp[band_index(c, y0, x1, t.in_y0, t.in_rows, t.in_w)];
        let d = inp[band_index(c, y1, x0, t.in_y0, t.in_rows, t.in_w)];
        let e = inp[band_index(c, y1, x1, t.in_y0, t.in_rows, t.in_w)];
        let top = a * (1.0 - tx.z) + b * tx.z;
        let bot = d * (1.0 - tx.z) + e * tx.z;
        v = top * (1.0 - ty.z) + bot * ty.z;
    }
    outp[(c * t.out_rows + oyl) * t.out_w + ox] = v;
}

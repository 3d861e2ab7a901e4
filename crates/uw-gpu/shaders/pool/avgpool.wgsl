// Average pooling without padding: out[c, oy, ox] = mean of the kh x kw window at
// (oy*sy, ox*sx) (every window lies inside the image). One output element per invocation.
struct Params {
    t: Tile,
    channels: u32,
    kh: u32,
    kw: u32,
    sy: u32,
    sx: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> inp: array<f32>;
@group(0) @binding(2) var<storage, read_write> outp: array<f32>;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let t = p.t;
    let ox = gid.x;
    let oyl = gid.y;
    let c = gid.z;
    if (ox >= t.out_w || oyl >= t.out_rows || c >= p.channels) {
        return;
    }
    let iy0 = (t.out_y0 + oyl) * p.sy;
    let ix0 = ox * p.sx;
    var s = 0.0;
    for (var ky = 0u; ky < p.kh; ky++) {
        let base = band_index(c, iy0 + ky, ix0, t.in_y0, t.in_rows, t.in_w);
        var r = 0.0;
        for (var kx = 0u; kx < p.kw; kx++) {
            r += inp[base + kx];
        }
        s += r;
    }
    outp[(c * t.out_rows + oyl) * t.out_w + ox] = s * (1.0 / f32(p.kh * p.kw));
}

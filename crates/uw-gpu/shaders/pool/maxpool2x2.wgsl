// 2x2 max pooling, stride STRIDE (1 or 2), no padding; one output element per invocation.
override STRIDE: u32 = 2u;

struct Params {
    t: Tile,
    channels: u32,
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
    let iy = (t.out_y0 + oyl) * STRIDE;
    let ix = ox * STRIDE;
    let a = band_index(c, iy, ix, t.in_y0, t.in_rows, t.in_w);
    let b = band_index(c, iy + 1u, ix, t.in_y0, t.in_rows, t.in_w);
    let m = max(max(inp[a], inp[a + 1u]), max(inp[b], inp[b + 1u]));
    outp[(c * t.out_rows + oyl) * t.out_w + ox] = m;
}

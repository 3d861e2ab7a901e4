// Copy of a window: out[c, y, x] = in[c, y + off_y, x + off_x] (centre crop).
struct Params {
    t: Tile,
    channels: u32,
    off_y: u32,
    off_x: u32,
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
    let iy = t.out_y0 + oyl + p.off_y;
    outp[(c * t.out_rows + oyl) * t.out_w + ox] = inp[band_index(c, iy, ox + p.off_x, t.in_y0, t.in_rows, t.in_w)];
}

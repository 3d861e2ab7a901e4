// Softmax over channels at each pixel: exp(v[c] - m) / sum_k exp(v[k] - m), m the pixel's
// maximum (no exp overflows). One pixel per invocation; input and output bands hold the same rows.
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
    let x = gid.x;
    let yl = gid.y;
    if (x >= t.out_w || yl >= t.out_rows) {
        return;
    }
    let plane = t.out_rows * t.out_w;
    let base = yl * t.out_w + x;
    var m = inp[base];
    for (var c = 1u; c < p.channels; c++) {
        m = max(m, inp[c * plane + base]);
    }
    var s = 0.0;
    for (var c = 0u; c < p.channels; c++) {
        let e = exp(inp[c * plane + base] - m);
        outp[c * plane + base] = e;
        s += e;
    }
    let inv = 1.0 / s;
    for (var c = 0u; c < p.channels; c++) {
        outp[c * plane + base] = outp[c * plane + base] * inv;
    }
}

// Per-pixel L2 normalisation over channels: v / max(|v|, eps). One pixel per invocation.
struct Params {
    t: Tile,
    channels: u32,
    eps: f32,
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
    var s = 0.0;
    for (var c = 0u; c < p.channels; c++) {
        let v = inp[c * plane + base];
        s = fma(v, v, s);
    }
    let inv = 1.0 / max(sqrt(s), p.eps);
    for (var c = 0u; c < p.channels; c++) {
        outp[c * plane + base] = inp[c * plane + base] * inv;
    }
}

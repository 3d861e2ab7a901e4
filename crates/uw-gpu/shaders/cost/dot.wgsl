// Dot-product similarity volume, [rows][w][num_disp] for a band of reference rows.
// DIR 0: left reference, partner right x - d; DIR 1: right reference, partner left x + d.
// Entry k is disparity d = dmin(y, x) + k; entries with d > dmax or the partner outside the
// image are -inf. Each invocation computes DB consecutive entries of one pixel, so the
// reference value is loaded once per channel.
override DIR: u32 = 0u;
const DB: u32 = 8u;

struct Params {
    t: Tile,
    channels: u32,
    num_disp: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> left: array<f32>;
@group(0) @binding(2) var<storage, read> right: array<f32>;
@group(0) @binding(3) var<storage, read> range: array<i32>;
@group(0) @binding(4) var<storage, read_write> vol: array<f32>;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let t = p.t;
    let x = gid.x;
    let yl = gid.y;
    let k0 = gid.z * DB;
    if (x >= t.out_w || yl >= t.out_rows) {
        return;
    }
    let w = i32(t.out_w);
    let plane = t.out_rows * t.out_w;
    let pix = yl * t.out_w + x;
    let dmin = range[pix];
    let dmax = range[plane + pix];
    var sgn = -1;
    if (DIR == 1u) {
        sgn = 1;
    }
    var acc: array<f32, 8>;
    var xp: array<u32, 8>;
    var ok: array<bool, 8>;
    for (var j = 0u; j < DB; j++) {
        let d = dmin + i32(k0 + j);
        let xo = i32(x) + sgn * d;
        ok[j] = k0 + j < p.num_disp && d <= dmax && xo >= 0 && xo < w;
        xp[j] = u32(clamp(xo, 0, w - 1));
        acc[j] = 0.0;
    }
    let row = yl * t.out_w;
    for (var c = 0u; c < p.channels; c++) {
        let base = c * plane + row;
        var r: f32;
        if (DIR == 0u) {
            r = left[base + x];
        } else {
            r = right[base + x];
        }
        for (var j = 0u; j < DB; j++) {
            var o: f32;
            if (DIR == 0u) {
                o = right[base + xp[j]];
            } else {
                o = left[base + xp[j]];
            }
            acc[j] = fma(r, o, acc[j]);
        }
    }
    for (var j = 0u; j < DB; j++) {
        if (k0 + j < p.num_disp) {
            vol[pix * p.num_disp + k0 + j] = select(neg_inf(), acc[j], ok[j]);
        }
    }
}

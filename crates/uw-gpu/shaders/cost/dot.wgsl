// Dot-product cost volume (cost = -similarity), [rows][w][num_disp] for a band of reference rows.
// DIR 0: left reference, partner right x - d; DIR 1: right reference, partner left x + d.
// Entry k is disparity d = dmin(y, x) + k; entries with d > dmax or the partner outside the
// image are +inf. Each invocation computes 8 consecutive entries k0..k0+7 of one pixel, so the
// reference value is loaded once per channel (named accumulators: lavapipe keeps indexed
// private arrays in memory).
override DIR: u32 = 0u;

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

fn ref_at(i: u32) -> f32 {
    if (DIR == 0u) {
        return left[i];
    }
    return right[i];
}

fn other_at(i: u32) -> f32 {
    if (DIR == 0u) {
        return right[i];
    }
    return left[i];
}

// Partner column (unclamped) of entry k, i.e. disparity dmin + k.
fn partner(x: i32, dmin: i32, k: u32) -> i32 {
    let d = dmin + i32(k);
    if (DIR == 1u) {
        return x + d;
    }
    return x - d;
}

// Writes entry k: minus the sum, or +inf when k is past the volume, above dmax, or the partner is
// outside the image. (Non-short-circuit `&`: plain comparisons, no control flow.)
fn store(base: u32, k: u32, v: f32, xo: i32, dmin: i32, dmax: i32, w: i32) {
    if (k < p.num_disp) {
        let ok = (dmin + i32(k) <= dmax) & (xo >= 0) & (xo < w);
        vol[base + k] = select(pos_inf(), -v, ok);
    }
}

fn at(base: u32, xo: i32, w: i32) -> f32 {
    return other_at(base + u32(clamp(xo, 0, w - 1)));
}

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let t = p.t;
    let x = gid.x;
    let yl = gid.y;
    let k0 = gid.z * 8u;
    if (x >= t.out_w || yl >= t.out_rows) {
        return;
    }
    let w = i32(t.out_w);
    let plane = t.out_rows * t.out_w;
    let pix = yl * t.out_w + x;
    let dmin = range[pix];
    let dmax = range[plane + pix];
    let xi = i32(x);
    let q0 = partner(xi, dmin, k0);
    let q1 = partner(xi, dmin, k0 + 1u);
    let q2 = partner(xi, dmin, k0 + 2u);
    let q3 = partner(xi, dmin, k0 + 3u);
    let q4 = partner(xi, dmin, k0 + 4u);
    let q5 = partner(xi, dmin, k0 + 5u);
    let q6 = partner(xi, dmin, k0 + 6u);
    let q7 = partner(xi, dmin, k0 + 7u);
    var lo = vec4<f32>(0.0);
    var hi = vec4<f32>(0.0);
    let row = yl * t.out_w;
    for (var c = 0u; c < p.channels; c++) {
        let base = c * plane + row;
        let r = ref_at(base + x);
        let a = vec4<f32>(at(base, q0, w), at(base, q1, w), at(base, q2, w), at(base, q3, w));
        let b = vec4<f32>(at(base, q4, w), at(base, q5, w), at(base, q6, w), at(base, q7, w));
        lo = fma(vec4<f32>(r), a, lo);
        hi = fma(vec4<f32>(r), b, hi);
    }
    let o = pix * p.num_disp;
    store(o, k0 + 0u, lo.x, q0, dmin, dmax, w);
    store(o, k0 + 1u, lo.y, q1, dmin, dmax, w);
    store(o, k0 + 2u, lo.z, q2, dmin, dmax, w);
    store(o, k0 + 3u, lo.w, q3, dmin, dmax, w);
    store(o, k0 + 4u, hi.x, q4, dmin, dmax, w);
    store(o, k0 + 5u, hi.y, q5, dmin, dmax, w);
    store(o, k0 + 6u, hi.z, q6, dmin, dmax, w);
    store(o, k0 + 7u, hi.w, q7, dmin, dmax, w);
}

// Winner-take-all with a sub-pixel parabola over each pixel's costs (matches cost::wta_pixel):
// k = first minimum; delta = (c[k-1] - c[k+1]) / (2 (c[k-1] - 2 c[k] + c[k+1])) clamped to
// [-0.5, 0.5] when both neighbours are finite and the parabola is convex. Output band
// [2][rows][w]: channel 0 disparity dmin + k + delta (+inf if no finite entry), 1 the best cost.
struct Params {
    t: Tile,
    num_disp: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> vol: array<f32>;
@group(0) @binding(2) var<storage, read> range: array<i32>;
@group(0) @binding(3) var<storage, read_write> outp: array<f32>;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let t = p.t;
    let x = gid.x;
    let yl = gid.y;
    if (x >= t.out_w || yl >= t.out_rows) {
        return;
    }
    let plane = t.out_rows * t.out_w;
    let pix = yl * t.out_w + x;
    let base = pix * p.num_disp;
    let inf = pos_inf();
    var best = inf;
    var k = p.num_disp;
    for (var i = 0u; i < p.num_disp; i++) {
        let v = vol[base + i];
        if (v < best) {
            best = v;
            k = i;
        }
    }
    var disp = inf;
    if (k < p.num_disp) {
        var delta = 0.0;
        if (k > 0u && k + 1u < p.num_disp) {
            let a = vol[base + k - 1u];
            let c = vol[base + k + 1u];
            let den = a - 2.0 * best + c;
            if (a < inf && c < inf && den > 0.0) {
                delta = clamp(0.5 * (a - c) / den, -0.5, 0.5);
            }
        }
        disp = f32(range[pix]) + f32(k) + delta;
    }
    outp[pix] = disp;
    outp[plane + pix] = best;
}

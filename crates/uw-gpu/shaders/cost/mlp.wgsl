// ms-cnn-fcn matching head cost volume (cost = -head output), [rows][w][num_disp] for a band of
// reference rows.
// The first layer W1 [h1][2C] acts on the pair [left; right], so it splits into
// a = W1_left * left + b1 and b = W1_right * right, computed once per pixel as 1x1 convs on the
// host side of this kernel; here h1 = a(xl) + b(xr), then ReLU and the remaining layers
// (weights packed as W [out][in] then b, per layer; sizes in `dims`), then sigmoid or linear.
// DIR as in dot.wgsl. Invalid entries are +inf.
override DIR: u32 = 0u;
override SIGMOID: u32 = 1u;
const MAXH: u32 = 128u;

struct Params {
    t: Tile,
    h1: u32,        // width of the first layer (channels of a and b)
    num_disp: u32,
    n_rest: u32,    // layers after the first
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> fa: array<f32>;
@group(0) @binding(2) var<storage, read> fb: array<f32>;
@group(0) @binding(3) var<storage, read> range: array<i32>;
@group(0) @binding(4) var<storage, read> rest: array<f32>;
@group(0) @binding(5) var<storage, read> dims: array<u32>;   // out_dim of each rest layer
@group(0) @binding(6) var<storage, read_write> vol: array<f32>;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let t = p.t;
    let x = gid.x;
    let yl = gid.y;
    let k = gid.z;
    if (x >= t.out_w || yl >= t.out_rows || k >= p.num_disp) {
        return;
    }
    let w = i32(t.out_w);
    let plane = t.out_rows * t.out_w;
    let pix = yl * t.out_w + x;
    let d = range[pix] + i32(k);
    var xl = i32(x);
    var xr = i32(x) - d;
    if (DIR == 1u) {
        xl = i32(x) + d;
        xr = i32(x);
    }
    let out_i = pix * p.num_disp + k;
    if (d > range[plane + pix] || xl < 0 || xl >= w || xr < 0 || xr >= w) {
        vol[out_i] = pos_inf();
        return;
    }
    let row = yl * t.out_w;
    var h: array<f32, 128>;
    var g: array<f32, 128>;
    var n = p.h1;
    for (var j = 0u; j < n; j++) {
        h[j] = fa[j * plane + row + u32(xl)] + fb[j * plane + row + u32(xr)];
    }
    var off = 0u;
    for (var l = 0u; l < p.n_rest; l++) {
        let m = dims[l];
        for (var j = 0u; j < n; j++) {
            h[j] = max(h[j], 0.0);
        }
        for (var o = 0u; o < m; o++) {
            var z = rest[off + m * n + o];
            for (var j = 0u; j < n; j++) {
                z = fma(rest[off + o * n + j], h[j], z);
            }
            g[o] = z;
        }
        off += m * n + m;
        for (var o = 0u; o < m; o++) {
            h[o] = g[o];
        }
        n = m;
    }
    var s = h[0];
    if (SIGMOID == 1u) {
        s = 1.0 / (1.0 + exp(-s));
    }
    vol[out_i] = -s;
}

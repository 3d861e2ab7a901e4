// Element-wise activation. OP 0: ReLU max(0, v); OP 1: sigmoid 1 / (1 + exp(-v)) (0 and 1 at
// the extremes: exp(-v) = inf gives 0). Input and output bands hold the same rows.
override OP: u32 = 0u;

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
    if (gid.x >= t.out_w || gid.y >= t.out_rows || gid.z >= p.channels) {
        return;
    }
    let i = (gid.z * t.out_rows + gid.y) * t.out_w + gid.x;
    let v = inp[i];
    if (OP == 0u) {
        outp[i] = max(v, 0.0);
    } else {
        outp[i] = 1.0 / (1.0 + exp(-v));
    }
}

// Element-wise OP of two tensors of the same shape; all three bands hold the same rows.
// OP 0: a + b (e.g. a residual); OP 1: a * b (e.g. a gate times a fill).
override OP: u32 = 0u;

struct Params {
    t: Tile,
    channels: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> outp: array<f32>;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let t = p.t;
    if (gid.x >= t.out_w || gid.y >= t.out_rows || gid.z >= p.channels) {
        return;
    }
    let i = (gid.z * t.out_rows + gid.y) * t.out_w + gid.x;
    if (OP == 0u) {
        outp[i] = a[i] + b[i];
    } else {
        outp[i] = a[i] * b[i];
    }
}

// Element-wise sum of two tensors of the same shape; all three bands hold the same rows.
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
    outp[i] = a[i] + b[i];
}

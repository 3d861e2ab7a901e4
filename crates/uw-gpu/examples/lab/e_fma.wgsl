struct P { n: u32, m: u32 }
@group(0) @binding(0) var<uniform> p: P;
@group(0) @binding(1) var<storage, read_write> outp: array<f32>;
@compute @workgroup_size(64,1,1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
  var a = vec4<f32>(f32(gid.x)); var b = a; var c = a; var d = a;
  for (var i = 0u; i < p.n; i++) {
    a = fma(a, a, vec4<f32>(1.0001)); b = fma(b, b, vec4<f32>(1.0002)); c = fma(c, c, vec4<f32>(1.0003)); d = fma(d, d, vec4<f32>(1.0004));
  }
  outp[gid.x] = a.x + b.y + c.z + d.w;
}

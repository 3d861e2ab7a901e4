//! Speed of `eval::icp_point_to_plane`: 100 000 points against a 20 000-triangle mesh (a bumpy,
//! curved 0.2 m × 0.2 m height field), starting 5 mm / 1.5° off.
//!
//! `cargo run --release -p uw-eval --example icp_speed [points] [threads]`
//! (threads 0 = the shared pool's size; otherwise a pool of that many threads). Prints the median of 5 runs, the iterations and the pose error.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use std::time::Instant;
use uw_core::mesh::TriMesh;
use uw_core::rng::Rng;
use uw_eval::{IcpOptions, icp_point_to_plane};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let count: usize = args.get(1).map_or(Ok(100_000), |s| s.parse())?;
    let threads: usize = args.get(2).map_or(Ok(0), |s| s.parse())?;
    let n = 101; // 2 · 100² = 20 000 triangles
    let mut mesh = TriMesh::default();
    for j in 0..n {
        for i in 0..n {
            let (x, y) =
                (-0.1 + 0.2 * i as f64 / (n - 1) as f64, -0.1 + 0.2 * j as f64 / (n - 1) as f64);
            let z = 0.6 + 0.01 * (40.0 * x).sin() * (30.0 * y).cos() + 0.5 * (x * x + 2.0 * y * y);
            mesh.positions.push(Vector3::new(x, y, z));
        }
    }
    for j in 0..n - 1 {
        for i in 0..n - 1 {
            let v = (j * n + i) as u32;
            mesh.triangles.push([v, v + 1, v + n as u32 + 1]);
            mesh.triangles.push([v, v + n as u32 + 1, v + n as u32]);
        }
    }
    let c = Vector3::new(0.0, 0.0, 0.61);
    let rot = UnitQuaternion::from_scaled_axis(
        Vector3::new(0.3, -0.5, 0.8).normalize() * 1.5f64.to_radians(),
    );
    let truth: Isometry3<f64> = Translation3::from(c + Vector3::new(0.003, -0.002, 0.004))
        * Isometry3::from_parts(Translation3::identity(), rot)
        * Translation3::from(-c);
    let mut rng = Rng::new(1);
    let mut src = Vec::with_capacity(count);
    while src.len() < count {
        let t = mesh.triangles[rng.below(mesh.triangles.len() as u64) as usize]
            .map(|i| mesh.positions[i as usize]);
        let (mut u, mut v) = (rng.uniform(), rng.uniform());
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        let p = t[0]
            + (t[1] - t[0]) * u
            + (t[2] - t[0]) * v
            + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.0005;
        if p.x.abs() < 0.085 && p.y.abs() < 0.085 {
            src.push(truth.inverse_transform_point(&Point3::from(p)).coords);
        }
    }
    let opts = IcpOptions::default();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    let mut secs = Vec::new();
    let mut last = None;
    for _ in 0..5 {
        let t0 = Instant::now();
        last = Some(pool.install(|| icp_point_to_plane(&src, &mesh, &opts))?);
        secs.push(t0.elapsed().as_secs_f64());
    }
    secs.sort_by(f64::total_cmp);
    let r = last.expect("ran 5 times");
    let d = r.target_from_source.inverse() * truth;
    println!(
        "icp_point_to_plane: {} points, {} triangles, threads {}: median {:.3} s (min {:.3}), {} iterations, converged {}, rmse {:.4} mm (noise 0.5 mm), before {:.3} mm, pose error {:.2e} m / {:.2e} rad",
        src.len(),
        mesh.triangles.len(),
        if threads == 0 { "all".to_string() } else { threads.to_string() },
        secs[2],
        secs[0],
        r.iterations,
        r.converged,
        r.rmse_m * 1e3,
        r.rmse_before_m * 1e3,
        d.translation.vector.norm(),
        d.rotation.angle()
    );
    Ok(())
}

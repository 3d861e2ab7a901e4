//! The rasteriser (`uw_core::render`) against ray casting the same picture through the BVH
//! (`uw_core::geometry::bvh`, what the simulator renders scenes with and what a CPU user of
//! Embree / Open3D's `RaycastingScene` would do): a 640x480 pinhole view of a 50 k-triangle
//! bumpy surface (a 160x160-vertex grid, 0.3 m wide at 0.6 m, covering most of the view),
//! shaded by normals. Both on the shared rayon pool (`RAYON_NUM_THREADS=2` for the 2-core
//! figure). The BVH is built once, outside the timing; the rasteriser's time is the whole call.
//! Also the three-view `shape.png` sheet (3 x 480x400) of the same mesh.

use criterion::{Criterion, criterion_group, criterion_main};
use image::{Rgb, RgbImage};
use nalgebra::{Isometry3, Vector3};
use rayon::prelude::*;
use std::hint::black_box;
use uw_core::camera::{PinholeCamera, Ray};
use uw_core::geometry::bvh::Bvh;
use uw_core::mesh::TriMesh;
use uw_core::render::{Light, SheetOptions, Surface, View, render_mesh, shape_sheet};

/// An `n x n`-vertex height field: 2 (n − 1)² triangles.
fn bumpy(n: usize) -> TriMesh {
    let mut positions = Vec::with_capacity(n * n);
    for i in 0..n {
        for j in 0..n {
            let (x, y) =
                (0.3 * (j as f64 / (n - 1) as f64 - 0.5), 0.22 * (i as f64 / (n - 1) as f64 - 0.5));
            let z = 0.6 + 0.01 * (40.0 * x).sin() * (30.0 * y).cos() - 0.5 * (x * x + 2.0 * y * y);
            positions.push(Vector3::new(x, y, z));
        }
    }
    let mut triangles = Vec::with_capacity(2 * (n - 1) * (n - 1));
    for i in 0..n - 1 {
        for j in 0..n - 1 {
            let v = (i * n + j) as u32;
            let n = n as u32;
            triangles.push([v, v + 1, v + n + 1]);
            triangles.push([v, v + n + 1, v + n]);
        }
    }
    TriMesh { positions, triangles, ..Default::default() }
}

/// The same picture by casting one ray per pixel centre (flat Lambert shading, two-sided).
fn raycast(bvh: &Bvh, cam: &PinholeCamera, light: &Light, color: Rgb<u8>) -> RgbImage {
    let w = cam.width as usize;
    let l = light.direction_view.normalize();
    let mut img = RgbImage::new(cam.width, cam.height);
    let buf: &mut [u8] = &mut img;
    buf.par_chunks_mut(3 * w).enumerate().for_each(|(y, row)| {
        for x in 0..w {
            let d = Vector3::new((x as f64 - cam.cx) / cam.fx, (y as f64 - cam.cy) / cam.fy, 1.0)
                .normalize();
            let ray = Ray { origin: Vector3::zeros(), dir: d };
            if let Some(hit) = bvh.intersect(&ray, 1e-3, f64::INFINITY) {
                let [a, b, c] = bvh.triangle(hit.triangle);
                let mut n = (b - a).cross(&(c - a)).normalize();
                if n.dot(&d) > 0.0 {
                    n = -n;
                }
                let k = light.ambient + (1.0 - light.ambient) * n.dot(&l).max(0.0);
                for ch in 0..3 {
                    row[3 * x + ch] = (color.0[ch] as f64 * k).round() as u8;
                }
            }
        }
    });
    img
}

fn bench(c: &mut Criterion) {
    let mesh = bumpy(160);
    assert_eq!(mesh.triangles.len(), 50_562);
    let cam = PinholeCamera::ideal(640, 480, 800.0);
    let view = View::pinhole(&cam, Isometry3::identity());
    let light = Light::default();
    let color = Rgb([226, 218, 204]);
    let surf = Surface::Shaded { color, smoothing: 0 };
    let bvh = Bvh::new(&mesh);
    let mut g = c.benchmark_group("render_640x480_50k_triangles");
    g.sample_size(20);
    g.bench_function("rasterise", |b| {
        b.iter(|| render_mesh(black_box(&mesh), &view, &surf, &light, Rgb([0, 0, 0])).unwrap())
    });
    g.bench_function("rasterise_smooth", |b| {
        let s = Surface::Shaded { color, smoothing: 1 };
        b.iter(|| render_mesh(black_box(&mesh), &view, &s, &light, Rgb([0, 0, 0])).unwrap())
    });
    g.bench_function("raycast_bvh", |b| b.iter(|| raycast(black_box(&bvh), &cam, &light, color)));
    g.bench_function("shape_sheet_3x480x400", |b| {
        b.iter(|| shape_sheet(black_box(&mesh), "bench", &SheetOptions::default()).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

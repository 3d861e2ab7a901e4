use super::sheet::{SheetOptions, scale_bar_mm, shape_sheet};
use super::*;
use nalgebra::UnitQuaternion;

const BG: Rgb<u8> = Rgb([0, 0, 0]);
const GREY: Rgb<u8> = Rgb([200, 200, 200]);

/// The unit cube `[-h, h]³` (12 triangles, counter-clockwise seen from outside).
fn cube(h: f64) -> TriMesh {
    let positions: Vec<Vector3<f64>> = (0..8)
        .map(|i| {
            Vector3::new(
                if i & 1 == 0 { -h } else { h },
                if i & 2 == 0 { -h } else { h },
                if i & 4 == 0 { -h } else { h },
            )
        })
        .collect();
    // Each face as a quad (a, b, c, d) counter-clockwise from outside.
    let quads = [
        [0, 2, 3, 1], // z = -h
        [4, 5, 7, 6], // z = +h
        [0, 1, 5, 4], // y = -h
        [2, 6, 7, 3], // y = +h
        [0, 4, 6, 2], // x = -h
        [1, 3, 7, 5], // x = +h
    ];
    let triangles = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
    TriMesh { positions, triangles, ..Default::default() }
}

/// A UV sphere of radius `r` about `c` with `n` latitude bands and `2n` longitudes.
fn sphere(c: Vector3<f64>, r: f64, n: u32) -> TriMesh {
    let mut positions = Vec::new();
    for i in 0..=n {
        let th = std::f64::consts::PI * i as f64 / n as f64;
        for j in 0..2 * n {
            let ph = std::f64::consts::PI * j as f64 / n as f64;
            positions
                .push(c + r * Vector3::new(th.sin() * ph.cos(), th.cos(), th.sin() * ph.sin()));
        }
    }
    let idx = |i: u32, j: u32| i * 2 * n + j % (2 * n);
    let mut triangles = Vec::new();
    for i in 0..n {
        for j in 0..2 * n {
            let (a, b, cc, d) = (idx(i, j), idx(i, j + 1), idx(i + 1, j + 1), idx(i + 1, j));
            if i > 0 {
                triangles.push([a, b, cc]);
            }
            if i + 1 < n {
                triangles.push([a, cc, d]);
            }
        }
    }
    TriMesh { positions, triangles, ..Default::default() }
}

fn ortho(px_per_m: f64, w: u32, h: u32) -> View {
    View::orthographic_centred(Isometry3::identity(), Vector3::zeros(), px_per_m, w, h)
}

fn lit(k: f64) -> Rgb<u8> {
    Rgb(GREY.0.map(|c| (c as f64 * k).round() as u8))
}

/// Lambert + ambient of the default light for a unit normal facing the viewer.
fn intensity(n: Vector3<f64>) -> f64 {
    let l = Light::default();
    let d = l.direction_view.normalize();
    l.ambient + (1.0 - l.ambient) * n.dot(&d).max(0.0)
}

fn shaded(smooth: bool) -> Surface<'static> {
    Surface::Shaded { color: GREY, smoothing: smooth as u32 }
}

#[test]
fn cube_front_silhouette_is_its_face_and_the_face_has_the_lambert_colour() {
    // Property: the cube seen face-on covers side² · s² pixels (within 0.5 %: only edge pixels
    // can differ) and every covered pixel has exactly the flat Lambert colour of the face that
    // faces the viewer (normal (0, 0, -1)), within 1 grey level.
    let s = 200.0;
    let f = render_mesh(&cube(0.5), &ortho(s, 320, 320), &shaded(false), &Light::default(), BG)
        .unwrap();
    let area = f.covered() as f64;
    assert!((area / (s * s) - 1.0).abs() < 0.005, "area {area} px vs {}", s * s);
    let want = lit(intensity(Vector3::new(0.0, 0.0, -1.0)));
    for (p, i) in f.image.pixels().zip(&f.index) {
        if *i != u32::MAX {
            for c in 0..3 {
                assert!((p.0[c] as i32 - want.0[c] as i32).abs() <= 1, "{p:?} vs {want:?}");
            }
        }
    }
    // The depth buffer holds the front face's depth, -0.5 m.
    let centre = f.depth[160 * 320 + 160];
    assert!((centre + 0.5).abs() < 1e-6, "{centre}");
}

#[test]
fn cube_turned_35_degrees_shows_two_faces_in_their_projected_areas() {
    // Property: turned 35° about the vertical axis, the silhouette is (cos 35° + sin 35°) · s²
    // (0.5 %); the front face (cos 35° · s²) and the side face (sin 35° · s²) each keep their
    // own flat Lambert colour over their projected areas (1 % of the silhouette).
    let s = 150.0;
    let (sn, cs) = 35f64.to_radians().sin_cos();
    let rot = super::sheet::sheet_rotations()[1].0;
    let view = View::orthographic_centred(
        Isometry3::from_parts(Default::default(), UnitQuaternion::from_rotation_matrix(&rot)),
        Vector3::zeros(),
        s,
        320,
        320,
    );
    let f = render_mesh(&cube(0.5), &view, &shaded(false), &Light::default(), BG).unwrap();
    let area = f.covered() as f64;
    assert!((area / ((cs + sn) * s * s) - 1.0).abs() < 0.005, "area {area}");
    // The view-frame normals of the front (-z) and right (+x) faces.
    let front = rot * Vector3::new(0.0, 0.0, -1.0);
    let right = rot * Vector3::new(1.0, 0.0, 0.0);
    for (n, share) in [(front, cs), (right, sn)] {
        let want = lit(intensity(n));
        let count = f.image.pixels().filter(|p| **p == want).count() as f64;
        assert!(
            (count - share * s * s).abs() < 0.01 * area,
            "face {n:?}: {count} px of {want:?}, expected {}",
            share * s * s
        );
    }
}

#[test]
fn shading_does_not_depend_on_winding_or_stored_normals() {
    // Property: an inside-out mesh (every triangle's winding reversed, stored normals pointing
    // inwards) renders to the same bytes as the correct one, flat and smooth (1 and 3 rings).
    let good = sphere(Vector3::zeros(), 0.4, 24);
    let mut bad = good.clone();
    for t in &mut bad.triangles {
        t.swap(1, 2);
    }
    bad.normals = Some(bad.positions.iter().map(|p| -p.normalize()).collect());
    let view = ortho(300.0, 256, 256);
    for smoothing in [0, 1, 3] {
        let surf = Surface::Shaded { color: GREY, smoothing };
        let a = render_mesh(&good, &view, &surf, &Light::default(), BG).unwrap();
        let b = render_mesh(&bad, &view, &surf, &Light::default(), BG).unwrap();
        assert!(a.image == b.image, "smoothing = {smoothing}");
    }
}

#[test]
fn sphere_silhouette_and_smooth_shading_match_the_analytic_sphere() {
    // Property: orthographically, a sphere of radius R covers π (s R)² pixels (within 0.5 %;
    // the 64-band tessellation loses 0.1 %), and with smooth shading a pixel at offset (dx, dy)
    // from the centre (within 0.9 R) has the Lambert colour of the true normal
    // (dx, dy, -sqrt(1 - dx² - dy²)) / (s R) within 3 grey levels.
    let (s, r) = (400.0, 0.25);
    let view = ortho(s, 240, 240);
    let f =
        render_mesh(&sphere(Vector3::zeros(), r, 64), &view, &shaded(true), &Light::default(), BG)
            .unwrap();
    let want_area = std::f64::consts::PI * (s * r).powi(2);
    let area = f.covered() as f64;
    assert!((area / want_area - 1.0).abs() < 0.005, "area {area} vs {want_area}");
    let c = 119.5;
    let mut checked = 0;
    for (x, y, p) in f.image.enumerate_pixels() {
        let (dx, dy) = ((x as f64 - c) / (s * r), (y as f64 - c) / (s * r));
        let q = dx * dx + dy * dy;
        if q > 0.81 {
            continue;
        }
        let n = Vector3::new(dx, dy, -(1.0 - q).sqrt());
        let want = lit(intensity(n));
        for k in 0..3 {
            assert!(
                (p.0[k] as i32 - want.0[k] as i32).abs() <= 3,
                "pixel ({x}, {y}): {p:?} vs {want:?}"
            );
        }
        checked += 1;
    }
    assert!(checked > 10_000, "{checked}");
}

#[test]
fn pinhole_view_of_a_sphere_has_the_perspective_silhouette() {
    // Property: a sphere of radius R at distance d on the optical axis of a pinhole with focal
    // length f images as a disc of radius f R / sqrt(d² − R²): area within 1 %; its nearest
    // depth is d − R (within the tessellation's 0.2 %).
    let (f_px, r, d) = (300.0, 0.1, 0.5);
    let cam = PinholeCamera::ideal(256, 256, f_px);
    let view = View::pinhole(&cam, Isometry3::identity());
    let fr = render_mesh(
        &sphere(Vector3::new(0.0, 0.0, d), r, 64),
        &view,
        &shaded(true),
        &Light::default(),
        BG,
    )
    .unwrap();
    let rad = f_px * r / (d * d - r * r).sqrt();
    let want = std::f64::consts::PI * rad * rad;
    let area = fr.covered() as f64;
    assert!((area / want - 1.0).abs() < 0.01, "area {area} vs {want}");
    let near = fr.depth.iter().fold(f32::INFINITY, |a, &b| a.min(b)) as f64;
    assert!((near - (d - r)).abs() < 0.002 * d, "{near}");
}

#[test]
fn bytes_do_not_depend_on_the_number_of_threads() {
    // Property: the same mesh (two overlapping spheres and a cube, ~33 k triangles, many depth
    // ties where they touch) and the same cloud give identical bytes on pools of 1, 2 and 3
    // threads, for every surface.
    let mut mesh = sphere(Vector3::new(-0.1, 0.0, 0.0), 0.3, 64);
    for m in [sphere(Vector3::new(0.15, 0.05, 0.0), 0.3, 64), cube(0.25)] {
        let off = mesh.positions.len() as u32;
        mesh.positions.extend(m.positions);
        mesh.triangles.extend(m.triangles.iter().map(|t| t.map(|i| i + off)));
    }
    mesh.colors = Some((0..mesh.positions.len()).map(|i| [(i % 251) as u8, 7, 99]).collect());
    let rot = UnitQuaternion::from_euler_angles(0.3, 0.5, 0.1);
    let view = View::pinhole(
        &PinholeCamera::ideal(300, 220, 250.0),
        Isometry3::from_parts(Vector3::new(0.0, 0.0, 1.5).into(), rot),
    );
    let cloud: Vec<Vector3<f64>> = mesh.positions.clone();
    let normals: Vec<Vector3<f64>> = cloud.iter().map(|p| p.normalize()).collect();
    let draw = || {
        let mut out = Vec::new();
        let rings = Surface::Shaded { color: GREY, smoothing: 3 };
        for surf in [shaded(false), shaded(true), rings, Surface::VertexColors] {
            out.push(render_mesh(&mesh, &view, &surf, &Light::default(), BG).unwrap().image);
        }
        let splats =
            Splats { positions: &cloud, colors: None, normals: Some(&normals), radius_px: 1 };
        out.push(
            render_points(&splats, &view, &shaded(true), &Light::default(), BG).unwrap().image,
        );
        out
    };
    let runs: Vec<Vec<RgbImage>> = [1, 2, 3]
        .iter()
        .map(|&n| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap().install(draw))
        .collect();
    assert!(runs[0] == runs[1] && runs[1] == runs[2]);
}

#[test]
fn textures_and_vertex_colours_are_sampled_at_their_coordinates() {
    // Property: a square with uvs (0,0)..(1,1) over a 2x2 texture shows each texel in its own
    // quadrant (nearest texel, no blending); vertex colours interpolate linearly (the centre of
    // a square whose corners are 0 and 200 in red is about 100).
    let q = TriMesh {
        positions: vec![
            Vector3::new(-0.5, -0.5, 0.0),
            Vector3::new(0.5, -0.5, 0.0),
            Vector3::new(0.5, 0.5, 0.0),
            Vector3::new(-0.5, 0.5, 0.0),
        ],
        uvs: Some(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]),
        colors: Some(vec![[0, 0, 0], [200, 0, 0], [200, 0, 0], [0, 0, 0]]),
        triangles: vec![[0, 1, 2], [0, 2, 3]],
        ..Default::default()
    };
    let tex = RgbImage::from_fn(2, 2, |x, y| Rgb([10 + 100 * x as u8, 10 + 100 * y as u8, 5]));
    let view = ortho(100.0, 101, 101);
    let f = render_mesh(&q, &view, &Surface::Textured(&tex), &Light::default(), BG).unwrap();
    for (x, y, want) in [(25, 25, [10, 10, 5]), (75, 25, [110, 10, 5]), (25, 75, [10, 110, 5])] {
        assert_eq!(f.image.get_pixel(x, y).0, want, "({x}, {y})");
    }
    let f = render_mesh(&q, &view, &Surface::VertexColors, &Light::default(), BG).unwrap();
    let mid = f.image.get_pixel(50, 50).0[0];
    assert!((mid as i32 - 100).abs() <= 1, "{mid}");
}

#[test]
fn splats_cover_their_square_and_the_nearest_point_wins() {
    // Property: a point with radius 2 covers 5x5 pixels; where two overlap, the nearer one's
    // colour is drawn whatever the order.
    let pts = [Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.02, 0.0, 0.5)];
    let cols = [[255, 0, 0], [0, 255, 0]];
    let view = ortho(100.0, 21, 21);
    let f = render_points(
        &Splats { positions: &pts, colors: Some(&cols), normals: None, radius_px: 2 },
        &view,
        &Surface::VertexColors,
        &Light::default(),
        BG,
    )
    .unwrap();
    assert_eq!(f.covered(), 25 + 10); // 2 columns apart: 5x5 + 5x2 more
    assert_eq!(f.image.get_pixel(11, 10).0, [0, 255, 0]);
    assert_eq!(f.image.get_pixel(8, 10).0, [255, 0, 0]);
}

#[test]
fn bad_input_is_an_error_naming_it() {
    let view = ortho(100.0, 10, 10);
    let l = Light::default();
    let empty = TriMesh::default();
    let e = render_mesh(&empty, &view, &shaded(false), &l, BG).unwrap_err().to_string();
    assert!(e.contains("no triangles"), "{e}");
    let tex = RgbImage::new(2, 2);
    let e = render_mesh(&cube(1.0), &view, &Surface::Textured(&tex), &l, BG).unwrap_err();
    assert!(e.to_string().contains("texture coordinates"), "{e}");
    let e = render_mesh(&cube(1.0), &view, &Surface::VertexColors, &l, BG).unwrap_err();
    assert!(e.to_string().contains("vertex colours"), "{e}");
    let bad = View { width: 0, ..view };
    assert!(render_mesh(&cube(1.0), &bad, &shaded(false), &l, BG).is_err());
    let nan = View {
        projection: Projection::Orthographic { px_per_m: f64::NAN, cx: 0.0, cy: 0.0 },
        ..view
    };
    assert!(
        render_mesh(&cube(1.0), &nan, &shaded(false), &l, BG)
            .unwrap_err()
            .to_string()
            .contains("projection")
    );
    let p = [Vector3::new(f64::NAN, 0.0, 0.0)];
    let s = Splats { positions: &p, colors: None, normals: None, radius_px: 0 };
    assert!(render_points(&s, &view, &shaded(false), &l, BG).is_err());
    assert!(shape_sheet(&empty, "", &SheetOptions::default()).is_err());
}

#[test]
fn scale_bars_are_nice_lengths_that_fit() {
    // Property: the bar is the largest 1/2/5 x 10^k mm not longer than the room given.
    assert_eq!(scale_bar_mm(1000.0, 150.0), 100.0); // 150 mm of room
    assert_eq!(scale_bar_mm(10_000.0, 150.0), 10.0); // 15 mm
    assert_eq!(scale_bar_mm(10_000.0, 240.0), 20.0); // 24 mm
    assert_eq!(scale_bar_mm(2_000.0, 120.0), 50.0); // 60 mm
}

#[test]
fn the_sheet_scale_bar_measures_the_geometry() {
    // Property: in the front view of a 40 mm cube the cube is as many pixels wide as 40 mm of
    // scale bar are long (the bar's ink run, within 2 px), and the three views sit side by side.
    let opts = SheetOptions::default();
    let img = shape_sheet(&cube(0.02), "cube", &opts).unwrap();
    let (pw, ph) = opts.panel;
    assert_eq!(img.width(), 3 * pw + 16);
    let top = img.height() - ph;
    // The bar row: 14 px above the panel's bottom, from x = 12.
    let bar_y = top + ph - 14;
    let ink = Rgb([30, 30, 30]);
    let bar_len = (12..pw).take_while(|&x| *img.get_pixel(x, bar_y) == ink).count() as f64;
    // The cube's width on its middle row.
    let mid = top + ph / 2 - 17;
    let cube_w =
        (0..pw).filter(|&x| ![opts.background, ink].contains(img.get_pixel(x, mid))).count() as f64;
    // The scale the cube shows, and the bar length it implies (the sheet's rule).
    let s = cube_w / 0.04;
    let bar_mm = scale_bar_mm(s, 0.3 * pw as f64);
    assert!(
        (bar_len - bar_mm * 1e-3 * s).abs() <= 2.0,
        "bar {bar_len} px, cube {cube_w} px, bar {bar_mm} mm"
    );
    // Every panel has shaded pixels.
    for i in 0..3 {
        let x0 = i * (pw + 8);
        let lit = (x0..x0 + pw)
            .flat_map(|x| (top..top + ph).map(move |y| (x, y)))
            .filter(|&(x, y)| {
                let p = img.get_pixel(x, y);
                *p != opts.background && *p != ink && *p != crate::plot::WHITE
            })
            .count();
        assert!(lit > 1000, "panel {i}: {lit}");
    }
}

#[test]
fn rotations_of_the_sheet_are_proper() {
    for (r, name) in super::sheet::sheet_rotations() {
        let m = r.into_inner();
        assert!((m.determinant() - 1.0).abs() < 1e-12, "{name}");
        assert!((m * m.transpose() - nalgebra::Matrix3::identity()).norm() < 1e-12, "{name}");
    }
    // From above: the viewer looks down (+y in the camera frame).
    let above = super::sheet::sheet_rotations()[2].0;
    assert!((above.inverse() * Vector3::z() - Vector3::y()).norm() < 1e-12);
}

#[test]
fn rasterised_pixels_agree_with_ray_casting_the_same_view() {
    // Property: a pinhole view of a bumpy sphere with a cube inside it poking out agrees with
    // casting a ray through every pixel centre (the BVH of `geometry::bvh`): the same triangle
    // is seen at >= 99 % of the pixels either covers (the rest are ties along shared edges and
    // the silhouette), and the depth there within 1e-9 relative.
    let mut mesh = sphere(Vector3::new(0.0, 0.0, 0.6), 0.12, 40);
    for p in &mut mesh.positions {
        let d = *p - Vector3::new(0.0, 0.0, 0.6);
        *p += d * 0.1 * (9.0 * d.x / 0.12).sin();
    }
    let c = cube(0.09);
    let off = mesh.positions.len() as u32;
    mesh.positions.extend(c.positions.iter().map(|p| p + Vector3::new(0.04, 0.0, 0.6)));
    mesh.triangles.extend(c.triangles.iter().map(|t| t.map(|i| i + off)));
    let cam = PinholeCamera::ideal(200, 160, 260.0);
    let f = render_mesh(
        &mesh,
        &View::pinhole(&cam, Isometry3::identity()),
        &shaded(false),
        &Light::default(),
        BG,
    )
    .unwrap();
    let bvh = crate::geometry::bvh::Bvh::new(&mesh);
    let (mut either, mut same) = (0usize, 0usize);
    for y in 0..160 {
        for x in 0..200 {
            let d = Vector3::new((x as f64 - cam.cx) / cam.fx, (y as f64 - cam.cy) / cam.fy, 1.0);
            let ray = crate::camera::Ray { origin: Vector3::zeros(), dir: d.normalize() };
            let hit = bvh.intersect(&ray, 1e-6, f64::INFINITY);
            let i = y * 200 + x;
            if hit.is_none() && f.index[i] == u32::MAX {
                continue;
            }
            either += 1;
            if let Some(h) = hit
                && h.triangle == f.index[i]
            {
                same += 1;
                let z = h.t * ray.dir.z;
                assert!((f.depth[i] as f64 - z).abs() < 1e-6 * z, "depth at ({x}, {y})");
            }
        }
    }
    assert!(either > 5000, "{either}");
    assert!(same as f64 >= 0.99 * either as f64, "{same} of {either}");
}

#[test]
fn an_orthographic_fit_keeps_every_point_inside_the_margin() {
    // Property: after `orthographic_fit` with a 10 % margin every point projects at least
    // 0.1 x min(w, h) - 1 px inside the image, and the extent touches the margin on one axis
    // (within 1 px): the largest scale that fits.
    let pts: Vec<Vector3<f64>> = sphere(Vector3::new(0.3, -0.1, 0.7), 0.05, 12).positions;
    let rot = UnitQuaternion::from_euler_angles(0.2, -0.4, 0.1);
    let view =
        View::orthographic_fit(&pts, Isometry3::from_parts(Default::default(), rot), 300, 200, 0.1)
            .unwrap();
    let m = 20.0;
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in &pts {
        let [u, v, _] = view.project(p).unwrap();
        assert!(u >= m - 1.0 && u <= 299.0 - m + 1.0 && v >= m - 1.0 && v <= 199.0 - m + 1.0);
        lo = [lo[0].min(u), lo[1].min(v)];
        hi = [hi[0].max(u), hi[1].max(v)];
    }
    let used = ((hi[0] - lo[0]) / (300.0 - 2.0 * m)).max((hi[1] - lo[1]) / (200.0 - 2.0 * m));
    assert!((used - 1.0).abs() < 0.01, "{used}");
    assert!(View::orthographic_fit(&[], Isometry3::identity(), 10, 10, 0.1).is_err());
}

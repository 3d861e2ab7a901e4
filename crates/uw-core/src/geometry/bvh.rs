//! Ray casting against triangle meshes through a bounding-volume hierarchy (axis-aligned boxes,
//! median split on the longest axis of the centroids, leaves of at most 4 triangles) and
//! against spheres; exact closest-point queries on the same hierarchy (for ICP in `uw-eval`).

use crate::camera::Ray;
use crate::mesh::TriMesh;
use nalgebra::Vector3;

/// The nearest intersection of a ray with a mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Ray parameter (metres along the unit direction).
    pub t: f64,
    /// Triangle index in the source mesh.
    pub triangle: u32,
    /// Barycentric coordinates `(u, v)` of the hit: `p = (1−u−v) a + u b + v c`.
    pub uv: (f64, f64),
}

/// The closest point of a mesh to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closest {
    /// The closest point on the surface.
    pub point: Vector3<f64>,
    /// Squared distance from the query to [`Self::point`], m².
    pub dist2: f64,
    /// Triangle index in the source mesh.
    pub triangle: u32,
}

#[derive(Debug, Clone, Copy)]
struct Node {
    lo: Vector3<f64>,
    hi: Vector3<f64>,
    /// Leaf: first triangle in `order` and count; inner: left child index (right = left + 1)
    /// and `count == 0`.
    start: u32,
    count: u32,
}

/// A bounding-volume hierarchy over the triangles of a mesh.
#[derive(Debug, Clone)]
pub struct Bvh {
    nodes: Vec<Node>,
    order: Vec<u32>,
    tris: Vec<[Vector3<f64>; 3]>,
    /// `tris` permuted by `order`, so a leaf's triangles are contiguous in memory.
    packed: Vec<[Vector3<f64>; 3]>,
}

impl Bvh {
    /// Builds the hierarchy (`O(n log² n)`).
    pub fn new(mesh: &TriMesh) -> Self {
        let tris: Vec<[Vector3<f64>; 3]> = mesh
            .triangles
            .iter()
            .map(|t| {
                [
                    mesh.positions[t[0] as usize],
                    mesh.positions[t[1] as usize],
                    mesh.positions[t[2] as usize],
                ]
            })
            .collect();
        let centroids: Vec<Vector3<f64>> =
            tris.iter().map(|t| (t[0] + t[1] + t[2]) / 3.0).collect();
        let mut order: Vec<u32> = (0..tris.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * tris.len().max(1));
        nodes.push(Node { lo: Vector3::zeros(), hi: Vector3::zeros(), start: 0, count: 0 });
        let mut stack = vec![(0usize, 0usize, tris.len())];
        while let Some((ni, s, e)) = stack.pop() {
            let (mut lo, mut hi) =
                (Vector3::repeat(f64::INFINITY), Vector3::repeat(f64::NEG_INFINITY));
            let (mut clo, mut chi) = (lo, hi);
            for &k in &order[s..e] {
                for v in &tris[k as usize] {
                    lo = lo.inf(v);
                    hi = hi.sup(v);
                }
                clo = clo.inf(&centroids[k as usize]);
                chi = chi.sup(&centroids[k as usize]);
            }
            nodes[ni].lo = lo;
            nodes[ni].hi = hi;
            if e - s <= 4 {
                nodes[ni].start = s as u32;
                nodes[ni].count = (e - s) as u32;
                continue;
            }
            let axis = (chi - clo).imax();
            let mid = (s + e) / 2;
            order[s..e].select_nth_unstable_by(mid - s, |a, b| {
                centroids[*a as usize][axis].total_cmp(&centroids[*b as usize][axis])
            });
            let left = nodes.len();
            nodes.push(Node { lo, hi, start: 0, count: 0 });
            nodes.push(Node { lo, hi, start: 0, count: 0 });
            nodes[ni].start = left as u32;
            nodes[ni].count = 0;
            stack.push((left, s, mid));
            stack.push((left + 1, mid, e));
        }
        let packed = order.iter().map(|&k| tris[k as usize]).collect();
        Bvh { nodes, order, tris, packed }
    }

    /// The nearest hit with `t_min < t < t_max`, if any (both triangle sides count).
    pub fn intersect(&self, ray: &Ray, t_min: f64, t_max: f64) -> Option<Hit> {
        if self.tris.is_empty() {
            return None;
        }
        let inv = Vector3::new(1.0 / ray.dir.x, 1.0 / ray.dir.y, 1.0 / ray.dir.z);
        let mut best: Option<Hit> = None;
        let mut t_best = t_max;
        let mut stack = [0u32; 64];
        let mut sp = 1;
        while sp > 0 {
            sp -= 1;
            let node = &self.nodes[stack[sp] as usize];
            if !slab(&node.lo, &node.hi, &ray.origin, &inv, t_min, t_best) {
                continue;
            }
            if node.count > 0 {
                for &k in &self.order[node.start as usize..(node.start + node.count) as usize] {
                    if let Some((t, u, v)) =
                        triangle_hit(&self.tris[k as usize], ray, t_min, t_best)
                    {
                        t_best = t;
                        best = Some(Hit { t, triangle: k, uv: (u, v) });
                    }
                }
            } else if sp + 2 <= stack.len() {
                stack[sp] = node.start;
                stack[sp + 1] = node.start + 1;
                sp += 2;
            }
        }
        best
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.tris.len()
    }

    /// Whether the hierarchy holds no triangles.
    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }

    /// Vertices of triangle `k` (source mesh order).
    pub fn triangle(&self, k: u32) -> &[Vector3<f64>; 3] {
        &self.tris[k as usize]
    }

    /// The exact closest point of the mesh surface to `q` within distance `max_dist` (inclusive),
    /// if any. `hint` (a triangle index, e.g. the answer for this point in the previous ICP
    /// iteration) only speeds the search up: its distance is the first bound, so boxes farther
    /// away are never opened. Ties between triangles go to the first one found.
    ///
    /// Branch and bound: nodes are visited nearer box first and skipped when the squared distance
    /// from `q` to their box is not below the best squared distance found so far.
    pub fn closest_point(
        &self,
        q: &Vector3<f64>,
        max_dist: f64,
        hint: Option<u32>,
    ) -> Option<Closest> {
        if self.tris.is_empty() || max_dist.is_nan() || max_dist < 0.0 {
            return None;
        }
        let mut bound = max_dist * max_dist;
        let mut best: Option<Closest> = None;
        if let Some(k) = hint.filter(|&k| (k as usize) < self.tris.len()) {
            let p = closest_on_triangle(q, &self.tris[k as usize]);
            let d2 = (p - q).norm_squared();
            if d2 <= bound {
                bound = d2;
                best = Some(Closest { point: p, dist2: d2, triangle: k });
            }
        }
        let mut stack = [(0u32, 0.0f64); 64];
        stack[0] = (0, box_dist2(&self.nodes[0], q));
        let mut sp = 1;
        while sp > 0 {
            sp -= 1;
            let (ni, nd2) = stack[sp];
            // `best.is_none()` keeps the inclusive bound `max_dist` until a first candidate.
            if nd2 > bound || (best.is_some() && nd2 >= bound) {
                continue;
            }
            let node = &self.nodes[ni as usize];
            if node.count > 0 {
                for j in node.start as usize..(node.start + node.count) as usize {
                    let p = closest_on_triangle(q, &self.packed[j]);
                    let d2 = (p - q).norm_squared();
                    if d2 < bound || (best.is_none() && d2 <= bound) {
                        bound = d2;
                        best = Some(Closest { point: p, dist2: d2, triangle: self.order[j] });
                    }
                }
            } else if sp + 2 <= stack.len() {
                let (a, b) = (node.start, node.start + 1);
                let (da, db) =
                    (box_dist2(&self.nodes[a as usize], q), box_dist2(&self.nodes[b as usize], q));
                // Far child below the near one, so the near one is popped first.
                let (near, far) = if da <= db { ((a, da), (b, db)) } else { ((b, db), (a, da)) };
                stack[sp] = far;
                stack[sp + 1] = near;
                sp += 2;
            }
        }
        best
    }
}

/// Squared distance from `q` to a node's box (0 inside).
#[inline]
fn box_dist2(node: &Node, q: &Vector3<f64>) -> f64 {
    let mut d2 = 0.0;
    for i in 0..3 {
        let d = (node.lo[i] - q[i]).max(q[i] - node.hi[i]).max(0.0);
        d2 += d * d;
    }
    d2
}

/// Closest point of triangle `t` to `p` (Ericson, *Real-Time Collision Detection*, 5.1.5: find
/// the Voronoi region of `p` among the vertices, edges and face from barycentric dot products).
/// Degenerate (zero-area) triangles give the closest point of their edges.
pub fn closest_on_triangle(p: &Vector3<f64>, t: &[Vector3<f64>; 3]) -> Vector3<f64> {
    let [a, b, c] = t;
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = va + vb + vc;
    if denom.abs() < f64::MIN_POSITIVE {
        // Zero area with p "inside": every edge is the triangle; take the nearest of the three.
        return [(*a, *b), (*b, *c), (*c, *a)]
            .into_iter()
            .map(|(u, v)| closest_on_segment(p, &u, &v))
            .min_by(|x, y| (x - p).norm_squared().total_cmp(&(y - p).norm_squared()))
            .unwrap_or(*a);
    }
    a + ab * (vb / denom) + ac * (vc / denom)
}

fn closest_on_segment(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> Vector3<f64> {
    let ab = b - a;
    let l2 = ab.norm_squared();
    if l2 == 0.0 {
        return *a;
    }
    a + ab * ((p - a).dot(&ab) / l2).clamp(0.0, 1.0)
}

#[inline]
fn slab(
    lo: &Vector3<f64>,
    hi: &Vector3<f64>,
    o: &Vector3<f64>,
    inv: &Vector3<f64>,
    t0: f64,
    t1: f64,
) -> bool {
    let (mut a, mut b) = (t0, t1);
    for i in 0..3 {
        let (mut n, mut f) = ((lo[i] - o[i]) * inv[i], (hi[i] - o[i]) * inv[i]);
        if n > f {
            std::mem::swap(&mut n, &mut f);
        }
        // NaN (0 · inf for a ray in a box face plane) leaves the interval unchanged.
        if n > a {
            a = n;
        }
        if f < b {
            b = f;
        }
        if a > b {
            return false;
        }
    }
    true
}

/// Möller–Trumbore ray/triangle intersection: `(t, u, v)`.
#[inline]
fn triangle_hit(
    t: &[Vector3<f64>; 3],
    ray: &Ray,
    t_min: f64,
    t_max: f64,
) -> Option<(f64, f64, f64)> {
    let e1 = t[1] - t[0];
    let e2 = t[2] - t[0];
    let p = ray.dir.cross(&e2);
    let det = e1.dot(&p);
    if det.abs() < 1e-18 {
        return None;
    }
    let inv = 1.0 / det;
    let s = ray.origin - t[0];
    let u = s.dot(&p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(&e1);
    let v = ray.dir.dot(&q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let tt = e2.dot(&q) * inv;
    (tt > t_min && tt < t_max).then_some((tt, u, v))
}

/// Nearest intersection `t > t_min` of a ray with a sphere, if any.
pub fn sphere_hit(ray: &Ray, centre: &Vector3<f64>, radius: f64, t_min: f64) -> Option<f64> {
    let oc = ray.origin - centre;
    let b = oc.dot(&ray.dir);
    let c = oc.norm_squared() - radius * radius;
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    let s = disc.sqrt();
    [-b - s, -b + s].into_iter().find(|&t| t > t_min)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn bvh_agrees_with_brute_force() {
        // Property: on a random triangle soup the BVH returns the same nearest hit as testing
        // every triangle (t within 1e-12, same triangle).
        let mut rng = Rng::new(11);
        let mut mesh = TriMesh::default();
        for i in 0..300u32 {
            let c = Vector3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(2.0, 4.0));
            for _ in 0..3 {
                mesh.positions.push(
                    c + Vector3::new(
                        rng.range(-0.2, 0.2),
                        rng.range(-0.2, 0.2),
                        rng.range(-0.2, 0.2),
                    ),
                );
            }
            mesh.triangles.push([3 * i, 3 * i + 1, 3 * i + 2]);
        }
        let bvh = Bvh::new(&mesh);
        let mut hits = 0;
        for _ in 0..500 {
            let dir = Vector3::new(rng.range(-0.4, 0.4), rng.range(-0.4, 0.4), 1.0).normalize();
            let ray = Ray { origin: Vector3::zeros(), dir };
            let got = bvh.intersect(&ray, 0.0, f64::INFINITY);
            let mut want: Option<(f64, u32)> = None;
            for (k, t) in bvh.tris.iter().enumerate() {
                if let Some((tt, _, _)) =
                    triangle_hit(t, &ray, 0.0, want.map_or(f64::INFINITY, |w| w.0))
                {
                    want = Some((tt, k as u32));
                }
            }
            assert_eq!(got.map(|h| h.triangle), want.map(|w| w.1));
            if let (Some(g), Some(w)) = (got, want) {
                assert!((g.t - w.0).abs() < 1e-12);
                hits += 1;
            }
        }
        assert!(hits > 100, "only {hits} rays hit");
    }

    #[test]
    fn closest_point_agrees_with_brute_force() {
        // Property: on a random triangle soup the BVH closest point equals the minimum over all
        // triangles (distance within 1e-15 m²), with and without a (wrong) hint, and the radius
        // bound is honoured.
        let mut rng = Rng::new(12);
        let mut mesh = TriMesh::default();
        for i in 0..300u32 {
            let c = Vector3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
            for _ in 0..3 {
                mesh.positions.push(
                    c + Vector3::new(
                        rng.range(-0.2, 0.2),
                        rng.range(-0.2, 0.2),
                        rng.range(-0.2, 0.2),
                    ),
                );
            }
            mesh.triangles.push([3 * i, 3 * i + 1, 3 * i + 2]);
        }
        let bvh = Bvh::new(&mesh);
        for j in 0..300 {
            let q = Vector3::new(rng.range(-1.5, 1.5), rng.range(-1.5, 1.5), rng.range(-1.5, 1.5));
            let want = bvh
                .tris
                .iter()
                .map(|t| (closest_on_triangle(&q, t) - q).norm_squared())
                .fold(f64::INFINITY, f64::min);
            for hint in [None, Some(j as u32 % 300)] {
                let got = bvh.closest_point(&q, f64::INFINITY, hint).unwrap();
                assert!((got.dist2 - want).abs() < 1e-15, "{} vs {want}", got.dist2);
                assert!(((got.point - q).norm_squared() - got.dist2).abs() < 1e-15);
                let tri_d2 =
                    (closest_on_triangle(&q, &bvh.tris[got.triangle as usize]) - q).norm_squared();
                assert!((tri_d2 - got.dist2).abs() < 1e-15);
            }
            let r = want.sqrt();
            assert!(bvh.closest_point(&q, r * 0.999, None).is_none());
            assert!(bvh.closest_point(&q, r * 1.001, Some(0)).is_some());
        }
    }

    #[test]
    fn closest_on_triangle_regions() {
        // Property: exact answers (1e-15) in the face, edge and vertex Voronoi regions and for
        // a zero-area triangle.
        let t =
            [Vector3::new(0.0, 0.0, 0.0), Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0)];
        let cases = [
            (Vector3::new(0.2, 0.3, 0.7), Vector3::new(0.2, 0.3, 0.0)),
            (Vector3::new(0.5, -1.0, 0.3), Vector3::new(0.5, 0.0, 0.0)),
            (Vector3::new(-1.0, 0.5, 0.0), Vector3::new(0.0, 0.5, 0.0)),
            (Vector3::new(1.0, 1.0, 2.0), Vector3::new(0.5, 0.5, 0.0)),
            (Vector3::new(-1.0, -1.0, 1.0), Vector3::new(0.0, 0.0, 0.0)),
            (Vector3::new(3.0, -0.5, 0.0), Vector3::new(1.0, 0.0, 0.0)),
            (Vector3::new(-0.5, 3.0, 0.0), Vector3::new(0.0, 1.0, 0.0)),
        ];
        for (p, want) in cases {
            assert!((closest_on_triangle(&p, &t) - want).norm() < 1e-15, "{p:?}");
        }
        let flat = [Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0), Vector3::new(2.0, 0.0, 0.0)];
        let got = closest_on_triangle(&Vector3::new(0.5, 1.0, 0.0), &flat);
        assert!((got - Vector3::new(0.5, 0.0, 0.0)).norm() < 1e-15);
    }

    #[test]
    fn sphere_hit_is_on_the_surface() {
        // Property: the returned point lies on the sphere (1e-12) and the ray from inside exits.
        let ray = Ray { origin: Vector3::zeros(), dir: Vector3::new(0.1, 0.0, 1.0).normalize() };
        let c = Vector3::new(0.05, 0.01, 1.0);
        let t = sphere_hit(&ray, &c, 0.1, 0.0).unwrap();
        assert!(((ray.at(t) - c).norm() - 0.1).abs() < 1e-12);
        let inside = Ray { origin: c, dir: Vector3::z() };
        assert!((sphere_hit(&inside, &c, 0.1, 0.0).unwrap() - 0.1).abs() < 1e-12);
    }
}

//! A small static 3-D k-d tree (median split on the axis of largest spread, stored implicitly in
//! one permuted index array) for k-nearest-neighbour and radius queries.
//!
//! Written here instead of pulling in a crate (`kiddo` is the usual pick): the outlier filters
//! and normal estimation need only "k nearest" and "count within r" on a few hundred thousand
//! points, which fits in ~150 lines, builds in O(n log n) and adds nothing to the dependency tree.

use nalgebra::Vector3;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// A k-d tree over borrowed points. Node `mid` of a range `[lo, hi)` is `order[(lo + hi) / 2]`;
/// its left subtree is `[lo, mid)`, its right `[mid + 1, hi)`.
#[derive(Debug)]
pub struct KdTree<'a> {
    points: &'a [Vector3<f64>],
    order: Vec<u32>,
    split_axis: Vec<u8>,
}

/// One neighbour found by a query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    /// Index into the point slice the tree was built on.
    pub index: usize,
    /// Squared Euclidean distance to the query point.
    pub dist2: f64,
}

#[derive(PartialEq)]
struct HeapItem(f64, u32);
impl Eq for HeapItem {}
impl PartialOrd for HeapItem {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for HeapItem {
    fn cmp(&self, other: &Self) -> Ordering {
        self.0.total_cmp(&other.0).then(self.1.cmp(&other.1))
    }
}

impl<'a> KdTree<'a> {
    /// Builds the tree. Points must be finite (non-finite ones are never returned as neighbours
    /// of finite queries, but they make the split order arbitrary).
    pub fn new(points: &'a [Vector3<f64>]) -> Self {
        assert!(points.len() < u32::MAX as usize, "k-d tree: more than 2^32 points");
        let mut order: Vec<u32> = (0..points.len() as u32).collect();
        let mut split_axis = vec![0u8; points.len()];
        build(points, &mut order, &mut split_axis);
        KdTree { points, order, split_axis }
    }

    /// Number of points in the tree.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the tree holds no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The `k` points nearest to `q` (the query point itself included if it is in the tree),
    /// nearest first.
    pub fn knn(&self, q: &Vector3<f64>, k: usize) -> Vec<Neighbour> {
        if k == 0 || self.points.is_empty() {
            return Vec::new();
        }
        let mut heap = BinaryHeap::with_capacity(k + 1);
        self.knn_rec(q, k, 0, self.order.len(), &mut heap);
        let mut out: Vec<Neighbour> = heap
            .into_iter()
            .map(|HeapItem(d2, i)| Neighbour { index: i as usize, dist2: d2 })
            .collect();
        out.sort_by(|a, b| a.dist2.total_cmp(&b.dist2).then(a.index.cmp(&b.index)));
        out
    }

    fn knn_rec(
        &self,
        q: &Vector3<f64>,
        k: usize,
        lo: usize,
        hi: usize,
        heap: &mut BinaryHeap<HeapItem>,
    ) {
        if lo >= hi {
            return;
        }
        let mid = (lo + hi) / 2;
        let idx = self.order[mid];
        let p = &self.points[idx as usize];
        let d2 = (p - q).norm_squared();
        if heap.len() < k {
            heap.push(HeapItem(d2, idx));
        } else if d2 < heap.peek().map_or(f64::INFINITY, |t| t.0) {
            heap.pop();
            heap.push(HeapItem(d2, idx));
        }
        let axis = self.split_axis[mid] as usize;
        let diff = q[axis] - p[axis];
        let (near, far) =
            if diff < 0.0 { ((lo, mid), (mid + 1, hi)) } else { ((mid + 1, hi), (lo, mid)) };
        self.knn_rec(q, k, near.0, near.1, heap);
        if heap.len() < k || diff * diff < heap.peek().map_or(f64::INFINITY, |t| t.0) {
            self.knn_rec(q, k, far.0, far.1, heap);
        }
    }

    /// Indices of all points within distance `r` of `q` (inclusive), in no particular order.
    pub fn within_radius(&self, q: &Vector3<f64>, r: f64) -> Vec<usize> {
        let mut out = Vec::new();
        self.radius_rec(q, r * r, 0, self.order.len(), &mut |i| out.push(i));
        out
    }

    /// Number of points within distance `r` of `q` (inclusive).
    pub fn count_within_radius(&self, q: &Vector3<f64>, r: f64) -> usize {
        let mut n = 0;
        self.radius_rec(q, r * r, 0, self.order.len(), &mut |_| n += 1);
        n
    }

    fn radius_rec(
        &self,
        q: &Vector3<f64>,
        r2: f64,
        lo: usize,
        hi: usize,
        f: &mut dyn FnMut(usize),
    ) {
        if lo >= hi {
            return;
        }
        let mid = (lo + hi) / 2;
        let idx = self.order[mid] as usize;
        let p = &self.points[idx];
        if (p - q).norm_squared() <= r2 {
            f(idx);
        }
        let axis = self.split_axis[mid] as usize;
        let diff = q[axis] - p[axis];
        if diff <= 0.0 || diff * diff <= r2 {
            self.radius_rec(q, r2, lo, mid, f);
        }
        if diff >= 0.0 || diff * diff <= r2 {
            self.radius_rec(q, r2, mid + 1, hi, f);
        }
    }
}

fn build(points: &[Vector3<f64>], order: &mut [u32], split_axis: &mut [u8]) {
    if order.len() <= 1 {
        return;
    }
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for &i in order.iter() {
        let p = &points[i as usize];
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let spread = hi - lo;
    let axis = if spread.x >= spread.y && spread.x >= spread.z {
        0
    } else if spread.y >= spread.z {
        1
    } else {
        2
    };
    let mid = order.len() / 2;
    order.select_nth_unstable_by(mid, |&a, &b| {
        points[a as usize][axis].total_cmp(&points[b as usize][axis])
    });
    split_axis[mid] = axis as u8;
    let (left, rest) = order.split_at_mut(mid);
    let (left_ax, rest_ax) = split_axis.split_at_mut(mid);
    build(points, left, left_ax);
    build(points, &mut rest[1..], &mut rest_ax[1..]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn random_points(n: usize, seed: u64) -> Vec<Vector3<f64>> {
        let mut rng = Rng::new(seed);
        (0..n)
            .map(|_| Vector3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(0.0, 0.2)))
            .collect()
    }

    /// kNN equals brute force exactly (same indices, same distances) on 2000 random points.
    #[test]
    fn knn_matches_brute_force() {
        let pts = random_points(2000, 1);
        let tree = KdTree::new(&pts);
        let queries = random_points(50, 2);
        for q in queries.iter().chain(pts.iter().take(20)) {
            let got = tree.knn(q, 7);
            let mut all: Vec<(f64, usize)> =
                pts.iter().enumerate().map(|(i, p)| ((p - q).norm_squared(), i)).collect();
            all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            assert_eq!(got.len(), 7);
            for (g, e) in got.iter().zip(&all) {
                assert_eq!(g.dist2, e.0);
                assert_eq!(g.index, e.1);
            }
        }
    }

    /// Radius search returns exactly the brute-force set.
    #[test]
    fn radius_matches_brute_force() {
        let pts = random_points(2000, 3);
        let tree = KdTree::new(&pts);
        for q in random_points(30, 4) {
            let mut got = tree.within_radius(&q, 0.15);
            got.sort();
            let expect: Vec<usize> =
                (0..pts.len()).filter(|&i| (pts[i] - q).norm() <= 0.15).collect();
            assert_eq!(got, expect);
            assert_eq!(tree.count_within_radius(&q, 0.15), expect.len());
        }
    }

    /// Degenerate inputs: empty tree, k larger than the set, duplicated points.
    #[test]
    fn degenerate_inputs() {
        let empty: Vec<Vector3<f64>> = Vec::new();
        assert!(KdTree::new(&empty).knn(&Vector3::zeros(), 3).is_empty());
        let dup = vec![Vector3::new(1.0, 2.0, 3.0); 10];
        let t = KdTree::new(&dup);
        assert_eq!(t.knn(&Vector3::zeros(), 20).len(), 10);
        assert_eq!(t.count_within_radius(&Vector3::new(1.0, 2.0, 3.0), 0.0), 10);
    }
}

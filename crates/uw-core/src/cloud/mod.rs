//! Point clouds: positions with optional colours, normals and per-point confidence; statistical
//! and radius outlier removal; normals by local PCA. Neighbour queries use the small k-d tree in
//! [`kdtree`]; clouds from an image grid (a disparity map) can use the image neighbours instead,
//! with [`organised`].

pub mod kdtree;
pub mod organised;

use crate::error::{Error, Result};
use kdtree::KdTree;
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// A point cloud. Positions are `f64` metres in the frame the producer documents (for clouds
/// from [`crate::triangulate`]: the left raw camera frame unless asked otherwise). Every present
/// attribute has one entry per point.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// Positions, metres.
    pub positions: Vec<Vector3<f64>>,
    /// 8-bit sRGB colours.
    pub colors: Option<Vec<[u8; 3]>>,
    /// Unit normals.
    pub normals: Option<Vec<Vector3<f64>>>,
    /// Per-point confidence in `[0, 1]` (for stereo: the matcher's confidence).
    pub confidence: Option<Vec<f32>>,
}

impl PointCloud {
    /// A cloud of bare positions.
    pub fn from_positions(positions: Vec<Vector3<f64>>) -> Self {
        PointCloud { positions, ..Default::default() }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Checks that every attribute has one entry per point and all positions are finite.
    pub fn validate(&self) -> Result<()> {
        let n = self.positions.len();
        let check = |name: &str, len: Option<usize>| match len {
            Some(m) if m != n => {
                Err(Error::Mismatch(format!("point cloud has {n} positions but {m} {name}")))
            }
            _ => Ok(()),
        };
        check("colours", self.colors.as_ref().map(Vec::len))?;
        check("normals", self.normals.as_ref().map(Vec::len))?;
        check("confidences", self.confidence.as_ref().map(Vec::len))?;
        if let Some(i) = self.positions.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(Error::invalid(
                "positions",
                format!("point {i} is not finite ({:?})", self.positions[i]),
            ));
        }
        Ok(())
    }

    /// The sub-cloud of the points at `indices` (in that order), with all attributes.
    pub fn select(&self, indices: &[usize]) -> PointCloud {
        fn pick<T: Copy>(v: &Option<Vec<T>>, idx: &[usize]) -> Option<Vec<T>> {
            v.as_ref().map(|v| idx.iter().map(|&i| v[i]).collect())
        }
        PointCloud {
            positions: indices.iter().map(|&i| self.positions[i]).collect(),
            colors: pick(&self.colors, indices),
            normals: pick(&self.normals, indices),
            confidence: pick(&self.confidence, indices),
        }
    }

    /// Axis-aligned bounds `(min, max)`; `None` for an empty cloud.
    pub fn bounds(&self) -> Option<(Vector3<f64>, Vector3<f64>)> {
        let first = *self.positions.first()?;
        Some(self.positions.iter().fold((first, first), |(lo, hi), p| (lo.inf(p), hi.sup(p))))
    }
}

/// Statistical outlier removal (as PCL's `StatisticalOutlierRemoval`): for each point the mean
/// distance `m_i` to its `k` nearest neighbours (itself excluded); with `μ`, `σ` the mean and
/// standard deviation of all `m_i`, a point is kept when `m_i ≤ μ + std_ratio·σ`.
///
/// Returns the indices of the kept points, ascending.
pub fn statistical_outlier_indices(
    positions: &[Vector3<f64>],
    k: usize,
    std_ratio: f64,
) -> Result<Vec<usize>> {
    if k == 0 {
        return Err(Error::invalid("k", "must be at least 1 neighbour"));
    }
    if !std_ratio.is_finite() {
        return Err(Error::invalid("std_ratio", format!("must be finite, got {std_ratio}")));
    }
    let n = positions.len();
    if n <= k {
        return Err(Error::invalid(
            "k",
            format!("{k} neighbours need a cloud of more than {k} points, got {n}"),
        ));
    }
    let tree = KdTree::new(positions);
    let mean_dist: Vec<f64> = crate::par::par_map(positions, |p| {
        let nb = tree.knn(p, k + 1);
        // The nearest is the point itself (distance 0) unless duplicates tie with it; either
        // way dropping the first leaves k neighbours at the right distances.
        nb[1..].iter().map(|x| x.dist2.sqrt()).sum::<f64>() / k as f64
    });
    Ok(keep_within_mean_plus_std(&mean_dist, std_ratio))
}

/// The rule of statistical outlier removal, shared by the k-d tree and the organised versions:
/// with `μ`, `σ` the mean and standard deviation of the finite `mean_dist`, the indices `i` with
/// `mean_dist[i] ≤ μ + std_ratio·σ`, ascending (an infinite entry, a point without neighbours,
/// is never kept; none finite: nothing kept).
fn keep_within_mean_plus_std(mean_dist: &[f64], std_ratio: f64) -> Vec<usize> {
    let finite: Vec<f64> = mean_dist.iter().copied().filter(|m| m.is_finite()).collect();
    if finite.is_empty() {
        return Vec::new();
    }
    let mu = finite.iter().sum::<f64>() / finite.len() as f64;
    let var = finite.iter().map(|m| (m - mu).powi(2)).sum::<f64>() / finite.len() as f64;
    let limit = mu + std_ratio * var.sqrt();
    (0..mean_dist.len()).filter(|&i| mean_dist[i] <= limit).collect()
}

/// Radius outlier removal: a point is kept when at least `min_neighbours` other points lie
/// within `radius_m` of it. Returns the kept indices, ascending.
pub fn radius_outlier_indices(
    positions: &[Vector3<f64>],
    radius_m: f64,
    min_neighbours: usize,
) -> Result<Vec<usize>> {
    crate::error::ensure_positive("radius_m", radius_m)?;
    let tree = KdTree::new(positions);
    Ok((0..positions.len())
        .filter(|&i| tree.count_within_radius(&positions[i], radius_m) > min_neighbours)
        .collect())
}

impl PointCloud {
    /// [`statistical_outlier_indices`] applied: the cloud without its outliers.
    pub fn remove_statistical_outliers(&self, k: usize, std_ratio: f64) -> Result<PointCloud> {
        Ok(self.select(&statistical_outlier_indices(&self.positions, k, std_ratio)?))
    }

    /// [`radius_outlier_indices`] applied: the cloud without its outliers.
    pub fn remove_radius_outliers(
        &self,
        radius_m: f64,
        min_neighbours: usize,
    ) -> Result<PointCloud> {
        Ok(self.select(&radius_outlier_indices(&self.positions, radius_m, min_neighbours)?))
    }

    /// Sets [`Self::normals`] with [`estimate_normals`].
    pub fn estimate_normals(&mut self, k: usize, viewpoint: &Vector3<f64>) -> Result<()> {
        self.normals = Some(estimate_normals(&self.positions, k, viewpoint)?);
        Ok(())
    }
}

/// Normals by PCA: for each point the covariance of its `k` nearest neighbours (itself
/// included); the normal is the eigenvector of the smallest eigenvalue, flipped so that it points
/// toward `viewpoint` (`n·(viewpoint − p) ≥ 0`; for a camera cloud the camera centre, the
/// origin of the camera frame).
pub fn estimate_normals(
    positions: &[Vector3<f64>],
    k: usize,
    viewpoint: &Vector3<f64>,
) -> Result<Vec<Vector3<f64>>> {
    if k < 3 {
        return Err(Error::invalid("k", format!("a plane needs at least 3 neighbours, got {k}")));
    }
    if positions.len() < 3 {
        return Err(Error::invalid(
            "positions",
            format!("normals need at least 3 points, got {}", positions.len()),
        ));
    }
    let tree = KdTree::new(positions);
    Ok(crate::par::par_map(positions, |p| {
        let nb = tree.knn(p, k);
        let mean = nb.iter().map(|x| positions[x.index]).sum::<Vector3<f64>>() / nb.len() as f64;
        let cov = nb.iter().fold(Matrix3::zeros(), |acc, x| {
            let d = positions[x.index] - mean;
            acc + d * d.transpose()
        });
        let eig = SymmetricEigen::new(cov);
        let imin = eig.eigenvalues.imin();
        let mut n: Vector3<f64> = eig.eigenvectors.column(imin).into_owned();
        n.normalize_mut();
        if n.dot(&(viewpoint - p)) < 0.0 {
            n = -n;
        }
        n
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// A noisy 1 m x 1 m patch of the plane z = 1 + 0.1·x (2500 points, `noise_m` Gaussian noise
    /// along z), plus `outliers` points scattered 5–30 cm off it.
    fn plane_with_outliers(outliers: usize, noise_m: f64) -> (Vec<Vector3<f64>>, usize) {
        let mut rng = Rng::new(7);
        let mut pts = Vec::new();
        for i in 0..50 {
            for j in 0..50 {
                let x = i as f64 / 49.0 - 0.5;
                let y = j as f64 / 49.0 - 0.5;
                pts.push(Vector3::new(x, y, 1.0 + 0.1 * x + noise_m * rng.normal()));
            }
        }
        let n_in = pts.len();
        for _ in 0..outliers {
            let x = rng.range(-0.5, 0.5);
            let y = rng.range(-0.5, 0.5);
            let off = rng.range(0.05, 0.3) * if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
            pts.push(Vector3::new(x, y, 1.0 + 0.1 * x + off));
        }
        (pts, n_in)
    }

    /// SOR (k = 8, α = 1) removes every isolated outlier and keeps ≥ 95 % of the inliers.
    #[test]
    fn statistical_removal_drops_scattered_outliers() {
        let (pts, n_in) = plane_with_outliers(40, 0.001);
        let kept = statistical_outlier_indices(&pts, 8, 1.0).unwrap();
        assert!(kept.iter().all(|&i| i < n_in), "an outlier survived");
        assert!(
            kept.len() as f64 >= 0.95 * n_in as f64,
            "kept only {} of {n_in} inliers",
            kept.len()
        );
    }

    /// ROR (r = 5 cm, ≥ 4 neighbours; grid spacing ≈ 2 cm) keeps all inliers, drops all outliers.
    #[test]
    fn radius_removal_drops_isolated_points() {
        let (pts, n_in) = plane_with_outliers(40, 0.001);
        let kept = radius_outlier_indices(&pts, 0.05, 4).unwrap();
        assert_eq!(kept, (0..n_in).collect::<Vec<_>>());
    }

    /// Normals of the plane (0.3 mm noise, 2 cm spacing) are within 2° of the true normal (measured
    /// 1.04°) and face the viewpoint.
    #[test]
    fn pca_normals_of_a_plane_face_the_camera() {
        let (pts, _) = plane_with_outliers(0, 0.0003);
        let normals = estimate_normals(&pts, 12, &Vector3::zeros()).unwrap();
        let truth = Vector3::new(0.1, 0.0, -1.0).normalize(); // toward the origin
        for n in &normals {
            assert!((n.norm() - 1.0).abs() < 1e-12);
            assert!(n.dot(&truth) > 2f64.to_radians().cos(), "normal {n:?}");
        }
    }

    /// `select` keeps attributes aligned; `validate` catches a length mismatch.
    #[test]
    fn select_and_validate() {
        let mut c = PointCloud::from_positions(vec![
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(1.0, 0.0, 1.0),
        ]);
        c.colors = Some(vec![[1, 2, 3], [4, 5, 6]]);
        c.confidence = Some(vec![0.5, 0.25]);
        let s = c.select(&[1]);
        assert_eq!(s.positions, vec![Vector3::new(1.0, 0.0, 1.0)]);
        assert_eq!(s.colors, Some(vec![[4, 5, 6]]));
        assert_eq!(s.confidence, Some(vec![0.25]));
        c.colors = Some(vec![[0, 0, 0]]);
        assert!(matches!(c.validate(), Err(Error::Mismatch(_))));
        assert!(statistical_outlier_indices(&c.positions, 0, 1.0).is_err());
        assert!(radius_outlier_indices(&c.positions, -1.0, 1).is_err());
    }
}

//! The checkerboard target: geometry, corner positions and reflectance pattern.

use crate::error::{Error, Result, ensure_positive};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A planar checkerboard with `cols × rows` inner corners, i.e. `(cols + 1) × (rows + 1)` squares,
/// surrounded by a white margin.
///
/// # Board frame
///
/// Origin at the first inner corner; x along a row of corners (`cols` of them), y along a column
/// (`rows` of them), z = x × y, pointing *away from* a camera that sees the printed side. Inner
/// corner `(c, r)` lies at `(c · square_m, r · square_m, 0)`. The square that touches the first
/// corner from the `-x, -y` side (the outer top-left square when the board is seen with x right
/// and y down) is black; squares alternate from there. With an even × odd number of squares (e.g.
/// 9×6 inner corners) the pattern has no 180° symmetry, so the corner order is unambiguous.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Checkerboard {
    /// Inner corners along x (per row).
    pub cols: u32,
    /// Inner corners along y (per column).
    pub rows: u32,
    /// Side of one square, metres.
    pub square_m: f64,
    /// Width of the white border outside the outer squares, metres.
    pub margin_m: f64,
    /// Reflectance (albedo, 0..1) of the black squares.
    pub black: f64,
    /// Reflectance (albedo, 0..1) of the white squares and the margin.
    pub white: f64,
}

impl Checkerboard {
    /// A board with `cols × rows` inner corners, square size `square_m`, a one-square white margin,
    /// matte black (5 %) and white (90 %) print.
    pub fn new(cols: u32, rows: u32, square_m: f64) -> Self {
        Checkerboard { cols, rows, square_m, margin_m: square_m, black: 0.05, white: 0.9 }
    }

    /// Parses `"9x6"` (inner corners, cols x rows).
    pub fn parse_size(s: &str) -> Result<(u32, u32)> {
        let bad = || {
            Error::invalid("board", format!("{s:?} is not COLSxROWS inner corners, e.g. \"9x6\""))
        };
        let (a, b) = s.split_once(['x', 'X']).ok_or_else(bad)?;
        let cols: u32 = a.trim().parse().map_err(|_| bad())?;
        let rows: u32 = b.trim().parse().map_err(|_| bad())?;
        Ok((cols, rows))
    }

    /// Checks sizes and reflectances.
    pub fn validate(&self) -> Result<()> {
        if self.cols < 2 || self.rows < 2 || self.cols > 200 || self.rows > 200 {
            return Err(Error::invalid(
                "board",
                format!("{}x{} inner corners: need 2..=200 per side", self.cols, self.rows),
            ));
        }
        ensure_positive("board.square_m", self.square_m)?;
        crate::error::ensure_finite("board.margin_m", self.margin_m)?;
        if self.margin_m < 0.0 {
            return Err(Error::invalid(
                "board.margin_m",
                format!("must be >= 0, got {}", self.margin_m),
            ));
        }
        for (name, v) in [("board.black", self.black), ("board.white", self.white)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(Error::invalid(
                    name,
                    format!("reflectance must be within 0..=1, got {v}"),
                ));
            }
        }
        Ok(())
    }

    /// Number of inner corners.
    pub fn num_corners(&self) -> usize {
        self.cols as usize * self.rows as usize
    }

    /// Inner corners in the board frame, row-major: index `r * cols + c` is corner `(c, r)`.
    pub fn corners(&self) -> Vec<Vector3<f64>> {
        (0..self.rows)
            .flat_map(|r| (0..self.cols).map(move |c| (c, r)))
            .map(|(c, r)| Vector3::new(c as f64 * self.square_m, r as f64 * self.square_m, 0.0))
            .collect()
    }

    /// Centre of the inner-corner grid, board frame.
    pub fn centre(&self) -> Vector3<f64> {
        Vector3::new(
            (self.cols - 1) as f64 * self.square_m / 2.0,
            (self.rows - 1) as f64 * self.square_m / 2.0,
            0.0,
        )
    }

    /// Extent of the printed board (squares plus margin) in the board frame: `(x0, y0, x1, y1)`.
    pub fn extent(&self) -> (f64, f64, f64, f64) {
        let s = self.square_m;
        let m = self.margin_m;
        (-s - m, -s - m, self.cols as f64 * s + m, self.rows as f64 * s + m)
    }

    /// Reflectance at board point `(x, y)`; `None` off the board.
    #[inline]
    pub fn albedo(&self, x: f64, y: f64) -> Option<f64> {
        let (x0, y0, x1, y1) = self.extent();
        if !(x >= x0 && x <= x1 && y >= y0 && y <= y1) {
            return None;
        }
        let s = self.square_m;
        // Square indices counted from the outer top-left square (index 0 spans [-s, 0)).
        let i = (x / s).floor() + 1.0;
        let j = (y / s).floor() + 1.0;
        let in_squares = i >= 0.0 && j >= 0.0 && i <= self.cols as f64 && j <= self.rows as f64;
        if in_squares && (i as i64 + j as i64) % 2 == 0 {
            Some(self.black)
        } else {
            Some(self.white)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pattern_alternates_around_corners_and_margin_is_white() {
        // Property: the four squares around every inner corner alternate, diagonal squares equal;
        // the outer top-left square is black; the margin is white; off the board is None.
        let b = Checkerboard::new(9, 6, 0.025);
        let e = 0.3 * b.square_m;
        for p in b.corners() {
            let tl = b.albedo(p.x - e, p.y - e).unwrap();
            let tr = b.albedo(p.x + e, p.y - e).unwrap();
            let bl = b.albedo(p.x - e, p.y + e).unwrap();
            let br = b.albedo(p.x + e, p.y + e).unwrap();
            assert_eq!(tl, br);
            assert_eq!(tr, bl);
            assert_ne!(tl, tr);
        }
        assert_eq!(b.albedo(-0.5 * b.square_m, -0.5 * b.square_m), Some(b.black));
        assert_eq!(b.albedo(-1.5 * b.square_m, 0.01), Some(b.white));
        assert_eq!(b.albedo(-2.5 * b.square_m, 0.01), None);
        assert_eq!(b.corners().len(), 54);
        assert_eq!(b.corners()[10], Vector3::new(0.025, 0.025, 0.0));
    }

    #[test]
    fn size_parsing_and_validation_name_the_input() {
        assert_eq!(Checkerboard::parse_size("9x6").unwrap(), (9, 6));
        assert!(Checkerboard::parse_size("9by6").unwrap_err().to_string().contains("COLSxROWS"));
        assert!(Checkerboard::new(1, 6, 0.02).validate().is_err());
        assert!(
            Checkerboard::new(9, 6, -0.02).validate().unwrap_err().to_string().contains("square_m")
        );
    }
}

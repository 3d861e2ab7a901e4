//! Speckle filtering: connected regions of similar disparity smaller than a size are
//! invalidated (the last step of an SGM match; the semi-dense matcher uses it too).

use crate::pfm::FloatImage;

/// Removes connected regions (4-neighbourhood, steps ≤ `range`) smaller than `max_size` pixels.
pub fn remove_speckles(disp: &mut FloatImage, conf: &mut FloatImage, max_size: u32, range: f32) {
    let (w, h) = (disp.width() as usize, disp.height() as usize);
    let data = disp.as_raw().clone();
    let mut label = vec![0u32; w * h];
    let mut stack = Vec::new();
    let mut region = Vec::new();
    let mut next = 1u32;
    for start in 0..w * h {
        if label[start] != 0 || !data[start].is_finite() {
            continue;
        }
        label[start] = next;
        // Pixels carry their (x, y): no division per pixel (the flood fill is a sizeable share
        // of a match).
        stack.push((start, start % w, start / w));
        region.clear();
        while let Some((i, x, y)) = stack.pop() {
            region.push(i);
            let mut visit = |j: usize, xj: usize, yj: usize| {
                if label[j] == 0 && data[j].is_finite() && (data[j] - data[i]).abs() <= range {
                    label[j] = next;
                    stack.push((j, xj, yj));
                }
            };
            if x > 0 {
                visit(i - 1, x - 1, y);
            }
            if x + 1 < w {
                visit(i + 1, x + 1, y);
            }
            if y > 0 {
                visit(i - w, x, y - 1);
            }
            if y + 1 < h {
                visit(i + w, x, y + 1);
            }
        }
        if region.len() < max_size as usize {
            for &i in &region {
                (**disp)[i] = f32::INFINITY;
                (**conf)[i] = 0.0;
            }
        }
        next += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    #[test]
    fn speckles_below_the_size_are_removed_and_larger_regions_kept() {
        // Property: regions of similar disparity (4-connected, steps <= range) smaller than the
        // size become invalid with zero confidence, others stay untouched, at widths that test
        // the row computation (3, 7, 641 columns): a 2x3 blob (6 px) goes at size 7, a 3x3 blob
        // (9 px) stays, the background stays, a 2x3 blob touching the last column goes, and
        // two 4 px blobs of one value, one in the last column and one in the first column a row
        // lower, both go (linked across the row end they would be 8 px and stay).
        for w in [3u32, 7, 641] {
            let h = 40u32;
            let mut d = FloatImage::from_fn(w, h, |x, y| Luma([10.0 + 0.5 * ((x + y) % 2) as f32]));
            let mut c = FloatImage::from_pixel(w, h, Luma([0.5]));
            let blob = |d: &mut FloatImage, x0: u32, y0: u32, bw: u32, bh: u32, v: f32| {
                for y in y0..y0 + bh {
                    for x in x0..(x0 + bw).min(w) {
                        d.put_pixel(x, y, Luma([v]));
                    }
                }
            };
            blob(&mut d, 0, 2, 2, 3, 50.0);
            blob(&mut d, 0, 10, 3, 3, 80.0);
            blob(&mut d, w.saturating_sub(2), 20, 2, 3, 30.0);
            blob(&mut d, w - 1, 30, 1, 4, 60.0);
            blob(&mut d, 0, 31, 1, 4, 60.0);
            let before = d.clone();
            remove_speckles(&mut d, &mut c, 7, 1.0);
            for y in 0..h {
                for x in 0..w {
                    let v = before.get_pixel(x, y).0[0];
                    let small = v == 50.0 || v == 30.0 || v == 60.0;
                    let got = d.get_pixel(x, y).0[0];
                    if small {
                        assert!(
                            got.is_infinite() && c.get_pixel(x, y).0[0] == 0.0,
                            "w {w} ({x}, {y}) kept {v}"
                        );
                    } else {
                        assert!(
                            got == v && c.get_pixel(x, y).0[0] == 0.5,
                            "w {w} ({x}, {y}) {v} -> {got}"
                        );
                    }
                }
            }
        }
    }
}

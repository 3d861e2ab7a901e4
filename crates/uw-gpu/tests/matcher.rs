//! The pipeline's entry point, `LearnedMatcher`: its documented convention (layout, disparity
//! origin, invalid entries, costs lower-is-better), and the same volume on every backend.

mod common;

use uw_gpu::cost::INVALID;
use uw_gpu::*;

/// A random textured scene seen by the left camera at `x` and by the right camera at `x - shift`
/// (true disparity `shift` everywhere), `w x h`.
fn pair(w: usize, h: usize, shift: usize, seed: u64) -> (GreyImage, GreyImage) {
    let mut rng = uw_core::rng::Rng::new(seed);
    let ww = w + shift;
    let scene: Vec<f32> = (0..ww * h).map(|_| rng.uniform() as f32).collect();
    let left = GreyImage::from_fn(w as u32, h as u32, |x, y| {
        image::Luma([scene[y as usize * ww + x as usize]])
    });
    let right = GreyImage::from_fn(w as u32, h as u32, |x, y| {
        image::Luma([scene[y as usize * ww + x as usize + shift]])
    });
    (left, right)
}

/// On the CPU backend with a small MC-CNN-fast (random weights): the volume of a pure shift of
/// random texture has the documented layout (global range: `num_disp = max - min + 1`,
/// `dmin = min` everywhere), `+inf` exactly where the partner leaves the image, costs in
/// `[-1, 1]` (minus a cosine, 1e-5) elsewhere, and its WTA finds the shift at >= 95% of the
/// pixels whose partner is inside (random weights still separate random texture). The volume
/// from `features` + `cost_volume_of_features` is identical (same code path, exact).
#[test]
fn convention_on_the_cpu_backend() {
    let (w, h, shift) = (48, 20, 5);
    let (left, right) = pair(w, h, shift, 3);
    let net =
        StereoNet { features: Network::mc_cnn_fast(1, 16, 3, 7), similarity: Similarity::Dot };
    let mut m = LearnedMatcher::new(net, Backend::Cpu).unwrap();
    let range = DisparityRange::Global { min: 2, max: 9 };
    let v = m.cost_volume(&left, &right, &range, Direction::LeftToRight).unwrap();
    assert_eq!((v.width, v.height, v.num_disp, v.direction), (w, h, 8, Direction::LeftToRight));
    assert!(v.dmin.iter().all(|&d| d == 2));
    for y in 0..h {
        for x in 0..w {
            for (k, &c) in v.pixel(x, y).iter().enumerate() {
                let d = 2 + k;
                if x < d {
                    assert_eq!(c, INVALID, "({x},{y}) d={d}: partner x - d is outside");
                } else {
                    assert!((-1.0 - 1e-5..=1.0 + 1e-5).contains(&c), "({x},{y}) d={d}: {c}");
                }
            }
        }
    }
    let wta = v.wta();
    let inside: Vec<usize> = (0..h).flat_map(|y| (9..w).map(move |x| y * w + x)).collect();
    let hits = inside.iter().filter(|&&p| (wta.disparity[p] - shift as f32).abs() <= 0.5).count();
    assert!(hits as f64 >= 0.95 * inside.len() as f64, "{hits} of {}", inside.len());
    assert!(
        wta.disparity_image().get_pixel(1, 0).0[0].is_infinite(),
        "no partner for any d at x = 1"
    );
    let (fl, fr) = m.features(&left, &right).unwrap();
    assert_eq!(m.cost_volume_of_features(&fl, &fr, &range, Direction::LeftToRight).unwrap(), v);
}

/// Per-pixel ranges: a pixel's entries start at its own `dmin`; an empty range is all `+inf`
/// with WTA disparity `+inf`; right-to-left compares right `x` with left `x + d` (exact against
/// the left-to-right volume of the same pair: `cost_R(x, d) = cost_L(x + d, d)`).
#[test]
fn per_pixel_ranges_and_directions() {
    let (w, h) = (24, 6);
    let (left, right) = pair(w, h, 3, 4);
    let net = StereoNet::random(Matcher::McCnnFast, 1);
    let mut m = LearnedMatcher::new(
        StereoNet { features: Network::mc_cnn_fast(1, 8, 2, 1), ..net },
        Backend::Cpu,
    )
    .unwrap();
    let min: Vec<i32> = (0..w * h).map(|p| (p % 4) as i32).collect();
    let max: Vec<i32> = (0..w * h).map(|p| if p == 30 { -1 } else { (p % 4) as i32 + 3 }).collect();
    let range = DisparityRange::PerPixel { min: min.clone(), max };
    let v = m.cost_volume(&left, &right, &range, Direction::LeftToRight).unwrap();
    assert_eq!((v.num_disp, &v.dmin), (4, &min));
    assert!(v.pixel(30 % w, 30 / w).iter().all(|&c| c == INVALID));
    assert_eq!(v.wta().disparity[30], f32::INFINITY);
    let full = DisparityRange::Global { min: 0, max: 6 };
    let l = m.cost_volume(&left, &right, &full, Direction::LeftToRight).unwrap();
    let r = m.cost_volume(&left, &right, &full, Direction::RightToLeft).unwrap();
    for y in 0..h {
        for x in 0..w {
            for d in 0..=6i32 {
                let want = if x + (d as usize) < w { l.at(x + d as usize, y, d) } else { INVALID };
                assert_eq!(r.at(x, y, d), want, "({x},{y}) d={d}");
            }
            let p = y * w + x;
            if p != 30 {
                assert_eq!(
                    v.at(x, y, min[p]),
                    l.at(x, y, min[p]),
                    "per-pixel entry 0 is disparity dmin"
                );
            }
        }
    }
}

/// Loading from ONNX bytes or from the file gives the same matcher; and every compiled backend
/// gives the CPU volume: ms-cnn-fcn (features + head fixtures) on wgpu within 1e-4, on ort
/// within 1e-4; the fused GPU WTA equals the CPU WTA of the CPU volume where the best cost
/// leads by more than 1e-3 (elsewhere a 1e-4 difference may flip the winner).
#[test]
fn backends_give_the_cpu_volume() {
    let feat = std::fs::read(common::data("ms-cnn-fcn.onnx")).unwrap();
    let head = std::fs::read(common::data("ms-cnn-fcn-head.onnx")).unwrap();
    let from_bytes = StereoNet::from_onnx_bytes(&feat, Some(&head)).unwrap();
    let from_files = StereoNet::from_onnx_files(
        &common::data("ms-cnn-fcn.onnx"),
        Some(&common::data("ms-cnn-fcn-head.onnx")),
    )
    .unwrap();
    assert_eq!(from_bytes.similarity, from_files.similarity);
    assert_eq!(from_bytes.features.nodes, from_files.features.nodes);
    let (left, right) = pair(40, 12, 4, 9);
    let range = DisparityRange::Global { min: 0, max: 7 };
    let want = LearnedMatcher::new(from_bytes.clone(), Backend::Cpu)
        .unwrap()
        .match_images(&left, &right, &range, Direction::LeftToRight, true)
        .unwrap();
    let wv = want.volume.as_ref().unwrap();
    let mut backends = vec![];
    if cfg!(feature = "wgpu")
        && common::required("Vulkan adapter", uw_gpu::adapter_info()).is_some()
    {
        backends.push(Backend::Wgpu);
    }
    #[cfg(feature = "ort")]
    if common::ort_present() {
        backends.push(Backend::Ort);
    }
    for b in backends {
        let mut m = LearnedMatcher::new(from_files.clone(), b).unwrap();
        assert_eq!(m.backend(), b);
        let got = m.match_images(&left, &right, &range, Direction::LeftToRight, true).unwrap();
        let gv = got.volume.as_ref().unwrap();
        assert_eq!((gv.num_disp, &gv.dmin), (wv.num_disp, &wv.dmin));
        let d = uw_gpu::tensor::max_abs_diff(&gv.data, &wv.data);
        assert!(d <= 1e-4, "{b}: volume max diff {d}");
        for p in 0..40 * 12 {
            let mut cell: Vec<f32> = wv.data[p * 8..(p + 1) * 8].to_vec();
            cell.sort_by(f32::total_cmp);
            if cell[1] - cell[0] > 1e-3 {
                assert!(
                    (got.wta.disparity[p] - want.wta.disparity[p]).abs() <= 1e-3,
                    "{b}: pixel {p}"
                );
            }
        }
    }
}

/// Images of different sizes, or a network that does not take grey images, are errors naming
/// the input.
#[test]
fn bad_inputs_are_errors() {
    let net = StereoNet { features: Network::mc_cnn_fast(1, 4, 1, 1), similarity: Similarity::Dot };
    let mut m = LearnedMatcher::new(net, Backend::Cpu).unwrap();
    let (a, _) = pair(10, 8, 1, 1);
    let (b, _) = pair(11, 8, 1, 1);
    let e = m
        .cost_volume(&a, &b, &DisparityRange::zero_to(4), Direction::LeftToRight)
        .unwrap_err()
        .to_string();
    assert!(e.contains("`right`"), "{e}");
    let rgb = Network::mc_cnn_fast(3, 4, 1, 1).to_onnx().encode();
    let e = StereoNet::from_onnx_bytes(&rgb, None).unwrap_err().to_string();
    assert!(e.contains("1 input channel"), "{e}");
}

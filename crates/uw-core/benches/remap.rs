//! Our own remap timings (1280x1024, rectification maps of the built-in `housing` rig at 0.6 m):
//! float maps vs the precomputed table, grey and RGB. The comparison with OpenCV is
//! `benches/remap_vs_opencv.py` at the repository root.

use criterion::{Criterion, criterion_group, criterion_main};
use image::{GrayImage, Luma, Rgb, RgbImage};
use std::hint::black_box;
use uw_core::analysis::{AnalysisOptions, analyze};
use uw_core::rectify::{RectifyOptions, Side, stereo_rectify};
use uw_core::remap::{RemapTable, remap};

fn bench(c: &mut Criterion) {
    let phys = uw_core::presets::builtin_rig("housing").unwrap().physical.unwrap();
    let opts = AnalysisOptions { range_m: (0.6, 0.6), ..Default::default() };
    let calib = analyze(&phys, &opts).unwrap().calibration;
    let rect = stereo_rectify(&calib, &RectifyOptions::default()).unwrap();
    let maps = rect.maps(Side::Left);
    let table = RemapTable::new(&maps, 1280, 1024).unwrap();
    let grey = GrayImage::from_fn(1280, 1024, |x, y| Luma([((x * 7) ^ (y * 3)) as u8]));
    let rgb =
        RgbImage::from_fn(1280, 1024, |x, y| Rgb([(x ^ y) as u8, (x * 3) as u8, (y * 5) as u8]));
    let mut g = c.benchmark_group("remap_1280x1024");
    g.sample_size(20);
    g.bench_function("grey_float_maps", |b| b.iter(|| remap(black_box(&grey), &maps).unwrap()));
    g.bench_function("grey_table", |b| b.iter(|| table.apply(black_box(&grey)).unwrap()));
    g.bench_function("rgb_float_maps", |b| b.iter(|| remap(black_box(&rgb), &maps).unwrap()));
    g.bench_function("rgb_table", |b| b.iter(|| table.apply(black_box(&rgb)).unwrap()));
    g.bench_function("maps", |b| b.iter(|| rect.maps(Side::Left)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

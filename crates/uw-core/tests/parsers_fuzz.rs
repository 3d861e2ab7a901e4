//! Fuzz-style property tests of every parser in `uw-core` on the stable toolchain (proptest).
//!
//! Each test starts from a valid encoding written by the crate's own writer (PNG: the `image`
//! encoder), applies zero to three random mutations (bit flips, byte overwrites, truncation,
//! insertion, removal, and replacement of a number in the text with a hostile one such as
//! `18446744073709551615`, `-1` or `nan`), parses the result and checks:
//!
//! 1. no panic (the runner reports a panic as a failure, with the shrunk input);
//! 2. `Ok`, or an `Err` whose message names the input;
//! 3. bounded memory: the peak heap growth during the call, as counted by the allocator below,
//!    stays under the format's documented cap (a linear function of the input size);
//! 4. with no mutation, the input parses.
//!
//! Runs are deterministic (a fixed seed per format; `PROPTEST_RNG_SEED` and `PROPTEST_CASES`
//! override it and the default of 3000 cases).

// A counting allocator is the only way to observe peak memory; it forwards to `System` and
// does nothing else unsafe.
#![allow(unsafe_code)]

mod common;

use common::fix_png_crcs;
use image::DynamicImage;
use nalgebra::{Isometry3, Vector3};
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::RngSeed;
use std::cell::Cell;
use std::path::Path;
use uw_core::cloud::PointCloud;
use uw_core::export::mesh_io::parse_obj;
use uw_core::export::ply::{PLY_MAX_EXPANSION, decode_ply, encode_ply_cloud, encode_ply_mesh};
use uw_core::export::{PlyFormat, PlyOptions};
use uw_core::image_io::{PngLimits, decode_png};
use uw_core::mesh::TriMesh;
use uw_core::pfm::{FloatImage, decode_pfm, encode_pfm};
use uw_core::rig::StereoCalibration;
use uw_core::rig_opencv::{
    OpenCvImportOptions, stereo_calibration_from_opencv_yaml, stereo_calibration_to_opencv_yaml,
};
use uw_core::{PinholeCamera, Rig};

// ---------------------------------------------------------------------------------------------
// Peak-memory accounting, per thread (the test harness runs each test on its own thread).

#[path = "../../../tests/support/peak_alloc.rs"]
mod peak_alloc;
use peak_alloc::{Counting, peak_during};

#[global_allocator]
static ALLOC: Counting = Counting;

// ---------------------------------------------------------------------------------------------
// Mutations.

/// Numbers that break naive parsers: overflow, sign, zero, non-finite, beyond any cap.
const HOSTILE_NUMBERS: &[&str] = &[
    "18446744073709551615",
    "18446744073709551616",
    "9223372036854775807",
    "4294967295",
    "4294967296",
    "2147483648",
    "1000000000000",
    "65536",
    "65537",
    "-1",
    "-2147483649",
    "0",
    "-0",
    "1e308",
    "1e400",
    "-1e400",
    "nan",
    ".nan",
    "inf",
    "0x10",
    "",
];

#[derive(Debug, Clone)]
enum Mutation {
    Flip {
        at: Index,
        bit: u8,
    },
    Set {
        at: Index,
        byte: u8,
    },
    Truncate {
        at: Index,
    },
    Insert {
        at: Index,
        bytes: Vec<u8>,
    },
    Remove {
        at: Index,
        len: usize,
    },
    /// Replace the `nth` number (a run of ASCII digits, with a leading `-` if any) of the text.
    Number {
        nth: Index,
        value: &'static str,
    },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<Index>(), 0u8..8).prop_map(|(at, bit)| Mutation::Flip { at, bit }),
        (any::<Index>(), any::<u8>()).prop_map(|(at, byte)| Mutation::Set { at, byte }),
        any::<Index>().prop_map(|at| Mutation::Truncate { at }),
        (any::<Index>(), prop::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(at, bytes)| Mutation::Insert { at, bytes }),
        (any::<Index>(), 1usize..64).prop_map(|(at, len)| Mutation::Remove { at, len }),
        (any::<Index>(), prop::sample::select(HOSTILE_NUMBERS))
            .prop_map(|(nth, value)| Mutation::Number { nth, value }),
        // Header numbers are the most interesting target: weight them up.
        (any::<Index>(), prop::sample::select(HOSTILE_NUMBERS))
            .prop_map(|(nth, value)| Mutation::Number { nth, value }),
    ]
}

fn mutations() -> impl Strategy<Value = Vec<Mutation>> {
    prop::collection::vec(mutation(), 0..4)
}

/// Byte ranges of the numbers in the first `window` bytes.
fn numbers(b: &[u8], window: usize) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    let end = b.len().min(window);
    while i < end {
        if b[i].is_ascii_digit() {
            let start = if i > 0 && b[i - 1] == b'-' { i - 1 } else { i };
            let mut j = i;
            while j < b.len() && b[j].is_ascii_digit() {
                j += 1;
            }
            out.push((start, j));
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

/// Applies `muts` in order; `window` bounds where numbers are looked for (the header of a
/// binary format; everything for a text one).
fn apply(mut b: Vec<u8>, muts: &[Mutation], window: usize) -> Vec<u8> {
    for m in muts {
        match m {
            Mutation::Flip { at, bit } if !b.is_empty() => {
                let i = at.index(b.len());
                b[i] ^= 1 << bit;
            }
            Mutation::Set { at, byte } if !b.is_empty() => {
                let i = at.index(b.len());
                b[i] = *byte;
            }
            Mutation::Truncate { at } => b.truncate(at.index(b.len() + 1)),
            Mutation::Insert { at, bytes } => {
                let i = at.index(b.len() + 1);
                b.splice(i..i, bytes.iter().copied());
            }
            Mutation::Remove { at, len } if !b.is_empty() => {
                let i = at.index(b.len());
                b.drain(i..(i + len).min(b.len()));
            }
            Mutation::Number { nth, value } => {
                let nums = numbers(&b, window);
                if !nums.is_empty() {
                    let (s, e) = nums[nth.index(nums.len())];
                    b.splice(s..e, value.bytes());
                }
            }
            _ => {}
        }
    }
    b
}

/// What one parse gave.
struct Outcome {
    ok: bool,
    /// The error message, if any.
    error: Option<String>,
    /// Peak heap growth during the call, bytes.
    peak: usize,
    /// The format's documented memory cap for this input, bytes.
    cap: usize,
    /// Whether the input was a valid encoding, unmodified (it must parse).
    pristine: bool,
}

impl Outcome {
    fn of<T>(r: &uw_core::Result<T>, peak: usize, cap: usize, pristine: bool) -> Self {
        Outcome {
            ok: r.is_ok(),
            error: r.as_ref().err().map(ToString::to_string),
            peak,
            cap,
            pristine,
        }
    }
}

/// Runs `cases` of `strategy` through `parse` and checks every outcome: an error names the
/// input `name`, memory stays under the cap, a pristine input parses. Prints a summary line
/// (see it with `--nocapture`).
fn fuzz<S: Strategy>(name: &str, seed: u64, strategy: S, parse: impl Fn(S::Value) -> Outcome) {
    let config = config(seed);
    let cases = config.cases;
    let mut runner = proptest::test_runner::TestRunner::new(config);
    let stats = Cell::new((0usize, 0usize, 0.0f64));
    let t0 = std::time::Instant::now();
    let result = runner.run(&strategy, |input| {
        let o = parse(input);
        if let Some(msg) = &o.error {
            prop_assert!(
                msg.contains(name) && msg.len() > name.len() + 10,
                "undescriptive error {msg:?}"
            );
        }
        prop_assert!(o.peak <= o.cap, "peak heap growth {} B above the cap {} B", o.peak, o.cap);
        prop_assert!(o.ok || !o.pristine, "valid input refused: {:?}", o.error);
        let (ok, err, worst) = stats.get();
        stats.set((
            ok + o.ok as usize,
            err + !o.ok as usize,
            worst.max(o.peak as f64 / o.cap as f64),
        ));
        Ok(())
    });
    if let Err(e) = result {
        panic!("{name}: {e}");
    }
    let (ok, err, worst) = stats.get();
    eprintln!(
        "{name}: {cases} cases in {:.2} s: {ok} parsed, {err} refused; worst peak memory {:.1} % of the cap",
        t0.elapsed().as_secs_f64(),
        100.0 * worst
    );
}

fn config(seed: u64) -> ProptestConfig {
    // `default()` reads PROPTEST_CASES and PROPTEST_RNG_SEED; without them: 3000 cases, fixed seed.
    let d = ProptestConfig::default();
    ProptestConfig {
        cases: if std::env::var_os("PROPTEST_CASES").is_some() { d.cases } else { 3000 },
        rng_seed: if std::env::var_os("PROPTEST_RNG_SEED").is_some() {
            d.rng_seed
        } else {
            RngSeed::Fixed(seed)
        },
        failure_persistence: None,
        ..d
    }
}

// ---------------------------------------------------------------------------------------------
// Valid inputs.

fn vec3(r: std::ops::Range<f64>) -> impl Strategy<Value = Vector3<f64>> {
    (r.clone(), r.clone(), r).prop_map(|(x, y, z)| Vector3::new(x, y, z))
}

/// A PLY file written by `encode_ply_cloud` / `encode_ply_mesh`: 0-12 vertices with random
/// attributes, ASCII or binary, float or double positions, with or without faces.
fn valid_ply() -> impl Strategy<Value = Vec<u8>> {
    (
        0usize..12,
        any::<[bool; 6]>(),
        prop::collection::vec(
            (vec3(-2.0..2.0), vec3(-1.0..1.0), any::<[u8; 3]>(), 0.0f32..1.0),
            12,
        ),
    )
        .prop_map(|(n, [ascii, double, normals, colors, conf, mesh], attrs)| {
            let attrs = &attrs[..n];
            let opts = PlyOptions {
                format: if ascii { PlyFormat::Ascii } else { PlyFormat::BinaryLittleEndian },
                double_positions: double,
            };
            let positions: Vec<_> = attrs.iter().map(|a| a.0).collect();
            let normals = normals.then(|| attrs.iter().map(|a| a.1).collect());
            let colors = colors.then(|| attrs.iter().map(|a| a.2).collect());
            if mesh {
                let triangles =
                    (0..n.saturating_sub(2) as u32).map(|i| [i, i + 1, i + 2]).collect();
                encode_ply_mesh(
                    &TriMesh { positions, normals, colors, uvs: None, triangles },
                    &opts,
                )
                .unwrap()
            } else {
                let confidence = conf.then(|| attrs.iter().map(|a| a.3).collect());
                encode_ply_cloud(&PointCloud { positions, colors, normals, confidence }, &opts)
                    .unwrap()
            }
        })
}

fn valid_pfm() -> impl Strategy<Value = Vec<u8>> {
    (
        1u32..8,
        1u32..8,
        prop::collection::vec(prop_oneof![any::<f32>(), Just(f32::INFINITY), -100.0f32..100.0], 64),
    )
        .prop_map(|(w, h, v)| {
            encode_pfm(&FloatImage::from_fn(w, h, |x, y| image::Luma([v[(y * w + x) as usize]])))
        })
}

fn calibration() -> impl Strategy<Value = StereoCalibration> {
    (
        16u32..4000,
        16u32..3000,
        0.3f64..3.0,
        -0.2f64..0.2,
        prop::option::of(0.1f64..5.0),
        vec3(-0.3..0.3),
        vec3(-0.1..0.1),
    )
        .prop_map(|(w, h, f, k1, depth_m, t, r)| {
            let mut cam = PinholeCamera::ideal(w, h, f * w as f64);
            cam.distortion.k1 = k1;
            let t = if t.norm() < 1e-3 { Vector3::new(0.1, 0.0, 0.0) } else { t };
            StereoCalibration {
                depth_m,
                left: cam,
                right: cam,
                left_from_right: Isometry3::new(t, r),
                rms_px: Some(0.25),
                uncertainty: None,
            }
        })
}

fn valid_rig() -> impl Strategy<Value = Vec<u8>> {
    (calibration(), any::<bool>()).prop_map(|(c, builtin)| {
        let mut rig = if builtin {
            uw_core::presets::builtin_rig("housing").unwrap()
        } else {
            Rig::new("fuzz")
        };
        if !builtin {
            rig.calibrations.push(c);
        }
        serde_json::to_string_pretty(&rig).unwrap().into_bytes()
    })
}

fn valid_yaml() -> impl Strategy<Value = Vec<u8>> {
    (calibration(), any::<bool>()).prop_map(|(c, fixture)| {
        if fixture {
            include_bytes!("data/opencv_stereo.yml").to_vec()
        } else {
            stereo_calibration_to_opencv_yaml(&c).unwrap().into_bytes()
        }
    })
}

fn valid_png() -> impl Strategy<Value = Vec<u8>> {
    (1u32..24, 1u32..24, 0usize..4, any::<u64>()).prop_map(|(w, h, kind, seed)| {
        let v = |x: u32, y: u32| (seed.rotate_left(x * 7 + y * 3) & 0xffff) as u16;
        let img = match kind {
            0 => DynamicImage::ImageLuma8(image::GrayImage::from_fn(w, h, |x, y| {
                image::Luma([v(x, y) as u8])
            })),
            1 => DynamicImage::ImageLuma16(image::ImageBuffer::from_fn(w, h, |x, y| {
                image::Luma([v(x, y)])
            })),
            2 => DynamicImage::ImageRgb8(image::RgbImage::from_fn(w, h, |x, y| {
                image::Rgb([v(x, y) as u8, (v(x, y) >> 8) as u8, 7])
            })),
            _ => DynamicImage::ImageRgba8(image::RgbaImage::from_fn(w, h, |x, y| {
                image::Rgba([v(x, y) as u8, 1, 2, 255])
            })),
        };
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, image::ImageFormat::Png).unwrap();
        out.into_inner()
    })
}

// ---------------------------------------------------------------------------------------------
// The properties.

const SLACK: usize = 64 << 10;

/// PLY (ASCII and binary, clouds and meshes): no panic, descriptive errors, and peak memory
/// within 2·PLY_MAX_EXPANSION bytes per input byte (the documented cap of `decode_ply`).
#[test]
fn ply_mutations_are_handled() {
    fuzz("fuzz.ply", 0x5eed_0001, (valid_ply(), mutations()), |(base, muts)| {
        let header_len = base.windows(10).position(|w| w == b"end_header").unwrap_or(0) + 10;
        let ascii = base.starts_with(b"ply\nformat ascii");
        let bytes = apply(base, &muts, if ascii { usize::MAX } else { header_len });
        let (r, peak) = peak_during(|| decode_ply(&bytes, Path::new("fuzz.ply")));
        Outcome::of(&r, peak, 2 * PLY_MAX_EXPANSION * bytes.len() + SLACK, muts.is_empty())
    });
}

/// An OBJ text: 0-12 vertices, then faces of 3-5 corners in the four corner spellings (`v`,
/// `v/vt`, `v//vn`, `v/vt/vn`), positive or negative indices, comments and other records.
fn valid_obj() -> impl Strategy<Value = Vec<u8>> {
    (
        prop::collection::vec(vec3(-2.0..2.0), 0..12),
        prop::collection::vec((3usize..6, any::<u64>()), 0..8),
    )
        .prop_map(|(vs, faces)| {
            let mut t = String::from("# fuzz\nmtllib none.mtl\no thing\n");
            for v in &vs {
                t += &format!("v {} {} {}\nvt 0.5 0.5\nvn 0 0 1\n", v.x, v.y, v.z);
            }
            if vs.len() >= 3 {
                for (corners, bits) in faces {
                    t += "f";
                    for c in 0..corners {
                        let k = (bits >> (4 * c)) as usize % vs.len();
                        let idx = if bits >> (40 + c) & 1 == 1 {
                            -((vs.len() - k) as i64)
                        } else {
                            k as i64 + 1
                        };
                        t += &match (bits >> (50 + 2 * c)) & 3 {
                            0 => format!(" {idx}"),
                            1 => format!(" {idx}/1"),
                            2 => format!(" {idx}//1"),
                            _ => format!(" {idx}/1/1"),
                        };
                    }
                    t += "\n";
                }
            }
            t.into_bytes()
        })
}

/// OBJ (the mesh reader of `export::mesh_io`): no panic, descriptive errors, peak memory within
/// 32 bytes per input byte (positions take 24 bytes per `v` record of at least 7 bytes;
/// fan-triangulated faces 12 bytes per extra corner of at least 2; vectors grow by doubling).
#[test]
fn obj_mutations_are_handled() {
    fuzz("fuzz.obj", 0x5eed_0006, (valid_obj(), mutations()), |(base, muts)| {
        let bytes = apply(base, &muts, usize::MAX);
        let text = String::from_utf8_lossy(&bytes);
        let (r, peak) = peak_during(|| parse_obj(&text, Path::new("fuzz.obj")));
        Outcome::of(&r, peak, 32 * text.len() + SLACK, muts.is_empty())
    });
}

/// PFM: no panic, descriptive errors, and peak memory within the input size (the image is
/// allocated only once the data are known to hold it).
#[test]
fn pfm_mutations_are_handled() {
    fuzz("fuzz.pfm", 0x5eed_0002, (valid_pfm(), mutations()), |(base, muts)| {
        // The header is the first three lines; numbers are replaced only there.
        let header_len =
            base.iter().enumerate().filter(|(_, c)| **c == b'\n').nth(2).map_or(0, |(i, _)| i);
        let bytes = apply(base, &muts, header_len);
        let (r, peak) = peak_during(|| decode_pfm(&bytes, Path::new("fuzz.pfm")));
        Outcome::of(&r, peak, bytes.len() + SLACK, muts.is_empty())
    });
}

/// Rig JSON: no panic, descriptive errors, peak memory within 8 bytes per input byte.
#[test]
fn rig_json_mutations_are_handled() {
    fuzz("fuzz_rig.json", 0x5eed_0003, (valid_rig(), mutations()), |(base, muts)| {
        let bytes = apply(base, &muts, usize::MAX);
        let text = String::from_utf8_lossy(&bytes);
        let (r, peak) = peak_during(|| Rig::from_json(&text, Path::new("fuzz_rig.json")));
        Outcome::of(&r, peak, 8 * text.len() + SLACK, muts.is_empty())
    });
}

/// OpenCV FileStorage YAML: no panic, descriptive errors, peak memory within 32 bytes per input
/// byte (each value of a `data` list is kept as its own string while parsing).
#[test]
fn opencv_yaml_mutations_are_handled() {
    fuzz("fuzz.yml", 0x5eed_0004, (valid_yaml(), mutations()), |(base, muts)| {
        let bytes = apply(base, &muts, usize::MAX);
        let text = String::from_utf8_lossy(&bytes);
        let opts = OpenCvImportOptions { translation_unit_m: 0.001, ..Default::default() };
        let (r, peak) = peak_during(|| {
            stereo_calibration_from_opencv_yaml(&text, Path::new("fuzz.yml"), &opts)
        });
        Outcome::of(&r, peak, 32 * text.len() + SLACK, muts.is_empty())
    });
}

/// The limits the PNG fuzz test decodes under: small, so that a header claiming more than
/// them must be refused without allocating it.
const FUZZ_PNG_LIMITS: PngLimits = PngLimits { max_side_px: 64, max_decoded_bytes: 64 * 64 * 8 };

/// Hostile IHDR sizes (width, height).
const PNG_SIDES: &[u32] = &[0, 1, 63, 64, 65, 4096, 65_536, 100_000, 1 << 31, u32::MAX];

/// PNG: no panic, descriptive errors, and peak memory within the limits' decoded size plus the
/// decoder's own buffers (1 MiB), whatever size the (mutated) header claims. Half the cases get
/// their chunk CRCs fixed after mutating, and one in three a hostile IHDR size, so that damage
/// reaches the decoder rather than only its CRC check.
#[test]
fn png_mutations_are_handled() {
    let size = prop::option::weighted(
        0.33,
        (prop::sample::select(PNG_SIDES), prop::sample::select(PNG_SIDES)),
    );
    fuzz(
        "fuzz.png",
        0x5eed_0005,
        (valid_png(), mutations(), any::<bool>(), size),
        |(base, muts, fix_crc, size)| {
            let mut bytes = apply(base, &muts, 0);
            if let (Some((w, h)), true) = (size, bytes.len() >= 24) {
                bytes[16..20].copy_from_slice(&w.to_be_bytes());
                bytes[20..24].copy_from_slice(&h.to_be_bytes());
            }
            if fix_crc || size.is_some() {
                fix_png_crcs(&mut bytes);
            }
            let (r, peak) =
                peak_during(|| decode_png(&bytes, Path::new("fuzz.png"), &FUZZ_PNG_LIMITS));
            let within = r.as_ref().map_or(true, |img| img.width() <= 64 && img.height() <= 64);
            let cap =
                if within { FUZZ_PNG_LIMITS.max_decoded_bytes as usize + (1 << 20) } else { 0 };
            Outcome::of(&r, peak, cap, muts.is_empty() && size.is_none())
        },
    );
}

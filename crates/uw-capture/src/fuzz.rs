//! A mutation fuzzer on the stable toolchain, for the three parsers that take bytes from
//! outside: the MCAP reader (with message and image decoding), the pushed-pair form (multipart
//! body to decoded pair: `multer` and [`crate::ingest`]) and PNG decoding. (The HTTP framing
//! itself is `hyper`'s, tested by its project and by the server's request-smuggling tests.)
//!
//! Each input is a valid seed (recordings, requests, PNGs made here) mutated by a seeded random
//! stack of byte-level operations: bit flips, interesting bytes and integers (0, 1, 0x7F.., 2^31,
//! 2^32 − 1, ...) over 1, 2, 4 or 8 bytes, deletions, duplications, insertions, truncation,
//! splices of two seeds. The target runs under `catch_unwind`; a panic, or an input slower than
//! [`FuzzOptions::slow_s`], is a finding kept with its input. Peak memory is measured by the
//! caller's allocator (`examples/fuzz.rs`, the tests).

use crate::ingest::{IngestRules, multipart_body, pair_from_chunks};
use crate::msgs::ImageLimits;
use crate::reader::ReadOptions;
use crate::source::{McapSource, SourceEvent, SourceOptions};
use std::io::Cursor;
use std::path::Path;
use std::time::Instant;
use uw_core::rng::Rng;

/// What to fuzz.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// [`McapSource`] over the bytes, decoding every frame's image.
    Mcap,
    /// A `POST /v1/pairs` form: the input's first line is the `Content-Type`, the rest the
    /// body, delivered in chunks of sizes drawn from the input; read by
    /// [`crate::ingest::read_form`] under a 12x9 rig and decoded.
    Form,
    /// [`crate::msgs::decode_png`].
    Png,
}

impl Target {
    /// Parses `mcap|form|png`.
    pub fn parse(s: &str) -> Option<Target> {
        Some(match s {
            "mcap" => Target::Mcap,
            "form" => Target::Form,
            "png" => Target::Png,
            _ => return None,
        })
    }

    /// The name.
    pub fn name(self) -> &'static str {
        match self {
            Target::Mcap => "mcap",
            Target::Form => "form",
            Target::Png => "png",
        }
    }
}

/// Options of [`run`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FuzzOptions {
    /// Inputs to run.
    pub inputs: u64,
    /// Seed of the mutations.
    pub seed: u64,
    /// An input slower than this (seconds) is a finding (a hang).
    pub slow_s: f64,
}

/// A panic or a slow input.
#[derive(Debug, Clone, PartialEq)]
pub struct Finding {
    /// Index of the input.
    pub index: u64,
    /// What happened.
    pub what: String,
    /// The input.
    pub input: Vec<u8>,
}

/// The outcome of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct FuzzReport {
    /// The target.
    pub target: &'static str,
    /// Inputs run.
    pub inputs: u64,
    /// Inputs the target accepted (parsed without an error).
    pub accepted: u64,
    /// Inputs it refused with an error.
    pub refused: u64,
    /// Panics and slow inputs (at most 20 kept).
    pub findings: Vec<Finding>,
    /// Panics seen.
    pub panics: u64,
    /// The slowest input, seconds.
    pub slowest_s: f64,
    /// The largest heap growth while one input ran, bytes (0 without a measuring allocator).
    pub peak_bytes: usize,
    /// Wall seconds of the run.
    pub seconds: f64,
}

impl FuzzReport {
    /// As JSON (without the inputs).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "target": self.target,
            "inputs": self.inputs,
            "accepted": self.accepted,
            "refused": self.refused,
            "panics": self.panics,
            "findings": self.findings.iter().map(|f| serde_json::json!({"index": f.index, "what": f.what, "bytes": f.input.len()})).collect::<Vec<_>>(),
            "slowest_input_s": self.slowest_s,
            "peak_heap_bytes_per_input": self.peak_bytes,
            "seconds": self.seconds,
            "inputs_per_second": self.inputs as f64 / self.seconds.max(1e-9),
        })
    }
}

const INTERESTING: [u64; 12] =
    [0, 1, 2, 0x7F, 0x80, 0xFF, 0x7FFF, 0xFFFF, 0x7FFF_FFFF, 0xFFFF_FFFF, 0x1_0000_0000, u64::MAX];

/// Mutates `seed` (splicing with `other` sometimes) into a new input.
pub fn mutate(rng: &mut Rng, seed: &[u8], other: &[u8]) -> Vec<u8> {
    let mut v = seed.to_vec();
    let ops = 1 + rng.below(6);
    for _ in 0..ops {
        let n = v.len();
        let at = |rng: &mut Rng, n: usize| if n == 0 { 0 } else { rng.below(n as u64) as usize };
        match rng.below(10) {
            0 | 1 => {
                if n > 0 {
                    let i = at(rng, n);
                    v[i] ^= 1 << rng.below(8);
                }
            }
            2 => {
                if n > 0 {
                    let i = at(rng, n);
                    v[i] = INTERESTING[rng.below(6) as usize] as u8;
                }
            }
            3 | 4 => {
                let w = [1usize, 2, 4, 8][rng.below(4) as usize];
                if n >= w {
                    let i = at(rng, n - w + 1);
                    let x = INTERESTING[rng.below(INTERESTING.len() as u64) as usize];
                    let bytes = if rng.below(2) == 0 { x.to_le_bytes() } else { x.to_be_bytes() };
                    v[i..i + w].copy_from_slice(&bytes[8 - w..]);
                }
            }
            5 => {
                if n > 0 {
                    let i = at(rng, n);
                    let len = (rng.below(64) as usize + 1).min(n - i);
                    v.drain(i..i + len);
                }
            }
            6 => {
                if n > 0 && n < 1 << 22 {
                    let i = at(rng, n);
                    let len = (rng.below(256) as usize + 1).min(n - i);
                    let chunk: Vec<u8> = v[i..i + len].to_vec();
                    let j = at(rng, n);
                    v.splice(j..j, chunk);
                }
            }
            7 => {
                let i = at(rng, n + 1).min(n);
                let bytes: Vec<u8> = (0..rng.below(32) + 1).map(|_| rng.below(256) as u8).collect();
                v.splice(i..i, bytes);
            }
            8 => {
                let keep = at(rng, n + 1);
                v.truncate(keep);
            }
            _ => {
                if !other.is_empty() {
                    let cut = at(rng, n + 1).min(n);
                    let from = at(rng, other.len());
                    v.truncate(cut);
                    v.extend_from_slice(&other[from..]);
                }
            }
        }
    }
    v
}

/// Runs the target on one input: `Ok(true)` accepted, `Ok(false)` refused with an error.
pub fn run_one(target: Target, input: &[u8]) -> bool {
    match target {
        Target::Png => crate::msgs::decode_png(
            input,
            &ImageLimits { max_side_px: 4096, max_pixels: 1 << 22 },
            "fuzz.png",
        )
        .is_ok(),
        Target::Form => {
            let (ct, body) = match input.iter().position(|&b| b == b'\n') {
                Some(i) => (&input[..i], &input[i + 1..]),
                None => (input, &[][..]),
            };
            let ct = String::from_utf8_lossy(ct);
            let rules = IngestRules {
                limits: ImageLimits { max_side_px: 4096, max_pixels: 1 << 22 },
                size: Some((12, 9)),
                max_body_bytes: 4 << 20,
                ..Default::default()
            };
            // Chunk sizes from the input's own bytes: boundaries and headers split anywhere.
            let mut chunks = Vec::new();
            let (mut at, mut k) = (0, 0usize);
            while at < body.len() {
                let n = [1, 2, 7, 64, 1000, 4096][input[k % input.len()] as usize % 6];
                let end = (at + n).min(body.len());
                chunks.push(bytes::Bytes::copy_from_slice(&body[at..end]));
                at = end;
                k += 1;
            }
            pair_from_chunks(chunks, Some(ct.trim_end_matches('\r')), &[], &rules).is_ok()
        }
        Target::Mcap => {
            let opts = SourceOptions {
                read: ReadOptions { max_record_bytes: 8 << 20, max_attachment_bytes: 1 << 20 },
                ..Default::default()
            };
            let mut src = McapSource::new(Cursor::new(input), Path::new("fuzz.mcap"), opts);
            let limits = ImageLimits { max_side_px: 4096, max_pixels: 1 << 22 };
            let mut ok = true;
            for e in src.by_ref() {
                match e {
                    SourceEvent::Frame(f) | SourceEvent::Mask(f) => {
                        ok &= f.image.decode(&limits, &f.origin).is_ok()
                    }
                    SourceEvent::Skipped(_) => ok = false,
                    _ => {}
                }
            }
            ok && src.reader().damage().is_none()
        }
    }
}

/// Valid inputs of a target to start mutating from.
pub fn seeds(target: Target) -> Vec<Vec<u8>> {
    let img = image::RgbImage::from_fn(12, 9, |x, y| {
        image::Rgb([(x * 20) as u8, (y * 25) as u8, ((x + y) * 7) as u8])
    });
    let png = |d: image::DynamicImage| {
        let mut b = Vec::new();
        d.write_to(&mut Cursor::new(&mut b), image::ImageFormat::Png).expect("encode");
        b
    };
    let rgb = png(image::DynamicImage::ImageRgb8(img.clone()));
    let grey = png(image::DynamicImage::ImageLuma8(
        image::DynamicImage::ImageRgb8(img.clone()).to_luma8(),
    ));
    match target {
        Target::Png => vec![
            rgb.clone(),
            png(image::DynamicImage::ImageLuma8(
                image::DynamicImage::ImageRgb8(img.clone()).to_luma8(),
            )),
            png(image::DynamicImage::ImageRgba16(
                image::DynamicImage::ImageRgb8(img.clone()).to_rgba16(),
            )),
            png(image::DynamicImage::ImageLumaA8(
                image::DynamicImage::ImageRgb8(img.clone()).to_luma_alpha8(),
            )),
        ],
        Target::Form => {
            let form = |ct: String, body: Vec<u8>| {
                let mut v = ct.into_bytes();
                v.extend_from_slice(b"\r\n");
                v.extend_from_slice(&body);
                v
            };
            let (ct, body) = multipart_body(&[
                ("left", Some("l.png"), &rgb),
                ("right", Some("r.png"), &rgb),
                ("left_mask", Some("m.png"), &grey),
                ("left_stamp_ns", None, b"1767225600000000000"),
                ("right_stamp_ns", None, b"1767225600000400000"),
            ]);
            let raw = vec![7u8; 12 * 9 * 3];
            let (ct2, body2) = multipart_body(&[
                ("left", None, &raw),
                ("right", None, &raw),
                ("encoding", None, b"rgb8"),
                ("width", None, b"12"),
                ("height", None, b"9"),
                ("left_stamp_ns", None, b"5"),
                ("right_stamp_ns", None, b"6"),
            ]);
            let (_, body3) = multipart_body(&[
                ("right", Some("r.png"), &rgb),
                ("left", Some("l.png"), &rgb),
                ("right_mask", Some("m.png"), &grey),
                ("extra", None, b"dropped"),
                ("right_stamp_ns", None, b"2"),
                ("left_stamp_ns", None, b"1"),
            ]);
            vec![
                form(ct, body),
                form(ct2, body2),
                form("multipart/form-data; boundary=\"uw-pair-7d1f0c2b9a\"".into(), body3),
            ]
        }
        Target::Mcap => mcap_seeds(&img),
    }
}

/// Small recordings as `uw-recon synth sequence` and `process` write them (images, masks,
/// truth, calibration, cloud, mesh), zstd, lz4 and uncompressed.
fn mcap_seeds(img: &image::RgbImage) -> Vec<Vec<u8>> {
    use crate::msgs;
    use foxglove::Encode;
    use std::collections::BTreeMap;
    let mut out = Vec::new();
    for compression in [Some(mcap::Compression::Zstd), Some(mcap::Compression::Lz4), None] {
        let mut buf = Cursor::new(Vec::new());
        {
            let opts = mcap::WriteOptions::new()
                .compression(compression)
                .chunk_size(Some(2048))
                .compression_threads(0);
            let mut w = mcap::Writer::with_options(&mut buf, opts).expect("writer");
            let chan = |w: &mut mcap::Writer<_>, topic: &str, schema: Option<foxglove::Schema>| {
                let s = schema.expect("schema");
                let sid = w.add_schema(&s.name, &s.encoding, &s.data).expect("schema");
                w.add_channel(sid, topic, "protobuf", &BTreeMap::new()).expect("channel")
            };
            let cl = chan(&mut w, "/left/image", foxglove::messages::CompressedImage::get_schema());
            let cr = chan(&mut w, "/right/image", foxglove::messages::RawImage::get_schema());
            let cm = chan(&mut w, "/left/mask", foxglove::messages::RawImage::get_schema());
            let ct = chan(&mut w, "/truth/mesh", foxglove::messages::SceneUpdate::get_schema());
            let cc = chan(
                &mut w,
                "/left/calibration",
                foxglove::messages::CameraCalibration::get_schema(),
            );
            let rect =
                uw_core::rectify::stereo_rectify(&housing_calibration(), &Default::default())
                    .expect("rect");
            let (cal, _) = msgs::calibration_messages(&rect, 1);
            let mesh = uw_core::mesh::TriMesh {
                positions: vec![
                    nalgebra::Vector3::new(0.0, 0.0, 0.5),
                    nalgebra::Vector3::new(0.1, 0.0, 0.5),
                    nalgebra::Vector3::new(0.0, 0.1, 0.5),
                ],
                triangles: vec![[0, 1, 2]],
                ..Default::default()
            };
            let grey = image::DynamicImage::ImageRgb8(img.clone()).to_luma8();
            for i in 0..3u64 {
                let t = 1_000_000_000 + i * 33_000_000;
                let hdr = |c: u16| mcap::records::MessageHeader {
                    channel_id: c,
                    sequence: i as u32,
                    log_time: t,
                    publish_time: t,
                };
                let png =
                    msgs::png_image(&image::DynamicImage::ImageRgb8(img.clone()), t, "camera_left")
                        .expect("png");
                w.write_to_known_channel(&hdr(cl), &msgs::encode(&png)).expect("write");
                w.write_to_known_channel(
                    &hdr(cr),
                    &msgs::encode(&msgs::raw_rgb(img, t + 1000, "camera_right")),
                )
                .expect("write");
                w.write_to_known_channel(
                    &hdr(cm),
                    &msgs::encode(&msgs::raw_mono(&grey, t, "camera_left")),
                )
                .expect("write");
                w.write_to_known_channel(
                    &hdr(ct),
                    &msgs::encode(&msgs::scene_update(&mesh, "m", t, "camera_left", [1.0; 4])),
                )
                .expect("write");
                w.write_to_known_channel(&hdr(cc), &msgs::encode(&cal)).expect("write");
            }
            w.finish().expect("finish");
        }
        out.push(buf.into_inner());
    }
    out
}

/// Measures one input's run: calls the closure and returns its result with the peak heap
/// growth while it ran (a counting global allocator does this; see `examples/fuzz.rs`).
pub type Measure<'a> = &'a dyn Fn(&mut dyn FnMut() -> bool) -> (bool, usize);

/// Where the last caught panic happened (file:line), set by [`run`]'s panic hook.
static PANIC_AT: std::sync::Mutex<String> = std::sync::Mutex::new(String::new());

/// One [`run`] at a time per process: the panic hook is process-global, and two runs swapping
/// it concurrently left one run's quiet hook in place while another thread failed (its message
/// was swallowed: a test failed with no reason shown) or restored the default hook under a
/// running fuzzer.
static RUN_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Runs `opts.inputs` mutated inputs through `target`; `tick` is called every 10000 inputs;
/// `measure` wraps each input (`&|f| (f(), 0)` to measure nothing).
pub fn run(
    target: Target,
    opts: &FuzzOptions,
    tick: &mut dyn FnMut(u64),
    measure: Measure<'_>,
) -> FuzzReport {
    let _one_at_a_time = RUN_LOCK.lock().unwrap_or_else(|p| p.into_inner());
    let seeds = seeds(target);
    let mut rng = Rng::new(opts.seed);
    let t0 = Instant::now();
    let mut r = FuzzReport {
        target: target.name(),
        inputs: 0,
        accepted: 0,
        refused: 0,
        findings: Vec::new(),
        panics: 0,
        slowest_s: 0.0,
        peak_bytes: 0,
        seconds: 0.0,
    };
    // Panics are findings, reported by the run; keep the default hook from printing each one.
    // The hook keeps where the last panic happened, so that a finding names the line.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|info| {
        let at = info.location().map(|l| format!("{}:{}", l.file(), l.line())).unwrap_or_default();
        *PANIC_AT.lock().unwrap_or_else(|p| p.into_inner()) = at;
    }));
    for i in 0..opts.inputs {
        let a = &seeds[rng.below(seeds.len() as u64) as usize];
        let b = &seeds[rng.below(seeds.len() as u64) as usize];
        let input =
            if i < seeds.len() as u64 { seeds[i as usize].clone() } else { mutate(&mut rng, a, b) };
        let t = Instant::now();
        let res = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            measure(&mut || run_one(target, &input))
        }));
        let dt = t.elapsed().as_secs_f64();
        r.slowest_s = r.slowest_s.max(dt);
        match res {
            Ok((ok, peak)) => {
                r.peak_bytes = r.peak_bytes.max(peak);
                if ok { r.accepted += 1 } else { r.refused += 1 }
            }
            Err(p) => {
                r.panics += 1;
                let msg = p
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                if r.findings.len() < 20 {
                    let at = PANIC_AT.lock().unwrap_or_else(|p| p.into_inner()).clone();
                    r.findings.push(Finding {
                        index: i,
                        what: format!("panic: {msg} at {at}"),
                        input: input.clone(),
                    });
                }
            }
        }
        if dt > opts.slow_s && r.findings.len() < 20 {
            r.findings.push(Finding { index: i, what: format!("slow: {dt:.3} s"), input });
        }
        r.inputs += 1;
        if (i + 1) % 10_000 == 0 {
            tick(i + 1);
        }
    }
    std::panic::set_hook(hook);
    r.seconds = t0.elapsed().as_secs_f64();
    r
}

/// The built-in `housing` rig's calibration at 0.6 m, fitted from its physical model as a
/// checkerboard calibration there would give (the built-in rigs carry no fitted calibration).
pub fn housing_calibration() -> uw_core::rig::StereoCalibration {
    let rig = uw_core::presets::builtin_rig("housing").expect("built-in rig");
    let opts = uw_core::analysis::AnalysisOptions {
        calib_depth_m: 0.6,
        range_m: (0.6, 0.6),
        ..Default::default()
    };
    uw_core::analysis::analyze(rig.physical.as_ref().expect("physical"), &opts)
        .expect("analysis")
        .calibration
}

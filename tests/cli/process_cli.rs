//! End-to-end tests of `uw-recon synth sequence` and `uw-recon process`: a short swimming-fish
//! recording with dropped frames is paired, reconstructed, scored and written as an MCAP
//! recording with Foxglove schemas; truncated and corrupt inputs are read up to the damage.

#[path = "../support/scratch.rs"]
mod scratch;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use uw_capture::reader::{Item, ReadOptions, RecordingReader};

fn uw_recon() -> Command {
    Command::new(env!("CARGO_BIN_EXE_uw-recon"))
}

/// 10 frames at 192x144 with a 20 % drop rate (seed 5 drops frames on both cameras), rendered
/// once for every test of this file.
fn sequence() -> &'static (PathBuf, serde_json::Value) {
    static SEQ: OnceLock<(PathBuf, serde_json::Value)> = OnceLock::new();
    SEQ.get_or_init(|| {
        let dir = scratch::scratch_dir("seq");
        let out = dir.join("seq.mcap");
        let o = uw_recon()
            .args([
                "synth",
                "sequence",
                "--frames",
                "10",
                "--size",
                "192x144",
                "--supersample",
                "1",
                "--seed",
                "5",
                "--drop-probability",
                "0.2",
                "--json",
                "--out",
            ])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        (out, serde_json::from_slice(&o.stdout).unwrap())
    })
}

fn process(
    input: &Path,
    out: &Path,
    extra: &[&str],
) -> (std::process::Output, Option<serde_json::Value>) {
    let o = uw_recon()
        .arg("process")
        .arg(input)
        .arg("--out")
        .arg(out)
        .arg("--json")
        .args(extra)
        .output()
        .unwrap();
    let j = serde_json::from_slice(&o.stdout).ok();
    (o, j)
}

fn topics(path: &Path) -> (BTreeMap<String, (String, usize)>, bool) {
    let mut r = RecordingReader::open(path, ReadOptions::default()).unwrap();
    let mut t: BTreeMap<String, (String, usize)> = BTreeMap::new();
    for item in r.by_ref() {
        if let Item::Message(m) = item {
            t.entry(m.channel.topic.clone()).or_insert((m.channel.schema_name.clone(), 0)).1 += 1;
        }
    }
    (t, r.complete())
}

#[test]
fn sequence_pairs_reconstructs_scores_and_records_every_pair() {
    // Properties: the sequence drops frames on one camera at a time, so pairs = frames − drops
    // and every dropped frame's partner is counted unpaired (no-partner); every pair is
    // processed (none failed) and scored against its truth (at 192x144 one pixel of disparity
    // is about 17 mm of depth at 0.6 m; measured EPE 0.54-0.87 px per pair, shape RMSE after
    // ICP 4.6-6.4 mm per pair, mean 5.3 mm: bounds EPE < 1.2 px per pair and mean RMSE < 7 mm);
    // the result recording is complete and holds one
    // message per pair on each Foxglove topic with the documented schemas.
    let (seq, synth) = sequence();
    let (dl, dr) =
        (synth["dropped_left"].as_u64().unwrap(), synth["dropped_right"].as_u64().unwrap());
    assert!(dl + dr >= 1, "seed 5 drops frames: {synth}");
    let dir = scratch::scratch_dir("ok");
    let out = dir.join("result.mcap");
    let folders = dir.join("frames");
    let (o, j) = process(seq, &out, &["--matcher", "sgm", "--folders", folders.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j = j.unwrap();
    // --folders: every pair's folder has the pictures, error.png too (the pairs carry truth).
    for f in j["frames"].as_array().unwrap() {
        let d = folders.join(format!("frame_{:06}", f["index"].as_u64().unwrap()));
        for name in ["cloud.ply", "shape.png", "error.png"] {
            assert!(d.join(name).is_file(), "{}", d.join(name).display());
        }
    }
    for k in ["frames_read", "pairs", "processed", "failed", "pairs_per_second", "rmse_mm"] {
        assert!(!j[k].is_null(), "summary lacks {k}: {j}");
    }
    let pairs = 10 - dl - dr;
    assert_eq!(j["pairs"], pairs);
    assert_eq!(j["frames_read"], 20 - dl - dr);
    assert_eq!(j["processed"], pairs);
    assert_eq!(j["failed"], 0);
    assert_eq!(j["pairing"]["unpaired"], dl + dr);
    assert_eq!(j["pairing"]["unpaired_by_reason"]["left/no-partner"].as_u64().unwrap_or(0), dr);
    assert_eq!(j["pairing"]["unpaired_by_reason"]["right/no-partner"].as_u64().unwrap_or(0), dl);
    assert_eq!(j["scored_pairs"], pairs);
    let rmse = j["rmse_mm"].as_f64().unwrap();
    assert!(rmse > 0.0 && rmse < 7.0, "rmse {rmse} mm");
    for f in j["frames"].as_array().unwrap() {
        let epe = f["epe_px"].as_f64().unwrap();
        assert!(epe < 1.2, "pair {}: EPE {epe} px", f["index"]);
    }
    assert!(j["pairs_per_second"].as_f64().unwrap() > 0.0);
    for s in ["decode", "rectify", "match", "triangulate", "mesh", "score", "write"] {
        assert!(
            j["stage_seconds_mean"][s].as_f64().is_some(),
            "no stage time for {s}: {}",
            j["stage_seconds_mean"]
        );
    }
    let (t, complete) = topics(&out);
    assert!(complete, "the result recording has its summary and footer");
    for (topic, schema) in [
        ("/rectified/left", "foxglove.RawImage"),
        ("/rectified/right", "foxglove.RawImage"),
        ("/disparity", "foxglove.RawImage"),
        ("/cloud", "foxglove.PointCloud"),
        ("/mesh", "foxglove.SceneUpdate"),
        ("/tf", "foxglove.FrameTransforms"),
        ("/calibration/left", "foxglove.CameraCalibration"),
        ("/metrics", "uw.FrameMetrics"),
    ] {
        assert_eq!(t.get(topic), Some(&(schema.to_string(), pairs as usize)), "{topic}: {t:?}");
    }
    // `view` draws pair 1 of the result: three panels of the rectified size side by side, the
    // disparity panel coloured where the fish is, the cloud panel with points drawn on its
    // background; a pair the recording lacks is an error naming it.
    let png = dir.join("frame.png");
    let v = uw_recon()
        .args(["view"])
        .arg(&out)
        .args(["--frame", "1", "--out"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stderr));
    let img = image::open(&png).unwrap().to_rgb8();
    let (w, h) = ((img.width() - 20) / 3, img.height() - 22);
    assert_eq!(img.width(), 3 * w + 20);
    let count = |x0: u32, keep: &dyn Fn(&image::Rgb<u8>) -> bool| {
        (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .filter(|&(x, y)| keep(img.get_pixel(x0 + x, 22 + y)))
            .count()
    };
    let coloured = count(w + 10, &|p| p.0.iter().max().unwrap() - p.0.iter().min().unwrap() > 60);
    let splats = count(2 * (w + 10), &|p| p.0 != [235, 238, 242]);
    assert!(
        coloured > 300 && splats > 300,
        "disparity panel {coloured} coloured pixels, cloud panel {splats} points drawn"
    );
    // --mode shape: the recorded mesh of pair 1 from three sides (three 480 px views), each
    // with shaded pixels off its background.
    let shape = dir.join("shape.png");
    let v = uw_recon()
        .args(["view", "--mode", "shape"])
        .arg(&out)
        .args(["--frame", "1", "--out"])
        .arg(&shape)
        .output()
        .unwrap();
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stderr));
    let img = image::open(&shape).unwrap().to_rgb8();
    assert_eq!(img.width(), 3 * 480 + 16);
    let bg = image::Rgb([236, 240, 245]);
    for i in 0..3 {
        let shaded = (i * 488..i * 488 + 480)
            .flat_map(|x| (img.height() - 400..img.height() - 40).map(move |y| (x, y)))
            .filter(|&(x, y)| *img.get_pixel(x, y) != bg)
            .count();
        assert!(shaded > 500, "view {i}: {shaded} shaded pixels");
    }
    let v = uw_recon()
        .args(["view"])
        .arg(&out)
        .args(["--frame", "99", "--out"])
        .arg(dir.join("no.png"))
        .output()
        .unwrap();
    assert!(
        !v.status.success() && String::from_utf8_lossy(&v.stderr).contains("no pair 99"),
        "{}",
        String::from_utf8_lossy(&v.stderr)
    );
    // The same input again gives the same disparities (deterministic pipeline).
    let (o2, j2) = process(seq, &dir.join("again.mcap"), &["--matcher", "sgm", "--no-score"]);
    assert!(o2.status.success());
    let digests = |j: &serde_json::Value| {
        j["frames"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f["disparity_digest"].clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(digests(&j), digests(&j2.unwrap()));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn segments_select_pair_ranges() {
    // Property: pairs 2..5 of a run equal the same pairs of the full run (index, digest).
    let (seq, _) = sequence();
    let dir = scratch::scratch_dir("seg");
    let (_, full) = process(seq, &dir.join("a.mcap"), &["--no-score"]);
    let (o, part) =
        process(seq, &dir.join("b.mcap"), &["--no-score", "--first-pair", "2", "--max-pairs", "3"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (full, part) = (full.unwrap(), part.unwrap());
    let f: Vec<_> = full["frames"].as_array().unwrap()[2..5]
        .iter()
        .map(|f| (f["index"].clone(), f["disparity_digest"].clone()))
        .collect();
    let p: Vec<_> = part["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| (f["index"].clone(), f["disparity_digest"].clone()))
        .collect();
    assert_eq!(f, p);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn truncated_and_corrupt_recordings_are_read_up_to_the_damage() {
    // Properties: a recording cut at 60 % (a writer killed mid-chunk) is processed up to the
    // cut: the summary's damage names the byte offset, at least one pair is processed and fewer
    // than all; a recording with one garbage image message skips that frame with a reason and
    // processes the others.
    let (seq, synth) = sequence();
    let dir = scratch::scratch_dir("damage");
    let bytes = std::fs::read(seq).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let (o, j) = process(&cut, &dir.join("cut-out.mcap"), &["--no-score"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j = j.unwrap();
    let damage = j["damage"].as_str().expect("damage reported");
    assert!(
        damage.contains("damaged at about byte") && damage.contains("intact messages"),
        "{damage}"
    );
    let all =
        10 - synth["dropped_left"].as_u64().unwrap() - synth["dropped_right"].as_u64().unwrap();
    let done = j["processed"].as_u64().unwrap();
    assert!(done >= 1 && done < all, "{done} of {all}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("warning:"));

    // One left image replaced by bytes that are not a protobuf CompressedImage.
    let bad = dir.join("bad.mcap");
    {
        let mut sink = uw_capture::McapSink::create(&bad, Default::default()).unwrap();
        let mut r = RecordingReader::open(seq, ReadOptions::default()).unwrap();
        let mut replaced = false;
        for item in r.by_ref() {
            match item {
                Item::Message(mut m) => {
                    if m.channel.topic == "/left/image" && !replaced {
                        m.data = vec![0xFF; 64];
                        replaced = true;
                    }
                    sink.copy_message(&m).unwrap();
                }
                Item::Attachment(a) => sink.copy_attachment(&a).unwrap(),
                Item::Skipped { .. } => {}
            }
        }
        sink.finish().unwrap();
    }
    let (o, j) = process(&bad, &dir.join("bad-out.mcap"), &["--no-score"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j = j.unwrap();
    assert_eq!(j["skipped_messages"], 1);
    assert!(
        j["skipped_examples"][0].as_str().unwrap().contains("corrupt frame skipped"),
        "{}",
        j["skipped_examples"]
    );
    assert_eq!(j["processed"].as_u64().unwrap(), all - 1);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_inputs_fail_with_clear_messages() {
    // Properties: a missing input, a file that is not MCAP, and a recording without any rig
    // fail (non-zero exit) with a message naming the problem and the fix.
    let dir = scratch::scratch_dir("bad");
    let o = uw_recon()
        .args(["process", "/nonexistent/x.mcap", "--out"])
        .arg(dir.join("o.mcap"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no such file"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"this is not an mcap file at all").unwrap();
    let (o, _) = process(&junk, &dir.join("o.mcap"), &[]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("damaged at about byte 8") && err.contains("is this an MCAP recording"),
        "{err}"
    );
    // Images without a rig.
    let norig = dir.join("norig.mcap");
    {
        let (seq, _) = sequence();
        let mut sink = uw_capture::McapSink::create(&norig, Default::default()).unwrap();
        for item in RecordingReader::open(seq, ReadOptions::default()).unwrap() {
            if let Item::Message(m) = item
                && m.channel.topic.ends_with("/image")
            {
                sink.copy_message(&m).unwrap();
            }
        }
        sink.finish().unwrap();
    }
    let (o, _) = process(&norig, &dir.join("o2.mcap"), &[]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--rig"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    std::fs::remove_dir_all(&dir).ok();
}

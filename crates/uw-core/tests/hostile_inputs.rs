//! One test per hostile input found in the audit of `uw-core`'s parsers (issue 8, "a hardened
//! edge"). Each builds the hostile bytes itself and checks the property it names: a descriptive
//! error naming the input (and, where there is one, the fix), never a panic, a hang or an
//! allocation driven by a number in the file. The randomised counterpart is `parsers_fuzz.rs`.

mod common;

use std::path::Path;

/// The error message, asserting the call failed, that the message names `name` and that it is
/// one line with single spaces (a string literal broken without `\` leaves a run of spaces).
fn message<T: std::fmt::Debug>(r: uw_core::Result<T>, name: &str) -> String {
    let e = r.expect_err("hostile input must be refused").to_string();
    assert!(e.contains(name), "error {e:?} does not name the input {name:?}");
    assert!(
        !e.contains("  ") && !e.contains('\n'),
        "error {e:?} has a run of spaces or a line break"
    );
    e
}

fn assert_has(e: &str, needles: &[&str]) {
    for n in needles {
        assert!(e.contains(n), "error {e:?} lacks {n:?}");
    }
}

mod ply {
    use super::*;
    use uw_core::export::ply::decode_ply;

    const XYZ: &str = "property float x\nproperty float y\nproperty float z\n";

    fn decode(bytes: &[u8]) -> uw_core::Result<uw_core::export::PlyData> {
        decode_ply(bytes, Path::new("hostile.ply"))
    }

    fn binary(header_elements: &str, body: &[u8]) -> Vec<u8> {
        let mut b = format!("ply\nformat binary_little_endian 1.0\n{header_elements}end_header\n")
            .into_bytes();
        b.extend_from_slice(body);
        b
    }

    fn ascii(header_elements: &str, body: &str) -> Vec<u8> {
        format!("ply\nformat ascii 1.0\n{header_elements}end_header\n{body}").into_bytes()
    }

    /// `element vertex 18446744073709551615` is refused from the header, before any allocation
    /// (it used to `reserve` that many vertices: capacity-overflow panic).
    #[test]
    fn absurd_vertex_count_is_refused_before_allocating() {
        let e = message(
            decode(&binary(&format!("element vertex 18446744073709551615\n{XYZ}"), &[0; 12])),
            "hostile.ply",
        );
        assert_has(&e, &["element vertex", "18446744073709551615", "12 bytes", "truncated"]);
    }

    /// A count that fits in memory arithmetic but not in the file (10¹² vertices in 12 bytes)
    /// is refused too (it used to reserve 24 TB: allocation failure, process abort).
    #[test]
    fn count_larger_than_the_file_is_refused() {
        for body in [&[0u8; 12][..], &[]] {
            let e = message(
                decode(&binary(&format!("element vertex 1000000000000\n{XYZ}"), body)),
                "hostile.ply",
            );
            assert_has(&e, &["1000000000000 entries", &format!("only {} bytes", body.len())]);
        }
        let e =
            message(decode(&ascii(&format!("element vertex 3\n{XYZ}"), "0 0 0\n")), "hostile.ply");
        assert_has(&e, &["element vertex declares 3 entries"]);
    }

    /// Elements without properties take no bytes: a huge count is skipped, not looped over
    /// (a `face` or unknown element with 2⁶⁴−1 entries and no properties used to spin for ever).
    #[test]
    fn huge_counts_of_empty_elements_do_not_hang() {
        for el in ["face", "junk"] {
            let header = format!("element vertex 1\n{XYZ}element {el} 18446744073709551615\n");
            let d = decode(&binary(&header, &[0; 12])).unwrap();
            assert_eq!((d.positions.len(), d.triangles.len()), (1, 0));
        }
    }

    /// A list that claims more items than the file holds is refused at its length field, with
    /// the byte offset (before: read until the data ran out).
    #[test]
    fn huge_list_length_is_refused() {
        let header = format!(
            "element vertex 1\n{XYZ}element face 1\nproperty list uint int vertex_indices\n"
        );
        let mut body = vec![0u8; 12];
        body.extend_from_slice(&u32::MAX.to_le_bytes());
        body.extend_from_slice(&[0; 12]);
        let e = message(decode(&binary(&header, &body)), "hostile.ply");
        assert_has(&e, &["byte ", "vertex_indices", "4294967295 items", "only 12 bytes"]);
    }

    /// A negative list length (signed count type) is an error; it used to be cast to 0, which
    /// silently misaligned every value after it.
    #[test]
    fn negative_list_length_is_refused() {
        let header = format!(
            "element vertex 3\n{XYZ}element face 1\nproperty list char int vertex_indices\n"
        );
        let mut body = vec![0u8; 36];
        body.push(0xff); // -1
        body.extend_from_slice(&[0; 12]);
        let e = message(decode(&binary(&header, &body)), "hostile.ply");
        assert_has(&e, &["negative length -1"]);
    }

    /// A float list-length type is refused in the header (a length of 2.7 or NaN has no meaning;
    /// it used to be truncated or cast to 0).
    #[test]
    fn float_list_length_type_is_refused() {
        let header = format!(
            "element vertex 1\n{XYZ}element face 1\nproperty list float int vertex_indices\n"
        );
        let e = message(decode(&ascii(&header, "0 0 0\n2.7 0 0 0\n")), "hostile.ply");
        assert_has(&e, &["header line 8", "integer type (uchar, ushort, uint), not float"]);
    }

    /// Unknown scalar and list types and formats name the header line.
    #[test]
    fn unknown_types_and_formats_are_refused() {
        let e =
            message(decode(&ascii("element vertex 1\nproperty float128 x\n", "")), "hostile.ply");
        assert_has(&e, &["header line 4", "unknown type \"float128\""]);
        let e = message(
            decode(&ascii("element face 1\nproperty list uchar int128 vertex_indices\n", "")),
            "hostile.ply",
        );
        assert_has(&e, &["unknown list types"]);
        let e =
            message(decode(b"ply\nformat binary_middle_endian 1.0\nend_header\n"), "hostile.ply");
        assert_has(&e, &["unknown format", "binary_little_endian"]);
    }

    /// A truncated binary body is an error at the first missing value (this worked before; kept).
    #[test]
    fn truncated_binary_body_is_refused() {
        let e =
            message(decode(&binary(&format!("element vertex 2\n{XYZ}"), &[0; 23])), "hostile.ply");
        assert_has(&e, &["only 23 bytes"]);
        let header = format!(
            "element vertex 1\n{XYZ}element face 1\nproperty list uchar int vertex_indices\n"
        );
        let mut body = vec![0u8; 12];
        body.extend_from_slice(&[3, 0, 0, 0, 0]);
        let e = message(decode(&binary(&header, &body)), "hostile.ply");
        assert_has(&e, &["3 items but only 4 bytes"]);
    }

    /// ASCII garbage is reported with its byte offset and its text, also when it is not UTF-8
    /// (the message used to show `""` for such bytes).
    #[test]
    fn ascii_garbage_is_shown_with_its_offset() {
        let header = format!("element vertex 1\n{XYZ}");
        let e = message(decode(&ascii(&header, "0 0 zz\n")), "hostile.ply");
        let offset = ascii(&header, "0 0 ").len();
        assert_has(&e, &[&format!("byte {offset}"), "\"zz\" is not a number"]);
        let mut bytes = ascii(&header, "0 0 ");
        bytes.extend_from_slice(&[0xff, 0xfe, b'\n']);
        let e = message(decode(&bytes), "hostile.ply");
        assert_has(&e, &["\"\u{fffd}\u{fffd}\" is not a number"]);
    }

    /// Integer properties must hold integers of their type in ASCII: a face index `1.5` used to
    /// be truncated to 1 and a `uchar` colour of 300 clamped to 255, silently.
    #[test]
    fn ascii_integers_must_fit_their_type() {
        let faces = format!(
            "element vertex 3\n{XYZ}element face 1\nproperty list uchar int vertex_indices\n"
        );
        let e = message(decode(&ascii(&faces, "0 0 0\n0 0 1\n0 1 0\n3 0 1.5 2\n")), "hostile.ply");
        assert_has(&e, &["\"1.5\" is not a `int`"]);
        let e = message(decode(&ascii(&faces, "0 0 0\n0 0 1\n0 1 0\n300 0 1 2\n")), "hostile.ply");
        assert_has(&e, &["\"300\" is not a `uchar` (an integer in 0..=255)"]);
        let colour = format!(
            "element vertex 1\n{XYZ}property uchar red\nproperty uchar green\nproperty uchar blue\n"
        );
        let e = message(decode(&ascii(&colour, "0 0 0 300 0 0\n")), "hostile.ply");
        assert_has(&e, &["\"300\" is not a `uchar`"]);
        // Integral floats are fine (some writers print `255.0`).
        let d = decode(&ascii(&colour, "0 0 0 255.0 0 7\n")).unwrap();
        assert_eq!(d.colors.unwrap(), vec![[255, 0, 7]]);
    }

    /// Non-finite positions are refused, naming the vertex (they used to be returned, and the
    /// PLY writers themselves refuse them).
    #[test]
    fn nan_and_inf_positions_are_refused() {
        let header = format!("element vertex 2\n{XYZ}");
        let e = message(decode(&ascii(&header, "0 0 0\n1 nan 2\n")), "hostile.ply");
        assert_has(&e, &["vertex 1", "non-finite position (1, NaN, 2)"]);
        let e = message(decode(&ascii(&header, "0 0 0\n1 1e39 2\n")), "hostile.ply");
        assert_has(&e, &["vertex 1", "inf"]);
        let mut body = Vec::new();
        for v in [0.0f32, 0.0, 0.0, f32::INFINITY, 0.0, 0.0] {
            body.extend_from_slice(&v.to_le_bytes());
        }
        let e = message(decode(&binary(&header, &body)), "hostile.ply");
        assert_has(&e, &["vertex 1", "non-finite"]);
    }

    /// Faces that index past the vertices (or below 0) are refused (this worked before; kept).
    #[test]
    fn out_of_range_face_indices_are_refused() {
        let faces = format!(
            "element vertex 3\n{XYZ}element face 1\nproperty list uchar int vertex_indices\n"
        );
        let e = message(decode(&ascii(&faces, "0 0 0\n0 0 1\n0 1 0\n3 0 1 3\n")), "hostile.ply");
        assert_has(&e, &["indexes past the 3 vertices"]);
        let e = message(decode(&ascii(&faces, "0 0 0\n0 0 1\n0 1 0\n3 0 1 -1\n")), "hostile.ply");
        assert_has(&e, &["index -1 is out of range"]);
    }

    /// A second `vertex` element is refused: it used to append positions while replacing the
    /// normals, so the result had 2n positions and n normals.
    #[test]
    fn second_vertex_element_is_refused() {
        let header = format!("element vertex 1\n{XYZ}element vertex 1\n{XYZ}");
        let e = message(decode(&ascii(&header, "0 0 0\n1 1 1\n")), "hostile.ply");
        assert_has(&e, &["header line 7", "second `vertex` element"]);
    }

    /// `end_header` inside a comment does not end the header (the header used to be cut at the
    /// first occurrence of the text `end_header` anywhere).
    #[test]
    fn end_header_inside_a_comment_is_a_comment() {
        let plain = ascii(&format!("element vertex 1\n{XYZ}"), "1 2 3\n");
        let tricky =
            ascii(&format!("comment see end_header below\nelement vertex 1\n{XYZ}"), "1 2 3\n");
        assert_eq!(decode(&tricky).unwrap(), decode(&plain).unwrap());
    }

    /// Empty input, a missing magic and a missing `end_header` are errors (kept).
    #[test]
    fn not_a_ply_file_is_refused() {
        assert_has(&message(decode(b""), "hostile.ply"), &["no `end_header`"]);
        assert_has(
            &message(decode(b"plx\nformat ascii 1.0\nend_header\n"), "hostile.ply"),
            &["`ply` magic"],
        );
        assert_has(
            &message(decode(b"ply\nformat ascii 1.0\nelement vertex 1\n"), "hostile.ply"),
            &["no `end_header`"],
        );
        assert_has(
            &message(decode(b"ply\n\xff\nend_header\n"), "hostile.ply"),
            &["header line 2 is not text"],
        );
    }

    /// `read_ply` names the path of a file it cannot read.
    #[test]
    fn missing_file_names_the_path() {
        message(
            uw_core::export::read_ply("/nonexistent/dir/scan.ply"),
            "/nonexistent/dir/scan.ply",
        );
    }
}

mod pfm {
    use super::*;
    use uw_core::pfm::{PFM_MAX_SIDE, decode_pfm};

    fn decode(bytes: &[u8]) -> uw_core::Result<uw_core::pfm::FloatImage> {
        decode_pfm(bytes, Path::new("hostile.pfm"))
    }

    /// Sides at the cap whose product (×4 bytes) is 16 GiB are refused as truncated, before
    /// any allocation; sides above the cap, negative or beyond u64 are refused by name.
    #[test]
    fn absurd_sizes_are_refused_before_allocating() {
        let e = message(
            decode(format!("Pf\n{PFM_MAX_SIDE} {PFM_MAX_SIDE}\n-1\n\0\0\0\0").as_bytes()),
            "hostile.pfm",
        );
        assert_has(&e, &["65536x65536 needs 17179869184 bytes, found 4"]);
        for (w, want) in [
            ("65537", "width 65537 is outside"),
            ("-5", "width \"-5\""),
            ("18446744073709551616", "width \"18446744073709551616\""),
        ] {
            assert_has(
                &message(decode(format!("Pf\n{w} 2\n-1\n").as_bytes()), "hostile.pfm"),
                &[want],
            );
        }
    }

    /// The scale must be a finite, non-zero number: NaN, inf, zero (either sign) and garbage
    /// tokens are refused by name.
    #[test]
    fn bad_scale_tokens_are_refused() {
        for scale in ["nan", "NaN", "inf", "-inf", "0", "-0.0", "1.0abc", "--1", "0x1"] {
            let e =
                message(decode(format!("Pf\n1 1\n{scale}\n\0\0\0\0").as_bytes()), "hostile.pfm");
            assert_has(&e, &["scale"]);
        }
    }

    /// Truncated headers and data are errors naming what is missing.
    #[test]
    fn truncation_is_refused() {
        assert_has(&message(decode(b"Pf\n3"), "hostile.pfm"), &["missing height"]);
        assert_has(&message(decode(b"Pf\n3 2\n"), "hostile.pfm"), &["missing scale"]);
        assert_has(
            &message(decode(b"Pf\n3 2\n-1\n\0\0\0"), "hostile.pfm"),
            &["3x2 needs 24 bytes, found 3"],
        );
    }
}

mod rig_json {
    use super::*;
    use nalgebra::{Isometry3, Vector3};
    use serde_json::{Value, json};
    use uw_core::rig::{MAX_RIG_FILE_BYTES, StereoCalibration};
    use uw_core::{PinholeCamera, Rig};

    fn valid() -> Rig {
        let cam = PinholeCamera::ideal(640, 480, 500.0);
        let mut rig = Rig::new("hostile");
        for depth_m in [0.5, 0.9] {
            rig.calibrations.push(StereoCalibration {
                depth_m: Some(depth_m),
                left: cam,
                right: cam,
                left_from_right: Isometry3::new(Vector3::new(0.1, 0.0, 0.0), Vector3::zeros()),
                rms_px: Some(0.2),
                uncertainty: None,
            });
        }
        rig
    }

    fn parse(text: &str) -> uw_core::Result<Rig> {
        Rig::from_json(text, Path::new("hostile_rig.json"))
    }

    /// The rig JSON with `edit` applied to its value tree.
    fn edited(edit: impl FnOnce(&mut Value)) -> String {
        let mut v = serde_json::to_value(valid()).unwrap();
        edit(&mut v);
        serde_json::to_string_pretty(&v).unwrap()
    }

    /// The valid rig parses (the baseline for the cases below).
    #[test]
    fn valid_rig_parses() {
        assert_eq!(parse(&serde_json::to_string_pretty(&valid()).unwrap()).unwrap(), valid());
    }

    /// JSON has no NaN or infinity: such tokens are syntax errors that show the offending line,
    /// so the field is visible (the message used to give only line and column).
    #[test]
    fn nan_and_overflowing_numbers_show_the_line() {
        let text = serde_json::to_string_pretty(&valid()).unwrap();
        let nan = text.replacen("\"fx\": 500.0", "\"fx\": NaN", 1);
        assert_has(&message(parse(&nan), "hostile_rig.json"), &["\"fx\": NaN"]);
        let huge = text.replacen("\"fy\": 500.0", "\"fy\": 1e400", 1);
        assert_has(&message(parse(&huge), "hostile_rig.json"), &["out of range", "\"fy\": 1e400"]);
        let string = text.replacen("\"cx\": 319.5", "\"cx\": \"319.5\"", 1);
        assert_has(
            &message(parse(&string), "hostile_rig.json"),
            &["invalid type", "\"cx\": \"319.5\""],
        );
    }

    /// Values that are numbers but wrong name their field and say what is accepted.
    #[test]
    fn absurd_values_name_their_field() {
        type Edit = Box<dyn FnOnce(&mut Value)>;
        let cases: Vec<(Edit, &[&str])> = vec![
            (
                Box::new(|v| v["calibrations"][0]["left"]["fx"] = json!(-500.0)),
                &["calibrations[0].left.fx", "> 0"],
            ),
            (
                Box::new(|v| v["calibrations"][1]["right"]["width"] = json!(0)),
                &["calibrations[1].right.width/height", "1..=65536"],
            ),
            (
                Box::new(|v| v["calibrations"][0]["left"]["width"] = json!(70000)),
                &["calibrations[0].left.width/height"],
            ),
            // Each side within 65536, but 2^32 pixels: every per-pixel map would take gigabytes.
            (
                Box::new(|v| {
                    for side in ["left", "right"] {
                        v["calibrations"][0][side]["width"] = json!(65536);
                        v["calibrations"][0][side]["height"] = json!(65536);
                    }
                }),
                &["calibrations[0].left.width/height", "more than 268435456 pixels"],
            ),
            (
                Box::new(|v| v["calibrations"][0]["left"]["fx"] = json!(1e300)),
                &["calibrations[0].left.fx", "not millimetres"],
            ),
            (
                Box::new(|v| v["calibrations"][1]["right"]["cy"] = json!(1e9)),
                &["calibrations[1].right.cy", "another image size"],
            ),
            (
                Box::new(|v| v["calibrations"][0]["rms_px"] = json!(-0.5)),
                &["calibrations[0].rms_px", ">= 0"],
            ),
            (
                Box::new(|v| v["calibrations"][0]["depth_m"] = json!(0.0)),
                &["calibrations[0].depth_m", "> 0"],
            ),
            (
                Box::new(|v| {
                    v["calibrations"][1]["left_from_right"]["translation_m"] =
                        json!([0.0, 0.0, 0.0])
                }),
                &["calibrations[1].left_from_right", "baseline"],
            ),
            (
                Box::new(|v| {
                    v["calibrations"][0]["left"]["distortion"]["k1"] = json!(1e308 * 10.0)
                }),
                &["k1"],
            ),
        ];
        for (edit, needles) in cases {
            assert_has(&message(parse(&edited(edit)), "hostile_rig.json"), needles);
        }
    }

    /// Calibrations of one rig must agree on the image sizes, with each other and with the
    /// physical description (a calibration at another resolution used to be accepted, and then
    /// rectified images of the wrong size).
    #[test]
    fn mismatched_calibrations_are_refused() {
        let text = edited(|v| {
            v["calibrations"][1]["left"]["width"] = json!(1280);
            v["calibrations"][1]["left"]["cx"] = json!(639.5);
        });
        assert_has(
            &message(parse(&text), "hostile_rig.json"),
            &[
                "calibrations[1].left.width/height",
                "1280x480",
                "calibrations[0]'s left camera (640x480)",
            ],
        );
        let mut rig = uw_core::presets::builtin_rig("housing").unwrap();
        rig.calibrations = valid().calibrations;
        let e = message(parse(&serde_json::to_string(&rig).unwrap()), "hostile_rig.json");
        assert_has(
            &e,
            &[
                "calibrations[0].left.width/height",
                "physical's left camera (1280x1024)",
                "own rig file",
            ],
        );
    }

    /// Text above the cap is refused unparsed, from memory and from a file (the file is not read
    /// past the cap).
    #[test]
    fn oversized_input_is_refused() {
        let mut text = serde_json::to_string(&valid()).unwrap();
        text.push_str(&" ".repeat(MAX_RIG_FILE_BYTES));
        assert_has(&message(parse(&text), "hostile_rig.json"), &["more than 4194304 bytes"]);
        let dir = std::env::temp_dir().join(format!("uw-hostile-rig-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("big_rig.json");
        std::fs::write(&path, &text).unwrap();
        assert_has(&message(Rig::load(&path), "big_rig.json"), &["more than 4194304 bytes"]);
        std::fs::write(&path, b"\xff\xfe{}").unwrap();
        assert_has(&message(Rig::load(&path), "big_rig.json"), &["not UTF-8"]);
        std::fs::remove_dir_all(&dir).ok();
        message(Rig::load("/nonexistent/rig.json"), "/nonexistent/rig.json");
    }
}

mod opencv_yaml {
    use super::*;
    use uw_core::rig_opencv::{
        MAX_OPENCV_FILE_BYTES, OpenCvImportOptions, load_opencv_stereo,
        stereo_calibration_from_opencv_yaml,
    };

    const FIXTURE: &str = include_str!("data/opencv_stereo.yml");
    const M1_HEADER: &str = "M1: !!opencv-matrix\n   rows: 3\n   cols: 3\n";

    fn parse(text: &str) -> uw_core::Result<uw_core::rig::StereoCalibration> {
        let opts = OpenCvImportOptions { translation_unit_m: 0.001, ..Default::default() };
        stereo_calibration_from_opencv_yaml(text, Path::new("hostile.yml"), &opts)
    }

    fn err(text: &str) -> String {
        message(parse(text), "hostile.yml")
    }

    /// The fixture parses (the baseline for the cases below).
    #[test]
    fn fixture_parses() {
        parse(FIXTURE).unwrap();
    }

    /// `rows x cols` that overflows is an error naming the matrix (it used to panic with
    /// "attempt to multiply with overflow" in debug builds, and wrap in release builds, where
    /// 2^62 x 4 = 0 matched an empty `data`).
    #[test]
    fn overflowing_rows_times_cols_is_refused() {
        for (rows, cols) in [("18446744073709551615", "2"), ("4611686018427387904", "4")] {
            let text = FIXTURE.replacen(
                M1_HEADER,
                &format!("M1: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n"),
                1,
            );
            assert_has(
                &err(&text),
                &["`M1.data` has 9 numbers", &format!("{rows} x {cols} = more than")],
            );
        }
        let text = FIXTURE.replacen("   rows: 3\n   cols: 3\n", "   rows: -3\n   cols: 3\n", 1);
        assert_has(&err(&text), &["`M1.rows`: `-3` is not a non-negative integer"]);
    }

    /// Missing keys name the key, its meaning and the accepted aliases.
    #[test]
    fn missing_keys_are_named() {
        assert_has(
            &err(&FIXTURE.replace("M1:", "X1:")),
            &["missing key `M1`", "K1, cameraMatrix1"],
        );
        assert_has(&err(&FIXTURE.replace("R:", "X:")), &["missing key `R`"]);
        let no_size = FIXTURE.replace("image_width: 1280\nimage_height: 1024\n", "");
        assert_has(&err(&no_size), &["missing image size", "--image-size"]);
        assert_has(&err(&FIXTURE.replacen("   dt: d\n", "", 1)), &["`M1` has no `dt` field"]);
    }

    /// A key given twice is refused with both lines (the last one used to win silently).
    #[test]
    fn duplicate_keys_are_refused() {
        let text = format!(
            "{FIXTURE}M1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]\n"
        );
        assert_has(&err(&text), &["key `M1` appears again (first on line 6)"]);
    }

    /// Finite but absurd intrinsics and sizes are refused, naming the matrix entry.
    #[test]
    fn absurd_values_are_refused() {
        assert_has(
            &err(&FIXTURE.replacen("1.1056000000000000e+03", "1e300", 1)),
            &["M1.fx", "not millimetres"],
        );
        assert_has(
            &err(&FIXTURE.replacen("6.4125000000000000e+02", "-9e9", 1)),
            &["M1.cx", "another image size"],
        );
        assert_has(
            &err(&FIXTURE.replacen("image_width: 1280", "image_width: 70000", 1)),
            &["M1.width/height", "1..=65536"],
        );
        assert_has(
            &err(&FIXTURE.replacen("image_width: 1280", "image_width: -1280", 1)),
            &["`image_width`: `-1280`"],
        );
        let sized = FIXTURE.replacen(
            "image_width: 1280\nimage_height: 1024\n",
            "image_size: [ 1e20, 1024 ]\n",
            1,
        );
        assert_has(&err(&sized), &["`image_size`: [1e20, 1024] is not a positive integer size"]);
        let t = "   data: [ -1.2034000000000000e+02, 5.1000000000000001e-01,\n       1.0200000000000000e+00 ]";
        assert_has(
            &err(&FIXTURE.replacen(t, "   data: [ 0., 0., 0. ]", 1)),
            &["`T` is zero", "baseline"],
        );
    }

    /// A `[` that is never closed, followed by many lines, fails in linear time (every line
    /// used to re-scan the whole sequence so far for `]`: quadratic).
    #[test]
    fn unclosed_sequence_fails_fast() {
        let mut text = FIXTURE.replacen("1.0200000000000000e+00 ]", "1.0200000000000000e+00", 1);
        text.push_str(&"       1.0000000000000000e+00,\n".repeat(200_000));
        let t0 = std::time::Instant::now();
        assert_has(&err(&text), &["never closed"]);
        let secs = t0.elapsed().as_secs_f64();
        assert!(secs < 10.0, "{secs} s for 6 MB");
    }

    /// Text above the cap is refused unparsed, in memory and from a file.
    #[test]
    fn oversized_input_is_refused() {
        let mut text = FIXTURE.to_string();
        text.push_str(&"#".repeat(MAX_OPENCV_FILE_BYTES));
        assert_has(&err(&text), &["more than 16777216 bytes", "M1 D1 M2 D2 R T"]);
        let dir = std::env::temp_dir().join(format!("uw-hostile-yml-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("big.yml");
        std::fs::write(&path, &text).unwrap();
        assert_has(
            &message(load_opencv_stereo(&path, &OpenCvImportOptions::default()), "big.yml"),
            &["more than 16777216 bytes"],
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    /// Lines that are not `key: value` name their line.
    #[test]
    fn garbage_lines_are_named() {
        assert_has(
            &err(&format!("{FIXTURE}just some words\n")),
            &["expected `key: value`", "just some words"],
        );
        assert_has(&err("not yaml at all"), &["line 1", "%YAML:1.0"]);
    }
}

mod checkerboard {
    use image::{GrayImage, Luma};
    use uw_core::calib::checkerboard::{DetectFailure, DetectOptions, detect_checkerboard};

    fn noise(w: u32, h: u32) -> GrayImage {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        GrayImage::from_fn(w, h, |_, _| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            Luma([(state >> 56) as u8])
        })
    }

    fn invalid(r: Result<uw_core::calib::checkerboard::Corners, DetectFailure>, needle: &str) {
        match r {
            Err(e @ DetectFailure::InvalidInput(_)) => {
                assert!(e.to_string().contains(needle), "{e} lacks {needle:?}")
            }
            other => panic!("expected InvalidInput mentioning {needle:?}, got {other:?}"),
        }
    }

    /// Images of 0, 1 or 15 px on a side are refused with the size and the minimum.
    #[test]
    fn tiny_images_are_refused() {
        for (w, h) in [(0, 0), (1, 1), (1, 1000), (1000, 0), (15, 16)] {
            invalid(
                detect_checkerboard(&GrayImage::new(w, h), (9, 6), &DetectOptions::default()),
                &format!("{w}x{h} pixels; need at least 16x16"),
            );
        }
    }

    /// All-black and all-white images are reported as low contrast, with the fix.
    #[test]
    fn uniform_images_are_low_contrast() {
        for v in [0u8, 255] {
            let e = detect_checkerboard(
                &GrayImage::from_pixel(640, 480, Luma([v])),
                (9, 6),
                &DetectOptions::default(),
            )
            .unwrap_err();
            assert!(
                matches!(e, DetectFailure::LowContrast { low, high } if low == v && high == v),
                "{e:?}"
            );
            assert!(e.to_string().contains("increase exposure"), "{e}");
        }
    }

    /// A pattern that cannot fit the image is refused up front; `usize::MAX` columns used to
    /// overflow `cols * rows` (a panic in debug builds) on any image with contrast.
    #[test]
    fn absurd_patterns_are_refused() {
        let img = noise(64, 48);
        invalid(
            detect_checkerboard(&img, (usize::MAX, 2), &DetectOptions::default()),
            "cannot fit a 64x48 image (at most 28",
        );
        invalid(detect_checkerboard(&img, (2, 29), &DetectOptions::default()), "pattern 2x29");
        invalid(detect_checkerboard(&img, (1, 6), &DetectOptions::default()), "at least 2x2");
    }

    /// Blur scales or refinement windows beyond half the image, and a non-finite contrast
    /// threshold, are refused (a scale of 1e9 used to allocate a 6e9-tap kernel: 24 GB, abort;
    /// a NaN threshold passed every contrast test).
    #[test]
    fn absurd_options_are_refused() {
        let img = noise(64, 48);
        for scales in [vec![1e9], vec![1.0, 24.5], vec![f64::NAN], vec![]] {
            invalid(
                detect_checkerboard(&img, (9, 6), &DetectOptions { scales, ..Default::default() }),
                "scales must be positive numbers up to 24",
            );
        }
        // On a detected board, a half window of usize::MAX / 2 overflowed i64 pixel arithmetic
        // (a panic in debug builds) and 0 silently gave up sub-pixel refinement.
        for refine_half_window in [Some(0), Some(25), Some(usize::MAX / 2)] {
            invalid(
                detect_checkerboard(
                    &img,
                    (9, 6),
                    &DetectOptions { refine_half_window, ..Default::default() },
                ),
                "refine_half_window must be within 1..=24",
            );
        }
        for min_contrast in [f32::NAN, f32::INFINITY, -1.0] {
            invalid(
                detect_checkerboard(
                    &img,
                    (9, 6),
                    &DetectOptions { min_contrast, ..Default::default() },
                ),
                "min_contrast",
            );
        }
    }
}

mod png {
    use super::*;
    use image::{DynamicImage, GrayImage};
    use uw_core::image_io::{PngLimits, decode_png, read_png};

    /// A valid 1x1 grey PNG whose IHDR is rewritten to claim `w`x`h` (with a correct CRC, so
    /// only the size is hostile).
    fn claiming(w: u32, h: u32) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        DynamicImage::ImageLuma8(GrayImage::new(1, 1))
            .write_to(&mut out, image::ImageFormat::Png)
            .unwrap();
        let mut b = out.into_inner();
        assert_eq!(&b[12..16], b"IHDR");
        b[16..20].copy_from_slice(&w.to_be_bytes());
        b[20..24].copy_from_slice(&h.to_be_bytes());
        crate::common::fix_png_crcs(&mut b);
        b
    }

    fn decode(bytes: &[u8]) -> uw_core::Result<DynamicImage> {
        decode_png(bytes, Path::new("hostile.png"), &PngLimits::default())
    }

    /// A 67-byte PNG claiming 100000x100000 pixels is refused from its header with the claimed
    /// size and the limit (`image`'s own default limit refuses it too, but without saying why).
    #[test]
    fn huge_claimed_size_is_refused_before_allocating() {
        let bytes = claiming(100_000, 100_000);
        assert!(bytes.len() < 100);
        let e = message(decode(&bytes), "hostile.png");
        assert_has(
            &e,
            &[
                "100000x100000 pixels (9536 MiB decoded)",
                "65536 px per side and 512 MiB",
                "PngLimits",
            ],
        );
        assert!(image::load_from_memory(&bytes).is_err());
        // Each side within the cap but 2^32 bytes in all; one side beyond the cap.
        assert_has(&message(decode(&claiming(65_536, 65_536)), "hostile.png"), &["65536x65536"]);
        assert_has(&message(decode(&claiming(65_537, 1)), "hostile.png"), &["65537x1"]);
        assert_has(
            &message(decode(&claiming(u32::MAX, u32::MAX)), "hostile.png"),
            &["4294967295x4294967295"],
        );
    }

    /// A size within the limits but not backed by data is a decode error, not a panic.
    #[test]
    fn claimed_size_without_data_is_a_decode_error() {
        message(decode(&claiming(4000, 3000)), "hostile.png");
    }

    /// Non-PNG bytes, truncation and a bad CRC are errors naming the input.
    #[test]
    fn broken_files_are_refused() {
        assert_has(
            &message(decode(b"\xff\xd8\xff\xe0 a JPEG"), "hostile.png"),
            &["not a PNG file", "convert it to PNG"],
        );
        assert_has(&message(decode(b""), "hostile.png"), &["not a PNG file"]);
        let good = claiming(1, 1);
        // (A PNG cut inside its final IEND chunk still decodes: the image data are complete.)
        for cut in [8, 20, 33, 40] {
            message(decode(&good[..cut]), "hostile.png");
        }
        let mut bad_crc = good.clone();
        bad_crc[30] ^= 1;
        message(decode(&bad_crc), "hostile.png");
    }

    /// `read_png` names the path, for a missing file and for a hostile one.
    #[test]
    fn files_are_named() {
        message(read_png("/nonexistent/left.png", &PngLimits::default()), "/nonexistent/left.png");
        let dir = std::env::temp_dir().join(format!("uw-hostile-png-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("left_000.png");
        std::fs::write(&path, claiming(100_000, 100_000)).unwrap();
        assert_has(
            &message(read_png(&path, &PngLimits::default()), "left_000.png"),
            &["100000x100000"],
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}

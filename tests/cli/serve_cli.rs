//! End-to-end tests of `uw-recon serve`: ingest over HTTP on loopback (free ports), status and
//! metrics, bad input as clear 4xx counted in `/metrics`, the token, back-pressure, `kill -9`
//! and restart without losing an accepted pair, an unwritable journal, SIGTERM drain, replay;
//! hostile clients: request framing as RFC 9112 says, slow heads and bodies, the connection
//! and upload limits, a PNG that claims a huge size. (The power-cut test and the measured
//! goals are in benches/serve_powercut.py, serve_faults.py and serve_load.py.)

#[path = "../support/scratch.rs"]
mod scratch;

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};
use uw_capture::ingest::multipart_body;
use uw_capture::reader::{Item, ReadOptions, RecordingReader};

/// A rendered 160x120 fish pair (PNG bytes of the images and masks) and its rig file.
struct Scene {
    rig: PathBuf,
    left: Vec<u8>,
    right: Vec<u8>,
    left_mask: Vec<u8>,
    right_mask: Vec<u8>,
}

fn png(img: image::DynamicImage) -> Vec<u8> {
    let mut b = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut b), image::ImageFormat::Png).unwrap();
    b
}

fn scene() -> &'static Scene {
    static S: OnceLock<Scene> = OnceLock::new();
    S.get_or_init(|| {
        let rig = uw_core::presets::builtin_rig("housing").unwrap();
        let mut spec = uw_sim::SceneSpec::new(uw_sim::SceneKind::Fish, 0.6);
        spec.size = Some((160, 120));
        spec.supersample = 1;
        let r = uw_sim::render_scene(&rig, &spec).unwrap();
        let dir = scratch::scratch_dir("scene");
        let rig_path = dir.join("rig.json");
        r.rig.save(&rig_path).unwrap();
        Scene {
            rig: rig_path,
            left: png(image::DynamicImage::ImageRgb8(r.left.clone())),
            right: png(image::DynamicImage::ImageRgb8(r.right.clone())),
            left_mask: png(image::DynamicImage::ImageLuma8(r.mask.clone())),
            right_mask: png(image::DynamicImage::ImageLuma8(r.mask_right.clone())),
        }
    })
}

/// A running server and the address it listens on.
struct Server {
    child: Child,
    addr: String,
    out: PathBuf,
}

impl Server {
    fn start(out: &Path, extra: &[&str]) -> Server {
        let mut child = Command::new(env!("CARGO_BIN_EXE_uw-recon"))
            .args(["serve", "--listen", "127.0.0.1:0", "--live", "127.0.0.1:0", "--rig"])
            .arg(&scene().rig)
            .arg("--out")
            .arg(out)
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut line = String::new();
            let _ = BufReader::new(stdout).read_line(&mut line);
            let _ = tx.send(line);
        });
        let line = rx.recv_timeout(Duration::from_secs(60)).expect("the server prints its address");
        let v: serde_json::Value =
            serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line:?}"));
        Server { child, addr: v["listening"].as_str().unwrap().to_string(), out: out.to_path_buf() }
    }

    /// SIGTERM, then the exit status.
    fn terminate(mut self) -> std::process::ExitStatus {
        Command::new("kill").args(["-TERM", &self.child.id().to_string()]).status().unwrap();
        let t = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s;
            }
            assert!(t.elapsed() < Duration::from_secs(120), "the server did not drain and exit");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// One HTTP request (Connection: close): status, headers, body.
fn request(
    addr: &str,
    method: &str,
    path: &str,
    headers: &[(&str, String)],
    body: &[u8],
) -> (u16, Vec<(String, String)>, Vec<u8>) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let mut req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Length: {}\r\n",
        body.len()
    );
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    req.push_str("\r\n");
    s.write_all(req.as_bytes()).unwrap();
    let _ = s.write_all(body);
    let mut resp = Vec::new();
    let _ = s.read_to_end(&mut resp);
    let end = resp.windows(4).position(|w| w == b"\r\n\r\n").expect("a response head");
    let head = String::from_utf8_lossy(&resp[..end]).to_string();
    let mut lines = head.lines();
    let status = lines.next().unwrap().split(' ').nth(1).unwrap().parse().unwrap();
    let hs = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_string()))
        .collect();
    (status, hs, resp[end + 4..].to_vec())
}

/// A multipart form field: name, file name, bytes.
type Field<'a> = (&'a str, Option<&'a str>, Vec<u8>);

fn post_pair(
    addr: &str,
    token: Option<&str>,
    stamp: u64,
    fields: Option<Vec<Field<'_>>>,
) -> (u16, Vec<(String, String)>, serde_json::Value) {
    let sc = scene();
    let l = stamp.to_string();
    let r = (stamp + 300_000).to_string();
    let fields = fields.unwrap_or_else(|| {
        vec![
            ("left", Some("l.png"), sc.left.clone()),
            ("right", Some("r.png"), sc.right.clone()),
            ("left_mask", Some("lm.png"), sc.left_mask.clone()),
            ("right_mask", Some("rm.png"), sc.right_mask.clone()),
            ("left_stamp_ns", None, l.into_bytes()),
            ("right_stamp_ns", None, r.into_bytes()),
        ]
    });
    let refs: Vec<(&str, Option<&str>, &[u8])> =
        fields.iter().map(|(a, b, c)| (*a, *b, c.as_slice())).collect();
    let (ct, body) = multipart_body(&refs);
    let mut h = vec![("Content-Type", ct)];
    if let Some(t) = token {
        h.push(("Authorization", format!("Bearer {t}")));
    }
    let (s, hs, b) = request(addr, "POST", "/v1/pairs", &h, &body);
    (s, hs, serde_json::from_slice(&b).unwrap_or(serde_json::Value::Null))
}

fn get_json(addr: &str, path: &str) -> (u16, serde_json::Value) {
    let (s, _, b) = request(addr, "GET", path, &[], b"");
    (s, serde_json::from_slice(&b).unwrap_or(serde_json::Value::Null))
}

fn metric(addr: &str, line_start: &str) -> u64 {
    let (_, _, b) = request(addr, "GET", "/metrics", &[], b"");
    String::from_utf8_lossy(&b)
        .lines()
        .find(|l| l.starts_with(line_start))
        .and_then(|l| l.rsplit(' ').next()?.parse().ok())
        .unwrap_or(0)
}

fn wait_done(addr: &str, ids: &[u64]) {
    let t = Instant::now();
    for id in ids {
        loop {
            let (s, j) = get_json(addr, &format!("/v1/pairs/{id}"));
            assert_eq!(s, 200, "{j}");
            if j["status"] == "done" {
                break;
            }
            assert_ne!(j["status"], "failed", "{j}");
            assert!(t.elapsed() < Duration::from_secs(120), "pair {id} not done: {j}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

/// Ids found in the `/metrics` messages of every recording, and whether all are complete.
fn recorded_ids(out: &Path) -> (BTreeSet<u64>, bool) {
    let mut ids = BTreeSet::new();
    let mut complete = true;
    for e in std::fs::read_dir(out.join("recordings")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().and_then(|x| x.to_str()) != Some("mcap") {
            continue;
        }
        let mut r = RecordingReader::open(&p, ReadOptions::default()).unwrap();
        for item in r.by_ref() {
            if let Item::Message(m) = item
                && m.channel.topic == "/metrics"
            {
                let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                ids.insert(v["index"].as_u64().unwrap());
            }
        }
        complete &= r.complete();
    }
    (ids, complete)
}

const T0: u64 = 1_767_225_600_000_000_000;

#[test]
fn serve_accepts_processes_and_refuses_bad_input_clearly() {
    // Properties: good pairs are acknowledged 202 with an id and reach `done`; status and
    // metrics count them; every kind of bad input gets its 4xx with a reason and is counted
    // under uw_bad_requests_total{reason}; SIGTERM drains and exits 0 with a complete recording
    // holding every accepted id.
    let out = scratch::scratch_dir("ok");
    let srv = Server::start(&out, &["--queue", "8", "--max-body-mb", "2"]);
    let a = srv.addr.clone();
    assert_eq!(request(&a, "GET", "/healthz", &[], b"").0, 200);
    let mut ids = Vec::new();
    for i in 0..3 {
        let (s, _, j) = post_pair(&a, None, T0 + i * 33_000_000, None);
        assert_eq!(s, 202, "{j}");
        ids.push(j["id"].as_u64().unwrap());
    }
    wait_done(&a, &ids);
    let (_, st) = get_json(&a, "/v1/status");
    assert_eq!((st["accepted"].as_u64(), st["processed"].as_u64()), (Some(3), Some(3)), "{st}");
    assert!(metric(&a, "uw_pairs_processed_total") == 3);
    let (_, done) = get_json(&a, &format!("/v1/pairs/{}", ids[0]));
    assert!(done["points"].as_u64().unwrap() > 100, "{done}");

    let sc = scene();
    let small = png(image::DynamicImage::ImageRgb8(image::RgbImage::new(80, 60)));
    let mut huge = sc.left.clone();
    huge[16..20].copy_from_slice(&100_000u32.to_be_bytes());
    huge[20..24].copy_from_slice(&100_000u32.to_be_bytes());
    let stamps = |l: &str, r: &str| {
        vec![
            ("left_stamp_ns", None, l.as_bytes().to_vec()),
            ("right_stamp_ns", None, r.as_bytes().to_vec()),
        ]
    };
    let with = |left: &[u8],
                right: &[u8],
                st: Vec<(&'static str, Option<&'static str>, Vec<u8>)>| {
        let mut v =
            vec![("left", Some("l.png"), left.to_vec()), ("right", Some("r.png"), right.to_vec())];
        v.extend(st);
        v
    };
    for (fields, status, reason, words) in [
        (with(b"GIF89a not a png", &sc.right, stamps("1", "1")), 400, "not_png", "not a PNG"),
        (with(&sc.left, &small, stamps("1", "1")), 400, "size_mismatch", "80x60"),
        (with(&sc.left, &sc.right, vec![]), 400, "missing_timestamp", "left_stamp_ns"),
        (with(&huge, &sc.right, stamps("1", "1")), 413, "absurd_size", "above the limit"),
        (with(&sc.left, &sc.right, stamps("1", "900000000")), 400, "stamp_mismatch", "tolerance"),
    ] {
        let (s, _, j) = post_pair(&a, None, 0, Some(fields));
        assert_eq!(s, status, "{reason}: {j}");
        assert!(j["error"].as_str().unwrap().contains(words), "{reason}: {j}");
        assert_eq!(
            metric(&a, &format!("uw_bad_requests_total{{reason=\"{reason}\"}}")),
            1,
            "{reason}"
        );
    }
    // Above --max-body-mb: refused from the header, before the body is read.
    let (s, _, _) = request(
        &a,
        "POST",
        "/v1/pairs",
        &[("Content-Type", "multipart/form-data; boundary=x".into())],
        &vec![b'x'; 3 << 20],
    );
    assert_eq!(s, 413);
    assert_eq!(metric(&a, "uw_bad_requests_total{reason=\"too_large\"}"), 1);
    assert_eq!(get_json(&a, "/v1/pairs/999999").0, 404);
    assert_eq!(get_json(&a, "/v1/pairs/abc").0, 400);
    assert_eq!(get_json(&a, "/nope").0, 404);
    assert_eq!(request(&a, "DELETE", "/v1/pairs", &[], b"").0, 405);
    // Nothing else was disturbed.
    assert_eq!(metric(&a, "uw_pairs_accepted_total"), 3);
    let out_dir = srv.out.clone();
    assert!(srv.terminate().success());
    let (rec, complete) = recorded_ids(&out_dir);
    assert!(complete, "SIGTERM closes the recording");
    assert_eq!(rec, ids.iter().copied().collect());
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn token_is_required_off_loopback_and_checked_on_every_request() {
    // Properties: a non-loopback --listen without --token is refused at start; with a token,
    // requests without it or with a wrong one get 401 (counted), with it they pass.
    let out = scratch::scratch_dir("token");
    let o = Command::new(env!("CARGO_BIN_EXE_uw-recon"))
        .args(["serve", "--listen", "0.0.0.0:0", "--rig"])
        .arg(&scene().rig)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--token"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let srv = Server::start(&out, &["--token", "s3cret-token", "--no-live"]);
    let a = srv.addr.clone();
    assert_eq!(request(&a, "GET", "/v1/status", &[], b"").0, 401);
    assert_eq!(
        request(&a, "GET", "/healthz", &[("Authorization", "Bearer wrong-token!".into())], b"").0,
        401
    );
    assert_eq!(post_pair(&a, Some("nope"), T0, None).0, 401);
    let (s, _, j) = post_pair(&a, Some("s3cret-token"), T0, None);
    assert_eq!(s, 202, "{j}");
    let (_, _, m) =
        request(&a, "GET", "/metrics", &[("Authorization", "Bearer s3cret-token".into())], b"");
    assert!(
        String::from_utf8_lossy(&m).contains("uw_bad_requests_total{reason=\"unauthorized\"} 3"),
        "{}",
        String::from_utf8_lossy(&m)
    );
    drop(srv);
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn a_full_queue_answers_429_with_retry_after_and_accepted_pairs_all_finish() {
    // Properties: with a queue of 1, concurrent posts beyond it get 429 with a Retry-After in
    // seconds; every 202 reaches `done`.
    let out = scratch::scratch_dir("full");
    let srv = Server::start(&out, &["--queue", "1", "--workers", "1", "--no-live"]);
    let a = srv.addr.clone();
    let handles: Vec<_> = (0..8)
        .map(|i| {
            let a = a.clone();
            std::thread::spawn(move || post_pair(&a, None, T0 + i * 33_000_000, None))
        })
        .collect();
    let res: Vec<_> = handles.into_iter().map(|h| h.join().unwrap()).collect();
    let accepted: Vec<u64> =
        res.iter().filter(|r| r.0 == 202).map(|r| r.2["id"].as_u64().unwrap()).collect();
    let refused: Vec<_> = res.iter().filter(|r| r.0 == 429).collect();
    assert!(
        !accepted.is_empty() && !refused.is_empty(),
        "{:?}",
        res.iter().map(|r| r.0).collect::<Vec<_>>()
    );
    for r in &refused {
        let ra =
            r.1.iter().find(|(k, _)| k == "retry-after").map(|(_, v)| v.parse::<u64>().unwrap());
        assert!(ra.is_some_and(|s| (1..=60).contains(&s)), "{:?}", r.1);
    }
    wait_done(&a, &accepted);
    assert_eq!(metric(&a, "uw_pairs_rejected_total"), refused.len() as u64);
    drop(srv);
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn kill_9_and_restart_lose_no_accepted_pair_and_recordings_stay_readable() {
    // Properties: pairs acknowledged right before a SIGKILL are all processed after a restart
    // on the same --out; every accepted id is in a recording; the recording the killed process
    // was writing is recovered complete.
    let out = scratch::scratch_dir("kill");
    let srv = Server::start(&out, &["--queue", "16", "--workers", "1", "--no-live"]);
    let a = srv.addr.clone();
    let mut ids = Vec::new();
    for i in 0..10 {
        let (s, _, j) = post_pair(&a, None, T0 + i * 33_000_000, None);
        assert_eq!(s, 202, "{j}");
        ids.push(j["id"].as_u64().unwrap());
    }
    // Some are done, some queued: kill -9 now.
    drop(srv);
    let srv = Server::start(&out, &["--no-live"]);
    wait_done(&srv.addr, &ids);
    assert!(srv.terminate().success());
    let (rec, complete) = recorded_ids(&out);
    assert!(complete, "every recording is complete after recovery and drain");
    for id in &ids {
        assert!(rec.contains(id), "accepted pair {id} missing from the recordings {rec:?}");
    }
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn an_unwritable_journal_gives_503_and_the_server_goes_on() {
    // Properties: while the journal folder cannot be written (a file stands in its place), a
    // pair gets 503 with the reason and nothing is acknowledged; once it is writable again,
    // pairs are accepted and processed.
    let out = scratch::scratch_dir("disk");
    let srv = Server::start(&out, &["--no-live"]);
    let a = srv.addr.clone();
    let pending = out.join("journal").join("pending");
    std::fs::remove_dir_all(&pending).unwrap();
    std::fs::write(&pending, b"in the way").unwrap();
    let (s, hs, j) = post_pair(&a, None, T0, None);
    assert_eq!(s, 503, "{j}");
    assert!(j["error"].as_str().unwrap().contains("cannot journal"), "{j}");
    assert!(hs.iter().any(|(k, _)| k == "retry-after"));
    assert_eq!(metric(&a, "uw_pairs_accepted_total"), 0);
    std::fs::remove_file(&pending).unwrap();
    std::fs::create_dir(&pending).unwrap();
    let (s, _, j) = post_pair(&a, None, T0, None);
    assert_eq!(s, 202, "{j}");
    wait_done(&a, &[j["id"].as_u64().unwrap()]);
    drop(srv);
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn replay_submits_a_recording_as_if_live() {
    // Property: --replay --rate 0 processes every pair of the recording (frames minus drops).
    let dir = scratch::scratch_dir("replay");
    let seq = dir.join("seq.mcap");
    let o = Command::new(env!("CARGO_BIN_EXE_uw-recon"))
        .args([
            "synth",
            "sequence",
            "--frames",
            "6",
            "--size",
            "160x120",
            "--supersample",
            "1",
            "--seed",
            "2",
            "--json",
            "--out",
        ])
        .arg(&seq)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let synth: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let pairs =
        6 - synth["dropped_left"].as_u64().unwrap() - synth["dropped_right"].as_u64().unwrap();
    let out = dir.join("srv");
    let srv = Server::start(&out, &["--replay", seq.to_str().unwrap(), "--rate", "0", "--no-live"]);
    let t = Instant::now();
    loop {
        let (_, st) = get_json(&srv.addr, "/v1/status");
        if st["processed"].as_u64() == Some(pairs) && st["replayed"].as_u64() == Some(pairs) {
            break;
        }
        assert!(t.elapsed() < Duration::from_secs(120), "{st}");
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(srv.terminate().success());
    assert_eq!(recorded_ids(&out).0.len() as u64, pairs);
    std::fs::remove_dir_all(&dir).ok();
}

/// Writes `bytes` on a new connection and reads until the server closes it or stays silent for
/// `idle`: the status codes of the answers, in order, and whether the server closed.
fn exchange(addr: &str, bytes: &[u8], idle: Duration) -> (Vec<u16>, bool) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(idle)).unwrap();
    s.write_all(bytes).unwrap();
    let mut got = Vec::new();
    let mut buf = [0u8; 65536];
    let closed = loop {
        match s.read(&mut buf) {
            Ok(0) => break true,
            Ok(n) => got.extend_from_slice(&buf[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => break true,
            Err(_) => break false,
        }
    };
    let text = String::from_utf8_lossy(&got);
    let codes = text
        .match_indices("HTTP/1.1 ")
        .filter_map(|(i, _)| text.get(i + 9..i + 12)?.parse().ok())
        .collect();
    (codes, closed)
}

#[test]
fn requests_are_framed_as_rfc_9112_says() {
    // Properties (RFC 9112 sections 3.2, 5.2, 6.1, 6.3, 9.3.2): each case gets exactly the
    // answers below and the connection is closed where the framing cannot be trusted; no
    // request hidden in a body or after a bad one is ever answered (a smuggled GET /nope would
    // show up as a 404).
    let out = scratch::scratch_dir("framing");
    let srv = Server::start(&out, &["--no-live"]);
    let a = srv.addr.clone();
    let smuggled = "GET /nope HTTP/1.1\r\nHost: x\r\n\r\n";
    let cases: Vec<(&str, String, Vec<u16>, bool)> = vec![
        (
            "Content-Length and Transfer-Encoding: chunked framing, then closed",
            format!(
                "POST /v1/pairs HTTP/1.1\r\nHost: x\r\nContent-Length: 40\r\nTransfer-Encoding: chunked\r\n\r\n0\r\n\r\n{smuggled}"
            ),
            vec![415],
            true,
        ),
        (
            "two different Content-Lengths: 400, closed",
            format!(
                "POST /v1/pairs HTTP/1.1\r\nHost: x\r\nContent-Length: 4\r\nContent-Length: 5\r\n\r\nabcde{smuggled}"
            ),
            vec![400],
            true,
        ),
        (
            "a GET with a body: the body is skipped, not parsed as a request",
            format!(
                "GET /healthz HTTP/1.1\r\nHost: x\r\nContent-Length: {}\r\n\r\n{smuggled}",
                smuggled.len()
            ),
            vec![200],
            false,
        ),
        (
            "pipelined requests: answered in order",
            format!(
                "GET /healthz HTTP/1.1\r\nHost: x\r\n\r\nGET /v1/pairs/abc HTTP/1.1\r\nHost: x\r\n\r\n{smuggled}"
            ),
            vec![200, 400, 404],
            false,
        ),
        (
            "obs-fold: 400, closed",
            format!("GET /healthz HTTP/1.1\r\nHost: x\r\nX-A: a\r\n b\r\n\r\n{smuggled}"),
            vec![400],
            true,
        ),
        (
            "whitespace before the colon: 400, closed",
            format!("GET /healthz HTTP/1.1\r\nHost : x\r\n\r\n{smuggled}"),
            vec![400],
            true,
        ),
        (
            "a transfer coding other than chunked: 400, closed",
            format!(
                "POST /v1/pairs HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: gzip\r\n\r\n{smuggled}"
            ),
            vec![400],
            true,
        ),
        (
            "HTTP/1.1 without Host: 400, closed",
            format!("GET /healthz HTTP/1.1\r\n\r\n{smuggled}"),
            vec![400],
            true,
        ),
    ];
    for (what, req, codes, closed) in cases {
        let got = exchange(&a, req.as_bytes(), Duration::from_millis(1500));
        assert_eq!(got.0, codes, "{what}");
        assert_eq!(got.1, closed, "{what}: closed?");
    }
    drop(srv);
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn slow_and_greedy_clients_are_cut_off_while_others_are_served() {
    // Properties: connections that trickle their head are closed once --head-timeout-s has
    // passed, and while 30 of them trickle /healthz answers and a pair is accepted; a body
    // slower than --min-body-rate-kib after the grace gets 408; an upload beyond
    // --max-inflight-posts gets 503 with Retry-After at once; a connection beyond
    // --max-connections gets 503 at once.
    let out = scratch::scratch_dir("slow");
    let srv = Server::start(
        &out,
        &[
            "--no-live",
            "--head-timeout-s",
            "1",
            "--max-inflight-posts",
            "2",
            "--max-connections",
            "48",
        ],
    );
    let a = srv.addr.clone();
    let t0 = Instant::now();
    let mut tricklers: Vec<TcpStream> = (0..30)
        .map(|_| {
            let mut s = TcpStream::connect(&a).unwrap();
            s.write_all(b"POST /v1/pairs HTTP/1.1\r\n").unwrap();
            s
        })
        .collect();
    for _ in 0..5 {
        for s in &mut tricklers {
            let _ = s.write_all(b"X");
        }
        assert_eq!(request(&a, "GET", "/healthz", &[], b"").0, 200);
        std::thread::sleep(Duration::from_millis(100));
    }
    let (s, _, j) = post_pair(&a, None, T0, None);
    assert_eq!(s, 202, "{j}");
    // By now the head deadline has passed for every trickler: each was closed.
    std::thread::sleep(
        Duration::from_secs(1).saturating_sub(t0.elapsed()) + Duration::from_millis(500),
    );
    for mut s in tricklers {
        s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        let mut b = [0u8; 256];
        let _ = s.write_all(b"X");
        match s.read(&mut b) {
            Ok(n) => assert!(
                n == 0 || String::from_utf8_lossy(&b[..n]).starts_with("HTTP/1.1 408"),
                "{:?}",
                String::from_utf8_lossy(&b[..n])
            ),
            Err(e) => assert_ne!(e.kind(), std::io::ErrorKind::WouldBlock, "still open"),
        }
    }
    // A body at 1 byte per 200 ms: 408 once the 1 s grace has passed.
    let head = "POST /v1/pairs HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; boundary=b\r\nContent-Length: 100000\r\n\r\n";
    let mut slow = TcpStream::connect(&a).unwrap();
    slow.write_all(head.as_bytes()).unwrap();
    slow.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
    let mut answer = Vec::new();
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(5) {
        let _ = slow.write_all(b"-");
        let mut b = [0u8; 4096];
        match slow.read(&mut b) {
            Ok(0) => break,
            Ok(n) => answer.extend_from_slice(&b[..n]),
            Err(_) => {}
        }
        if !answer.is_empty() {
            break;
        }
    }
    let answer = String::from_utf8_lossy(&answer);
    assert!(answer.starts_with("HTTP/1.1 408"), "{answer}");
    assert!(t.elapsed() < Duration::from_secs(3), "{:?}", t.elapsed());
    // Two uploads in flight (heads sent, bodies pending): a third is refused at once.
    let held: Vec<TcpStream> = (0..2)
        .map(|_| {
            let mut s = TcpStream::connect(&a).unwrap();
            s.write_all(head.as_bytes()).unwrap();
            s
        })
        .collect();
    std::thread::sleep(Duration::from_millis(200));
    let t = Instant::now();
    let (code, hs, _) = post_pair(&a, None, T0 + 1, None);
    assert_eq!(code, 503);
    assert!(hs.iter().any(|(k, v)| k == "retry-after" && v == "1"), "{hs:?}");
    assert!(t.elapsed() < Duration::from_millis(500), "{:?}", t.elapsed());
    drop(held);
    // Connections up to the limit, then one more: refused with 503 without waiting.
    std::thread::sleep(Duration::from_millis(200));
    let open: Vec<TcpStream> = (0..48).map(|_| TcpStream::connect(&a).unwrap()).collect();
    std::thread::sleep(Duration::from_millis(200));
    let (codes, closed) = exchange(&a, b"", Duration::from_millis(500));
    assert_eq!((codes, closed), (vec![503], true));
    drop(open);
    // The server sees the closes as they come: wait until a connection is admitted again.
    let t = Instant::now();
    while request(&a, "GET", "/healthz", &[], b"").0 != 200 {
        assert!(t.elapsed() < Duration::from_secs(5));
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(metric(&a, "uw_connections_refused_total") >= 1);
    assert!(metric(&a, "uw_overloaded_total") >= 1);
    assert_eq!(metric(&a, "uw_bad_requests_total{reason=\"too_slow\"}"), 1);
    drop(srv);
    std::fs::remove_dir_all(&out).ok();
}

/// The peak resident memory of a process, kB (Linux).
fn peak_rss_kb(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}

#[test]
fn a_png_claiming_a_huge_size_is_refused_from_its_header() {
    // Properties: both views claim 16000x16000 pixels in their headers: the answer is 400
    // size_mismatch naming both sizes, given from the header (nothing decoded: the server's
    // peak resident memory grows by less than 16 MB, where decoding one such image takes
    // 256 MB), and the server goes on accepting pairs. benches/serve_faults.py measures the
    // goal (a real 250 kB bomb, peak below 3 RGB frames above idle) on a release build.
    let out = scratch::scratch_dir("bomb");
    let srv = Server::start(&out, &["--no-live"]);
    let a = srv.addr.clone();
    assert_eq!(request(&a, "GET", "/healthz", &[], b"").0, 200);
    let idle = peak_rss_kb(srv.child.id());
    let mut bomb = scene().left.clone();
    bomb[16..20].copy_from_slice(&16_000u32.to_be_bytes());
    bomb[20..24].copy_from_slice(&16_000u32.to_be_bytes());
    bomb.extend(std::iter::repeat_n(0u8, 250_000));
    let fields = vec![
        ("left", Some("l.png"), bomb.clone()),
        ("right", Some("r.png"), bomb),
        ("left_stamp_ns", None, b"1".to_vec()),
        ("right_stamp_ns", None, b"1".to_vec()),
    ];
    let (s, _, j) = post_pair(&a, None, 0, Some(fields));
    assert_eq!(s, 400, "{j}");
    let e = j["error"].as_str().unwrap();
    assert!(e.contains("16000x16000") && e.contains("160x120"), "{e}");
    let grown = peak_rss_kb(srv.child.id()).saturating_sub(idle);
    assert!(grown < 16 << 10, "peak resident memory grew by {grown} kB");
    assert_eq!(metric(&a, "uw_bad_requests_total{reason=\"size_mismatch\"}"), 1);
    let (s, _, j) = post_pair(&a, None, T0, None);
    assert_eq!(s, 202, "{j}");
    drop(srv);
    std::fs::remove_dir_all(&out).ok();
}

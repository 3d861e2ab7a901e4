//! `uw-recon serve`: the ingest server (`crate::server`).
//!
//! ```sh
//! uw-recon serve --rig rig.json --out session/                      # 127.0.0.1:8080, live view on 127.0.0.1:8765
//! uw-recon serve --rig rig.json --out session/ --replay seq.mcap --rate 1.0
//! uw-recon serve --listen 0.0.0.0:8080 --token "$TOKEN" --rig rig.json --out session/
//! ```
//!
//! Endpoints: `POST /v1/pairs` (multipart: `left`, `right` PNG or raw, `left_stamp_ns`,
//! `right_stamp_ns`, optional masks; `202 {"id": N}` once journaled, `429`/`503` with
//! `Retry-After`), `GET /v1/pairs/{id}`, `GET /v1/status`, `GET /metrics` (Prometheus text),
//! `GET /healthz`. With `--token`, every request needs `Authorization: Bearer TOKEN`.
//! `--out` holds `journal/` and `recordings/`. The first line on stdout is a JSON object with
//! the addresses it listens on.

use anyhow::{Context, Result, bail};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;
use uw_capture::ingest::IngestRules;

/// Arguments of `uw-recon serve`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Address to listen on (loopback by default; any other address needs --token).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub listen: SocketAddr,
    /// Bearer token every request must carry (`Authorization: Bearer TOKEN`).
    #[arg(long)]
    pub token: Option<String>,
    /// Folder of the journal and the recordings (created if needed).
    #[arg(long)]
    pub out: PathBuf,
    /// Rig file (default: the --replay recording's rig; else required).
    #[arg(long)]
    pub rig: Option<PathBuf>,
    /// Pairs waiting or in processing at most; more get 429.
    #[arg(long, default_value_t = 16)]
    pub queue: usize,
    /// Workers reconstructing at once (they share the one thread pool).
    #[arg(long, default_value_t = 2)]
    pub workers: usize,
    /// Largest left/right stamp difference of a pair, milliseconds.
    #[arg(long, default_value_t = 10.0)]
    pub tolerance_ms: f64,
    /// Start a new recording after this many pairs.
    #[arg(long, default_value_t = 1000)]
    pub roll_pairs: u64,
    /// Start a new recording after this many megabytes.
    #[arg(long, default_value_t = 1024)]
    pub roll_mb: u64,
    /// Foxglove live WebSocket address (loopback; port 0 picks one).
    #[arg(long, default_value = "127.0.0.1:8765")]
    pub live: SocketAddr,
    /// No live WebSocket.
    #[arg(long)]
    pub no_live: bool,
    /// Replay this MCAP recording as if its pairs arrived live.
    #[arg(long)]
    pub replay: Option<PathBuf>,
    /// Replay speed (1.0: real time; 0: as fast as the queue takes them).
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Largest request body, megabytes (default: what two images and two masks of the rig's
    /// size can take).
    #[arg(long)]
    pub max_body_mb: Option<u64>,
    /// Open connections at most; one more is answered 503.
    #[arg(long, default_value_t = 1024)]
    pub max_connections: usize,
    /// Uploads (POST /v1/pairs being read, decoded or journaled) at most; one more is answered
    /// 503 at once.
    #[arg(long, default_value_t = 16)]
    pub max_inflight_posts: usize,
    /// Seconds for a request's head (also how long a kept-alive connection may idle).
    #[arg(long, default_value_t = 10.0)]
    pub head_timeout_s: f64,
    /// Slowest average upload once --head-timeout-s has passed, KiB/s (0: no minimum); slower
    /// gets 408.
    #[arg(long, default_value_t = 64)]
    pub min_body_rate_kib: u64,
    /// Memory for decoding uploaded images, megabytes (default: two pairs of the rig's size at
    /// 16 bits with their conversions).
    #[arg(long)]
    pub decode_budget_mb: Option<u64>,
    /// The recorded mesh keeps every n-th pixel.
    #[arg(long, default_value_t = 2)]
    pub mesh_step: u32,
    /// The pipeline: --preset, --config FILE.toml, --print-config and the stage flags (masks:
    /// the masks posted with a pair are used; --mask unet|none overrides).
    #[command(flatten)]
    pub pipeline: super::nets::PipelineArgs,
}

/// Runs the subcommand.
pub fn run(a: Args) -> Result<()> {
    let config = a.pipeline.config()?;
    if a.pipeline.print(&config, false)? {
        return Ok(());
    }
    if !a.listen.ip().is_loopback() && a.token.is_none() {
        bail!(
            "--listen {} is not a loopback address: give --token TOKEN (clients send `Authorization: Bearer TOKEN`)",
            a.listen
        );
    }
    if a.token.as_deref().is_some_and(|t| t.len() < 8 || !t.bytes().all(|b| b.is_ascii_graphic())) {
        bail!("--token must be at least 8 visible ASCII characters");
    }
    if !(a.rate.is_finite() && a.rate >= 0.0) {
        bail!("--rate must be >= 0 (1.0 is real time), got {}", a.rate);
    }
    if a.queue == 0 {
        bail!("--queue must be at least 1");
    }
    let rig = match (&a.rig, &a.replay) {
        (Some(p), _) => uw_core::Rig::load(p).with_context(|| format!("--rig {}", p.display()))?,
        (None, Some(r)) => rig_of_recording(r)?,
        (None, None) => {
            bail!("give --rig RIG.json (the calibration of the cameras whose pairs will arrive)")
        }
    };
    if let Some(p) = a.pipeline.mask_file() {
        bail!(
            "--mask {}: a mask file is for one pair (uw-recon reconstruct); use auto, unet, truth \
             or none",
            p.display()
        );
    }
    let pipeline = config.build()?;
    if !(a.head_timeout_s.is_finite() && a.head_timeout_s > 0.0) {
        bail!("--head-timeout-s must be > 0, got {}", a.head_timeout_s);
    }
    let size = rig.calibrations.first().map(|c| (c.left.width, c.left.height));
    let pixels = size.map(|(w, h)| w as u64 * h as u64);
    let limits = crate::server::Limits {
        max_connections: a.max_connections.max(1),
        max_inflight_posts: a.max_inflight_posts.max(1),
        max_body_bytes: match (a.max_body_mb, size) {
            (Some(mb), _) => mb.max(1) << 20,
            (None, Some(s)) => IngestRules::body_bytes_for(s),
            (None, None) => 64 << 20,
        },
        head_timeout: Duration::from_secs_f64(a.head_timeout_s),
        body_grace: Duration::from_secs_f64(a.head_timeout_s),
        min_body_rate: a.min_body_rate_kib << 10,
        decode_budget_bytes: match (a.decode_budget_mb, pixels) {
            (Some(mb), _) => mb.max(1) << 20,
            // Two pairs at worst: 16-bit RGBA images converted to RGB (2 x 11 bytes a pixel)
            // and 16-bit RGBA masks converted to grey (2 x 9).
            (None, Some(n)) => (2 * 40 * n).max(16 << 20),
            (None, None) => 256 << 20,
        },
    };
    let cfg = crate::server::Config {
        listen: a.listen,
        token: a.token,
        out: a.out,
        queue: a.queue,
        rig,
        pipeline,
        workers: a.workers.max(1),
        tolerance_ns: (a.tolerance_ms.max(0.0) * 1e6) as u64,
        roll_pairs: a.roll_pairs,
        roll_bytes: a.roll_mb.saturating_mul(1 << 20),
        live: (!a.no_live).then_some(a.live),
        replay: a.replay.map(|p| (p, a.rate)),
        limits,
        mesh_step: a.mesh_step.max(1),
    };
    crate::server::run(cfg)
}

/// The rig attached to (or calibrated in) a recording.
fn rig_of_recording(path: &std::path::Path) -> Result<uw_core::Rig> {
    let src = uw_capture::McapSource::open(path, Default::default())
        .with_context(|| format!("--replay {}", path.display()))?;
    for e in src.take(64) {
        if let uw_capture::SourceEvent::Rig(r) = e {
            return Ok(*r);
        }
    }
    bail!(
        "--replay {}: the recording has no rig.json attachment or calibration messages at its start; give --rig",
        path.display()
    )
}

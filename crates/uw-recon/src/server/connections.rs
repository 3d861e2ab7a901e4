//! The HTTP edge: connections and requests on `hyper` (HTTP/1.1) over tokio, and the limits
//! that keep a hostile or broken client from taking the server down.
//!
//! # Framing (hyper's, as RFC 9112 says)
//!
//! A body is framed by `Content-Length` or `Transfer-Encoding: chunked`; with both, chunked
//! wins and the connection is closed after the answer; two different lengths, a
//! `Transfer-Encoding` other than chunked, obs-fold header lines or whitespace before a colon
//! are answered `400` and the connection closed; pipelined requests are answered in order; a
//! body nobody reads (a `GET` with one) is skipped or the connection closed, never parsed as
//! the next request. An HTTP/1.1 request without exactly one `Host` is answered `400` here.
//!
//! # Limits
//!
//! - Connections: at most [`Limits::max_connections`] open; one more is answered `503` on the
//!   socket and closed.
//! - The head (request line and headers): complete within [`Limits::head_timeout`] of the
//!   connection opening or of the previous answer (so also the idle limit of a kept-alive
//!   connection), at most 64 headers in 16 KiB; else the connection is closed.
//! - `POST /v1/pairs` requests in flight (read, decoded, journaled): at most
//!   [`Limits::max_inflight_posts`] (`tower`'s concurrency limit, shedding load): one more is
//!   answered `503` with `Retry-After` at once, never queued. Other requests are not limited:
//!   `/healthz` answers while uploads are slow.
//! - A body: at most [`Limits::max_body_bytes`] (`413` from `Content-Length` before it is read,
//!   or as soon as a chunked body passes it), and no slower than [`Limits::min_body_rate`]
//!   bytes a second on average once [`Limits::body_grace`] has passed (`408`).
//! - The images: each checked from its PNG header as it arrives ([`uw_capture::ingest`]), then
//!   decoded only once the memory it needs is reserved from the decode budget
//!   ([`Limits::decode_budget_bytes`]); a request that cannot reserve it in 30 s gets `503`.
//!
//! A request refused before its body was read to the end has the rest skipped (up to 8 MiB or
//! 2 s, so the client reads the answer rather than a reset) or the connection closed.

use super::state::Shared;
use bytes::Bytes;
use futures_util::StreamExt;
use http_body_util::Full;
use hyper::body::{Body, Incoming};
use hyper::header::{self, HeaderValue};
use hyper::{Method, Request, Response, StatusCode, Version};
use hyper_util::rt::{TokioIo, TokioTimer};
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::io::AsyncWriteExt;
use uw_capture::ingest::{IngestError, Refusal, parse_query, read_form};

/// The limits of the HTTP edge (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Open connections at most.
    pub max_connections: usize,
    /// `POST /v1/pairs` requests being read, decoded or journaled at most.
    pub max_inflight_posts: usize,
    /// Largest body, bytes.
    pub max_body_bytes: u64,
    /// Time for the request head.
    pub head_timeout: Duration,
    /// Time before the body's minimum rate applies.
    pub body_grace: Duration,
    /// Minimum average body rate after the grace, bytes a second (0: none).
    pub min_body_rate: u64,
    /// Memory for images being decoded, bytes.
    pub decode_budget_bytes: u64,
}

impl Default for Limits {
    /// 1024 connections, 16 uploads, 64 MiB bodies, 10 s for the head, 64 KiB/s after 10 s,
    /// 256 MiB for decoding.
    fn default() -> Self {
        Limits {
            max_connections: 1024,
            max_inflight_posts: 16,
            max_body_bytes: 64 << 20,
            head_timeout: Duration::from_secs(10),
            body_grace: Duration::from_secs(10),
            min_body_rate: 64 << 10,
            decode_budget_bytes: 256 << 20,
        }
    }
}

type Resp = Response<Full<Bytes>>;
type BoxError = Box<dyn std::error::Error + Send + Sync>;

fn respond(status: u16, content_type: &str, body: Vec<u8>) -> Resp {
    let mut r = Response::new(Full::new(Bytes::from(body)));
    *r.status_mut() = StatusCode::from_u16(status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
    if let Ok(v) = HeaderValue::from_str(content_type) {
        r.headers_mut().insert(header::CONTENT_TYPE, v);
    }
    r
}

fn json(status: u16, v: &serde_json::Value) -> Resp {
    respond(status, "application/json", serde_json::to_vec_pretty(v).unwrap_or_default())
}

fn error(status: u16, msg: &str) -> Resp {
    json(status, &serde_json::json!({ "error": msg }))
}

fn with(mut r: Resp, name: header::HeaderName, value: impl ToString) -> Resp {
    if let Ok(v) = HeaderValue::from_str(&value.to_string()) {
        r.headers_mut().insert(name, v);
    }
    r
}

fn close(r: Resp) -> Resp {
    with(r, header::CONNECTION, "close")
}

/// One open connection, counted while it lives.
struct Counted(Arc<Shared>);

impl Drop for Counted {
    fn drop(&mut self) {
        self.0.connections.fetch_sub(1, Ordering::AcqRel);
    }
}

/// The `POST /v1/pairs` handler behind the concurrency limit (one semaphore shared by every
/// clone).
type PostService = tower::util::BoxCloneSyncService<Request<Incoming>, Resp, BoxError>;

fn post_service(shared: &Arc<Shared>) -> PostService {
    let s = shared.clone();
    let inner = tower::service_fn(move |req: Request<Incoming>| {
        let s = s.clone();
        async move { Ok::<_, BoxError>(post_pair(s, req).await) }
    });
    tower::util::BoxCloneSyncService::new(
        tower::ServiceBuilder::new()
            .concurrency_limit(shared.cfg.limits.max_inflight_posts.max(1))
            .service(inner),
    )
}

/// Runs an upload if the concurrency limit has room now, else answers `503` at once. This is
/// `tower`'s load shedding, done here rather than with its layer because the layer drops the
/// request: the body would go unread and the client, still sending it, would read a reset
/// instead of the `503`.
async fn shed_or_post(shared: &Shared, mut posts: PostService, req: Request<Incoming>) -> Resp {
    use tower::Service;
    match std::future::poll_fn(|cx| Poll::Ready(posts.poll_ready(cx))).await {
        Poll::Ready(Ok(())) => match posts.call(req).await {
            Ok(r) => r,
            Err(e) => error(500, &format!("{e}")),
        },
        Poll::Ready(Err(e)) => error(500, &format!("{e}")),
        Poll::Pending => {
            shared.metrics.overloaded.fetch_add(1, Ordering::Relaxed);
            let r = with(
                error(
                    503,
                    &format!(
                        "{} pairs are being uploaded already (--max-inflight-posts); retry",
                        shared.cfg.limits.max_inflight_posts
                    ),
                ),
                header::RETRY_AFTER,
                1,
            );
            let expects = expects_continue(req.headers());
            let body = LimitedBody::new(req.into_body(), &shared.cfg.limits);
            refuse(r, body, expects)
        }
    }
}

fn expects_continue(headers: &hyper::HeaderMap) -> bool {
    headers.get(header::EXPECT).is_some_and(|v| v.as_bytes().eq_ignore_ascii_case(b"100-continue"))
}

/// Accepts connections on `listener` until `stop` resolves, then lets the open ones finish
/// the answer they are writing (at most 2 s) and returns.
pub async fn serve(
    shared: Arc<Shared>,
    listener: std::net::TcpListener,
    stop: impl Future<Output = ()>,
) -> std::io::Result<()> {
    let listener = tokio::net::TcpListener::from_std(listener)?;
    let limits = shared.cfg.limits;
    let mut http = hyper::server::conn::http1::Builder::new();
    http.timer(TokioTimer::new())
        .header_read_timeout(limits.head_timeout)
        .max_headers(64)
        .max_buf_size(64 << 10)
        .keep_alive(true);
    let graceful = hyper_util::server::graceful::GracefulShutdown::new();
    let posts = post_service(&shared);
    let mut stop = std::pin::pin!(stop);
    loop {
        let (stream, _) = tokio::select! {
            r = listener.accept() => match r {
                Ok(c) => c,
                Err(e) => {
                    // Out of descriptors or memory: wait instead of spinning.
                    shared.set_error(format!("accept: {e}"));
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            _ = &mut stop => break,
        };
        if shared.connections.fetch_add(1, Ordering::AcqRel) >= limits.max_connections {
            shared.connections.fetch_sub(1, Ordering::AcqRel);
            shared.metrics.connections_refused.fetch_add(1, Ordering::Relaxed);
            shared.metrics.response(503);
            tokio::spawn(refuse_connection(stream));
            continue;
        }
        let counted = Counted(shared.clone());
        let _ = stream.set_nodelay(true);
        let s = shared.clone();
        let posts = posts.clone();
        let service = hyper::service::service_fn(move |req| {
            let (s, posts) = (s.clone(), posts.clone());
            async move {
                let r = route(&s, posts, req).await;
                s.metrics.response(r.status().as_u16());
                Ok::<_, std::convert::Infallible>(r)
            }
        });
        let conn = graceful.watch(http.serve_connection(TokioIo::new(stream), service));
        tokio::spawn(async move {
            let _counted = counted;
            let _ = conn.await;
        });
    }
    drop(listener);
    let _ = tokio::time::timeout(Duration::from_secs(2), graceful.shutdown()).await;
    Ok(())
}

/// Answers a connection beyond the limit with `503` and closes it.
async fn refuse_connection(mut s: tokio::net::TcpStream) {
    let body = br#"{"error":"too many open connections; retry"}"#;
    let head = format!(
        "HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\nContent-Length: {}\r\nRetry-After: 1\r\nConnection: close\r\n\r\n",
        body.len()
    );
    let _ = tokio::time::timeout(Duration::from_secs(1), async {
        s.write_all(head.as_bytes()).await?;
        s.write_all(body).await?;
        s.shutdown().await
    })
    .await;
}

/// Constant-time comparison of the presented token.
fn token_ok(req: &Request<Incoming>, token: &Option<String>) -> bool {
    let Some(t) = token else { return true };
    let Some(given) = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
    else {
        return false;
    };
    let (a, b) = (given.as_bytes(), t.as_bytes());
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

async fn route(shared: &Arc<Shared>, posts: PostService, req: Request<Incoming>) -> Resp {
    let m = &shared.metrics;
    let hosts = req.headers().get_all(header::HOST).iter().count();
    if hosts > 1 || (hosts == 0 && req.version() == Version::HTTP_11) {
        m.bad_request("malformed");
        return close(error(
            400,
            "an HTTP/1.1 request needs exactly one Host header (RFC 9112, section 3.2)",
        ));
    }
    if !token_ok(&req, &shared.cfg.token) {
        m.bad_request("unauthorized");
        return with(
            error(401, "missing or wrong token: send `Authorization: Bearer TOKEN`"),
            header::WWW_AUTHENTICATE,
            "Bearer",
        );
    }
    let path = req.uri().path().to_string();
    match (req.method(), path.as_str()) {
        (&Method::GET, "/healthz") => respond(200, "text/plain", b"ok\n".to_vec()),
        (&Method::GET, "/metrics") => {
            let gauges = [
                (
                    "uw_connections_open",
                    "Open connections.",
                    shared.connections.load(Ordering::Relaxed) as f64,
                ),
                (
                    "uw_posts_in_flight",
                    "POST /v1/pairs requests being read, decoded or journaled.",
                    shared.posts_in_flight.load(Ordering::Relaxed) as f64,
                ),
            ];
            respond(200, "text/plain; version=0.0.4", m.render(&gauges).into_bytes())
        }
        (&Method::GET, "/v1/status") => json(200, &status_json(shared)),
        (&Method::POST, "/v1/pairs") => shed_or_post(shared, posts, req).await,
        (&Method::GET, p) if p.starts_with("/v1/pairs/") => {
            let Ok(id) = p["/v1/pairs/".len()..].parse::<u64>() else {
                m.bad_request("bad_id");
                return error(400, "a pair id is a whole number: GET /v1/pairs/{id}");
            };
            let s = shared.clone();
            match tokio::task::spawn_blocking(move || s.pair_state(id)).await {
                Ok(Ok(Some(st))) => json(200, &st.to_json(id)),
                Ok(Ok(None)) => json(
                    404,
                    &serde_json::json!({"id": id, "error": "no pair with this id was accepted"}),
                ),
                Ok(Err(e)) => error(500, &format!("{e:#}")),
                Err(e) => error(500, &format!("{e}")),
            }
        }
        (_, "/healthz" | "/metrics" | "/v1/status" | "/v1/pairs") => {
            m.bad_request("method");
            error(405, &format!("{} is not allowed on {path}", req.method()))
        }
        _ => {
            m.bad_request("not_found");
            error(
                404,
                &format!("no such endpoint {path}; see /v1/status, /v1/pairs, /metrics, /healthz"),
            )
        }
    }
}

fn status_json(shared: &Shared) -> serde_json::Value {
    let m = &shared.metrics;
    let g = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
    let last = shared.last_error.lock().unwrap_or_else(|p| p.into_inner()).clone();
    let (live, finished) = shared.states.lock().unwrap_or_else(|p| p.into_inner()).sizes();
    let budget_kib = shared.cfg.limits.decode_budget_bytes.div_ceil(1024);
    serde_json::json!({
        "queue_depth": shared.depth.load(Ordering::Relaxed),
        "queue_capacity": shared.cfg.queue,
        "accepted": g(&m.accepted),
        "processed": g(&m.processed),
        "failed": g(&m.failed),
        "rejected_queue_full": g(&m.rejected_full),
        "rejected_unavailable": g(&m.rejected_unavailable),
        "recovered_from_journal": g(&m.recovered),
        "replayed": g(&m.replayed),
        "pairs_per_second": shared.rate(),
        "recording": shared.recorder.lock().unwrap_or_else(|p| p.into_inner()).current_name(),
        "draining": shared.draining.load(Ordering::Relaxed),
        "uptime_s": shared.started.elapsed().as_secs_f64(),
        "connections": shared.connections.load(Ordering::Relaxed),
        "posts_in_flight": shared.posts_in_flight.load(Ordering::Relaxed),
        "decode_budget_free_kib": shared.decode_budget.available_permits(),
        "decode_budget_kib": budget_kib,
        "states_in_memory": {"unfinished": live, "finished": finished},
        "last_error": last.map(|(t, e)| serde_json::json!({"seconds_ago": t.elapsed().as_secs_f64(), "error": e})),
        "matcher": shared.cfg.pipeline.estimator.name(),
        "approximation_message": shared.approximation,
    })
}

/// A request body as a stream of chunks, under the body limit and the minimum rate.
struct LimitedBody {
    inner: Incoming,
    received: u64,
    limit: u64,
    start: tokio::time::Instant,
    grace: Duration,
    min_rate: u64,
    sleep: Pin<Box<tokio::time::Sleep>>,
    done: bool,
}

impl LimitedBody {
    fn new(inner: Incoming, limits: &Limits) -> Self {
        let start = tokio::time::Instant::now();
        let mut b = LimitedBody {
            inner,
            received: 0,
            limit: limits.max_body_bytes,
            start,
            grace: limits.body_grace,
            min_rate: limits.min_body_rate,
            sleep: Box::pin(tokio::time::sleep_until(start)),
            done: false,
        };
        let d = b.deadline();
        b.sleep.as_mut().reset(d);
        b
    }

    /// When the next byte is due: the grace, then `received + 1` bytes at the minimum rate.
    fn deadline(&self) -> tokio::time::Instant {
        if self.min_rate == 0 {
            return self.start + Duration::from_secs(86_400 * 365);
        }
        self.start
            + self.grace
            + Duration::from_secs_f64((self.received + 1) as f64 / self.min_rate as f64)
    }

    fn fail(&mut self, e: IngestError) -> Poll<Option<Result<Bytes, IngestError>>> {
        self.done = true;
        Poll::Ready(Some(Err(e)))
    }
}

impl futures_util::Stream for LimitedBody {
    type Item = Result<Bytes, IngestError>;

    fn poll_next(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Self::Item>> {
        let this = &mut *self;
        if this.done {
            return Poll::Ready(None);
        }
        loop {
            match Pin::new(&mut this.inner).poll_frame(cx) {
                Poll::Ready(Some(Ok(frame))) => {
                    let Ok(data) = frame.into_data() else { continue }; // trailers
                    this.received += data.len() as u64;
                    if this.received > this.limit {
                        return this.fail(IngestError::new(
                            Refusal::TooLarge,
                            format!(
                                "the body is larger than the limit of {} bytes (--max-body-mb)",
                                this.limit
                            ),
                        ));
                    }
                    let d = this.deadline();
                    this.sleep.as_mut().reset(d);
                    return Poll::Ready(Some(Ok(data)));
                }
                Poll::Ready(Some(Err(e))) => {
                    return this.fail(IngestError::new(
                        Refusal::Io,
                        format!("the body could not be read: {e}"),
                    ));
                }
                Poll::Ready(None) => {
                    this.done = true;
                    return Poll::Ready(None);
                }
                Poll::Pending => {
                    if this.sleep.as_mut().poll(cx).is_ready() {
                        let (rate, grace) = (this.min_rate >> 10, this.grace.as_secs_f64());
                        return this.fail(IngestError::new(
                            Refusal::TooSlow,
                            format!(
                                "the body arrived slower than {rate} KiB/s on average after {grace:.0} s ({} bytes so far); send it at once (--min-body-rate-kib)",
                                this.received
                            ),
                        ));
                    }
                    return Poll::Pending;
                }
            }
        }
    }
}

/// Reads what is left of a refused body (at most 8 MiB, 2 s): `true` if it ended, so the
/// connection can stay open.
async fn skip_rest(body: &mut LimitedBody) -> bool {
    let mut left = 8u64 << 20;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(2);
    loop {
        match tokio::time::timeout_at(deadline, body.next()).await {
            Ok(None) => return true,
            Ok(Some(Ok(chunk))) if (chunk.len() as u64) < left => left -= chunk.len() as u64,
            _ => return false,
        }
    }
}

/// Answers `r` now and skips the rest of the body in the background (see [`skip_rest`]; a
/// client waiting for `100 Continue` is not asked for it): a client that sends its body before
/// reading the answer reads the answer instead of a reset. If the rest does not end within the
/// bounds, hyper closes the connection.
fn refuse(r: Resp, body: LimitedBody, expects_continue: bool) -> Resp {
    if !expects_continue {
        tokio::spawn(async move {
            let mut body = body;
            skip_rest(&mut body).await;
        });
    }
    r
}

/// Counts a POST in flight while it lives.
struct InFlight(Arc<Shared>);

impl Drop for InFlight {
    fn drop(&mut self) {
        self.0.posts_in_flight.fetch_sub(1, Ordering::AcqRel);
    }
}

/// `POST /v1/pairs`: refuse early when the queue is full or the body too large, read and check
/// the form as it arrives, decode it within the budget, journal it, answer `202`.
async fn post_pair(shared: Arc<Shared>, req: Request<Incoming>) -> Resp {
    shared.posts_in_flight.fetch_add(1, Ordering::AcqRel);
    let _in_flight = InFlight(shared.clone());
    let m = &shared.metrics;
    let limits = shared.cfg.limits;
    let length = req.body().size_hint().exact();
    let (parts, body) = req.into_parts();
    let expects_continue = expects_continue(&parts.headers);
    let mut body = LimitedBody::new(body, &limits);
    if shared.draining.load(Ordering::Acquire) {
        let r = error(503, "the server is shutting down; send the pair to the next instance");
        return refuse(with(r, header::RETRY_AFTER, 5), body, expects_continue);
    }
    // Refused before the body is read: a client that waits for `100 Continue` learns it
    // without sending the images.
    if shared.queue_full() {
        m.rejected_full.fetch_add(1, Ordering::Relaxed);
        let r = error(429, &format!("the queue is full ({} pairs); retry later", shared.cfg.queue));
        return refuse(with(r, header::RETRY_AFTER, shared.retry_after()), body, expects_continue);
    }
    if let Some(n) = length.filter(|&n| n > limits.max_body_bytes) {
        m.bad_request("too_large");
        let r = error(
            413,
            &format!(
                "the body of {n} bytes is larger than the limit of {} bytes (--max-body-mb)",
                limits.max_body_bytes
            ),
        );
        return refuse(r, body, expects_continue);
    }
    let query = match parse_query(parts.uri.query().unwrap_or("")) {
        Ok(q) => q,
        Err(e) => {
            m.bad_request(e.label());
            return refuse(error(e.status(), &e.message), body, expects_continue);
        }
    };
    let content_type =
        parts.headers.get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).map(str::to_owned);
    let rules = shared.ingest_rules();
    let form = match read_form(&mut body, content_type.as_deref(), &query, &rules).await {
        Ok(f) => f,
        Err(e) => {
            m.bad_request(e.label());
            let r = error(e.status(), &e.message);
            // The body itself failed (too slow, too large, broken): nothing more to read.
            if e.kind.body_failed() {
                return close(r);
            }
            return refuse(r, body, expects_continue);
        }
    };
    drop(body);
    // Memory for decoding, reserved before it is allocated.
    let kib = form.decoded_bytes().div_ceil(1024);
    let budget_kib = limits.decode_budget_bytes.div_ceil(1024);
    if kib > budget_kib {
        m.bad_request("too_large");
        return error(
            413,
            &format!(
                "decoding these images takes {} MiB, more than the decode budget of {} MiB (--decode-budget-mb)",
                kib >> 10,
                budget_kib >> 10
            ),
        );
    }
    let permit = match tokio::time::timeout(
        Duration::from_secs(30),
        shared.decode_budget.acquire_many(kib as u32),
    )
    .await
    {
        Ok(Ok(p)) => p,
        _ => {
            m.overloaded.fetch_add(1, Ordering::Relaxed);
            return with(
                error(503, "the decode budget stayed full for 30 s; retry"),
                header::RETRY_AFTER,
                2,
            );
        }
    };
    let pair = match tokio::task::spawn_blocking(move || form.decode()).await {
        Ok(Ok(p)) => p,
        Ok(Err(e)) => {
            m.bad_request(e.label());
            return error(e.status(), &e.message);
        }
        Err(e) => return error(500, &format!("decoding failed: {e}")),
    };
    let s = shared.clone();
    let admitted = tokio::task::spawn_blocking(move || s.admit(Arc::new(pair))).await;
    drop(permit);
    match admitted {
        Ok(Ok(id)) => json(
            202,
            &serde_json::json!({"id": id, "status": "queued", "url": format!("/v1/pairs/{id}")}),
        ),
        Ok(Err((code, msg))) => with(error(code, &msg), header::RETRY_AFTER, shared.retry_after()),
        Err(e) => error(500, &format!("journaling failed: {e}")),
    }
}

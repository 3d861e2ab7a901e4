//! A small, strict HTTP/1.1 request parser (what the ingest server needs, no more) and
//! `multipart/form-data` bodies.
//!
//! - The head (request line and headers) is read up to [`HttpLimits::max_head_bytes`] and at
//!   most [`HttpLimits::max_headers`] headers; lines end in CRLF (a bare LF is accepted).
//!   Methods are tokens, targets start with `/`, versions are `HTTP/1.0` or `HTTP/1.1`; header
//!   names are tokens (lower-cased here), values are visible ASCII, space and tab.
//! - The body is exactly `Content-Length` bytes (one value; several must agree), at most
//!   [`HttpLimits::max_body_bytes`], refused before it is read. `Transfer-Encoding` is refused
//!   (501): send a length.
//! - The caller reads the head first ([`read_head`]), decides (authentication, size, `Expect:
//!   100-continue`), then reads the body ([`read_body`]).
//!
//! Every failure is an [`HttpError`] with the status to answer and a reason; nothing panics on
//! any input (fuzzed: `examples/fuzz.rs http`).

use std::io::{BufRead, Read, Write};

/// Limits of the parser.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HttpLimits {
    /// Request line + headers, bytes.
    pub max_head_bytes: usize,
    /// Headers.
    pub max_headers: usize,
    /// Body, bytes.
    pub max_body_bytes: usize,
    /// Parts of a multipart body.
    pub max_parts: usize,
}

impl Default for HttpLimits {
    /// 16 KiB head, 64 headers, 64 MiB body, 16 parts.
    fn default() -> Self {
        HttpLimits {
            max_head_bytes: 16 << 10,
            max_headers: 64,
            max_body_bytes: 64 << 20,
            max_parts: 16,
        }
    }
}

/// Why a request could not be read; [`HttpError::status`] is the answer to send.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HttpError {
    /// The connection closed before a request started (not an error to answer).
    Closed,
    /// Malformed request (400).
    BadRequest(String),
    /// The head is above the limit (431).
    HeadTooLarge(usize),
    /// The body is above the limit (413).
    BodyTooLarge {
        /// Its declared length.
        length: u64,
        /// The limit.
        limit: usize,
    },
    /// A body without `Content-Length` (411).
    LengthRequired,
    /// A feature we do not implement (501).
    NotImplemented(String),
    /// The socket failed or timed out mid-request (408 where an answer can still be sent).
    Io(String),
}

impl HttpError {
    /// The status code to answer with.
    pub fn status(&self) -> u16 {
        match self {
            HttpError::Closed => 400,
            HttpError::BadRequest(_) => 400,
            HttpError::HeadTooLarge(_) => 431,
            HttpError::BodyTooLarge { .. } => 413,
            HttpError::LengthRequired => 411,
            HttpError::NotImplemented(_) => 501,
            HttpError::Io(_) => 408,
        }
    }

    /// A short label for metrics (`uw_bad_requests_total{reason=...}`).
    pub fn label(&self) -> &'static str {
        match self {
            HttpError::Closed => "closed",
            HttpError::BadRequest(_) => "malformed",
            HttpError::HeadTooLarge(_) => "head_too_large",
            HttpError::BodyTooLarge { .. } => "too_large",
            HttpError::LengthRequired => "length_required",
            HttpError::NotImplemented(_) => "not_implemented",
            HttpError::Io(_) => "io",
        }
    }
}

impl std::fmt::Display for HttpError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            HttpError::Closed => write!(f, "connection closed"),
            HttpError::BadRequest(r) => write!(f, "bad request: {r}"),
            HttpError::HeadTooLarge(n) => write!(f, "request head is larger than {n} bytes"),
            HttpError::BodyTooLarge { length, limit } => write!(
                f,
                "request body of {length} bytes is larger than the limit of {limit} bytes"
            ),
            HttpError::LengthRequired => write!(f, "a request body needs a Content-Length header"),
            HttpError::NotImplemented(r) => write!(f, "not implemented: {r}"),
            HttpError::Io(r) => write!(f, "connection error: {r}"),
        }
    }
}

impl std::error::Error for HttpError {}

/// A request's method, target and headers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Head {
    /// Method (`GET`, `POST`, ...).
    pub method: String,
    /// Path of the target (before `?`), still percent-encoded.
    pub path: String,
    /// Query parameters, percent-decoded.
    pub query: Vec<(String, String)>,
    /// Minor version: `0` for HTTP/1.0, `1` for HTTP/1.1.
    pub minor: u8,
    /// Headers in order, names lower-cased.
    pub headers: Vec<(String, String)>,
    /// The body length (`Content-Length`, 0 without one).
    pub content_length: u64,
}

impl Head {
    /// The first header called `name` (lower case).
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers.iter().find(|(k, _)| k == name).map(|(_, v)| v.as_str())
    }

    /// The first query parameter called `name`.
    pub fn query(&self, name: &str) -> Option<&str> {
        self.query.iter().find(|(k, _)| k == name).map(|(_, v)| v.as_str())
    }

    /// Whether the connection stays open after the answer (HTTP/1.1 unless `Connection: close`;
    /// HTTP/1.0 only with `Connection: keep-alive`).
    pub fn keep_alive(&self) -> bool {
        let c = self.header("connection").map(|v| v.to_ascii_lowercase());
        match self.minor {
            0 => c.as_deref().is_some_and(|v| v.split(',').any(|t| t.trim() == "keep-alive")),
            _ => !c.as_deref().is_some_and(|v| v.split(',').any(|t| t.trim() == "close")),
        }
    }

    /// Whether the client waits for `100 Continue` before sending the body.
    pub fn expects_continue(&self) -> bool {
        self.minor >= 1
            && self.header("expect").is_some_and(|v| v.eq_ignore_ascii_case("100-continue"))
    }
}

fn is_tchar(b: u8) -> bool {
    b.is_ascii_alphanumeric() || b"!#$%&'*+-.^_`|~".contains(&b)
}

/// Percent-decodes a query component (`+` is a space); `None` for a bad escape or non-UTF-8.
pub fn percent_decode(s: &str) -> Option<String> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'%' => {
                let h = b.get(i + 1..i + 3)?;
                let hex = |c: u8| (c as char).to_digit(16);
                out.push((hex(h[0])? * 16 + hex(h[1])?) as u8);
                i += 3;
            }
            b'+' => {
                out.push(b' ');
                i += 1;
            }
            c => {
                out.push(c);
                i += 1;
            }
        }
    }
    String::from_utf8(out).ok()
}

/// Parses a complete head (the bytes up to and including the blank line).
pub fn parse_head(head: &[u8], limits: &HttpLimits) -> Result<Head, HttpError> {
    let bad = |r: &str| HttpError::BadRequest(r.to_string());
    let text = std::str::from_utf8(head).map_err(|_| bad("the request head is not ASCII"))?;
    let mut lines = text.split('\n').map(|l| l.strip_suffix('\r').unwrap_or(l));
    let request_line = lines.next().ok_or_else(|| bad("empty request"))?;
    let mut parts = request_line.split(' ');
    let (Some(method), Some(target), Some(version), None) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return Err(bad("the request line must be `METHOD /path HTTP/1.1`"));
    };
    if method.is_empty() || !method.bytes().all(is_tchar) {
        return Err(bad("the method is not a token"));
    }
    let minor = match version {
        "HTTP/1.1" => 1,
        "HTTP/1.0" => 0,
        v if v.starts_with("HTTP/") => {
            return Err(HttpError::NotImplemented(format!(
                "HTTP version {:?}; use HTTP/1.1",
                v.chars().take(16).collect::<String>()
            )));
        }
        _ => return Err(bad("the request line must end in HTTP/1.1")),
    };
    if !target.starts_with('/') || !target.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(bad("the target must be a path starting with /"));
    }
    let (path, query) = target.split_once('?').unwrap_or((target, ""));
    let mut q = Vec::new();
    for kv in query.split('&').filter(|s| !s.is_empty()) {
        let (k, v) = kv.split_once('=').unwrap_or((kv, ""));
        let (Some(k), Some(v)) = (percent_decode(k), percent_decode(v)) else {
            return Err(bad("a query parameter has a bad percent escape"));
        };
        q.push((k, v));
    }
    let mut headers = Vec::new();
    let mut content_length: Option<u64> = None;
    for line in lines {
        if line.is_empty() {
            break;
        }
        if headers.len() >= limits.max_headers {
            return Err(HttpError::HeadTooLarge(limits.max_head_bytes));
        }
        let (name, value) =
            line.split_once(':').ok_or_else(|| bad("a header line has no colon"))?;
        if name.is_empty() || !name.bytes().all(is_tchar) {
            return Err(bad("a header name is not a token (no spaces before the colon)"));
        }
        let value = value.trim_matches([' ', '\t']);
        if !value.bytes().all(|b| b == b'\t' || (b' '..=b'~').contains(&b)) {
            return Err(bad("a header value has control characters"));
        }
        let name = name.to_ascii_lowercase();
        if name == "content-length" {
            if value.is_empty() || value.len() > 19 || !value.bytes().all(|b| b.is_ascii_digit()) {
                return Err(bad("Content-Length is not a number"));
            }
            let n: u64 = value.parse().map_err(|_| bad("Content-Length is not a number"))?;
            if content_length.is_some_and(|c| c != n) {
                return Err(bad("two different Content-Length headers"));
            }
            content_length = Some(n);
        }
        if name == "transfer-encoding" {
            return Err(HttpError::NotImplemented(
                "Transfer-Encoding (chunked bodies); send the body with a Content-Length".into(),
            ));
        }
        headers.push((name, value.to_string()));
    }
    let content_length = content_length.unwrap_or(0);
    if content_length > limits.max_body_bytes as u64 {
        return Err(HttpError::BodyTooLarge {
            length: content_length,
            limit: limits.max_body_bytes,
        });
    }
    Ok(Head {
        method: method.to_string(),
        path: path.to_string(),
        query: q,
        minor,
        headers,
        content_length,
    })
}

/// Reads a head from `r`: bytes up to the blank line, at most `max_head_bytes`. Leading empty
/// lines (between kept-alive requests) are skipped.
pub fn read_head<R: BufRead>(r: &mut R, limits: &HttpLimits) -> Result<Head, HttpError> {
    let mut head = Vec::with_capacity(1024);
    loop {
        let buf = match r.fill_buf() {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => {
                return Err(if head.is_empty() {
                    HttpError::Closed
                } else {
                    HttpError::Io(e.to_string())
                });
            }
        };
        if buf.is_empty() {
            return Err(if head.is_empty() {
                HttpError::Closed
            } else {
                HttpError::BadRequest("the connection closed inside the request head".into())
            });
        }
        // Take bytes up to the end of the head, if it is in this buffer.
        let mut used = 0;
        let mut done = false;
        let mut too_large = false;
        for &b in buf {
            used += 1;
            if head.is_empty() && (b == b'\r' || b == b'\n') {
                continue;
            }
            head.push(b);
            if head.ends_with(b"\r\n\r\n") || head.ends_with(b"\n\n") {
                done = true;
                break;
            }
            if head.len() > limits.max_head_bytes {
                too_large = true;
                break;
            }
        }
        r.consume(used);
        if too_large {
            return Err(HttpError::HeadTooLarge(limits.max_head_bytes));
        }
        if done {
            return parse_head(&head, limits);
        }
    }
}

/// Reads the body of `head` (exactly `Content-Length` bytes, already checked against the limit).
pub fn read_body<R: Read>(r: &mut R, head: &Head) -> Result<Vec<u8>, HttpError> {
    let n = head.content_length as usize;
    let mut body = Vec::new();
    // Grow as bytes arrive: a client that claims 60 MB and sends 10 costs 10.
    let got = r.take(n as u64).read_to_end(&mut body).map_err(|e| HttpError::Io(e.to_string()))?;
    if got != n {
        return Err(HttpError::BadRequest(format!("the body ended after {got} of its {n} bytes")));
    }
    Ok(body)
}

/// One part of a `multipart/form-data` body.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Part {
    /// The form field name.
    pub name: String,
    /// The file name, if any.
    pub filename: Option<String>,
    /// The part's content type, if given.
    pub content_type: Option<String>,
    /// Byte range of the content in the body.
    pub range: std::ops::Range<usize>,
}

/// The `boundary` of a `multipart/form-data` content type.
pub fn multipart_boundary(content_type: &str) -> Result<String, HttpError> {
    let bad = |r: &str| HttpError::BadRequest(r.to_string());
    let mut it = content_type.split(';');
    if !it.next().unwrap_or("").trim().eq_ignore_ascii_case("multipart/form-data") {
        return Err(bad(
            "the body must be multipart/form-data (e.g. curl -F left=@left.png -F right=@right.png)",
        ));
    }
    for p in it {
        if let Some((k, v)) = p.split_once('=')
            && k.trim().eq_ignore_ascii_case("boundary")
        {
            let v = v.trim().trim_matches('"');
            if v.is_empty() || v.len() > 70 {
                return Err(bad("the multipart boundary must be 1 to 70 characters"));
            }
            return Ok(v.to_string());
        }
    }
    Err(bad("multipart/form-data without a boundary"))
}

fn find(hay: &[u8], needle: &[u8], from: usize) -> Option<usize> {
    if needle.is_empty() || from > hay.len() {
        return None;
    }
    hay[from..].windows(needle.len()).position(|w| w == needle).map(|p| p + from)
}

/// A `name="value"` parameter of a `Content-Disposition` header.
fn disposition_param(v: &str, key: &str) -> Option<String> {
    v.split(';').skip(1).find_map(|p| {
        let (k, val) = p.split_once('=')?;
        (k.trim().eq_ignore_ascii_case(key)).then(|| val.trim().trim_matches('"').to_string())
    })
}

/// Splits a `multipart/form-data` body into its parts (at most `limits.max_parts`).
pub fn parse_multipart(
    body: &[u8],
    boundary: &str,
    limits: &HttpLimits,
) -> Result<Vec<Part>, HttpError> {
    let bad = |r: String| HttpError::BadRequest(format!("multipart body: {r}"));
    let delim = format!("--{boundary}");
    let d = delim.as_bytes();
    let mut pos = find(body, d, 0).ok_or_else(|| bad("no boundary line".into()))?;
    let mut parts = Vec::new();
    loop {
        pos += d.len();
        if body.get(pos..pos + 2) == Some(b"--") {
            return Ok(parts); // closing delimiter
        }
        // The rest of the delimiter line.
        let eol =
            find(body, b"\n", pos).ok_or_else(|| bad("a boundary line does not end".into()))?;
        pos = eol + 1;
        if parts.len() >= limits.max_parts {
            return Err(bad(format!("more than {} parts", limits.max_parts)));
        }
        // Part headers up to a blank line.
        let mut name = None;
        let mut filename = None;
        let mut content_type = None;
        let mut headers = 0;
        loop {
            let eol =
                find(body, b"\n", pos).ok_or_else(|| bad("part headers do not end".into()))?;
            let line = &body[pos..eol];
            let line = line.strip_suffix(b"\r").unwrap_or(line);
            pos = eol + 1;
            if line.is_empty() {
                break;
            }
            headers += 1;
            if headers > 16 || line.len() > 4096 {
                return Err(bad("part headers too long".into()));
            }
            let line =
                std::str::from_utf8(line).map_err(|_| bad("a part header is not text".into()))?;
            let (k, v) =
                line.split_once(':').ok_or_else(|| bad("a part header has no colon".into()))?;
            if k.trim().eq_ignore_ascii_case("content-disposition") {
                name = disposition_param(v, "name");
                filename = disposition_param(v, "filename");
            } else if k.trim().eq_ignore_ascii_case("content-type") {
                content_type = Some(v.trim().to_string());
            }
        }
        let next = find(body, format!("\r\n{delim}").as_bytes(), pos)
            .or_else(|| find(body, format!("\n{delim}").as_bytes(), pos))
            .ok_or_else(|| bad("a part does not end with the boundary".into()))?;
        let name = name.ok_or_else(|| bad("a part has no Content-Disposition name".into()))?;
        parts.push(Part { name, filename, content_type, range: pos..next });
        pos = find(body, d, next).expect("found above");
    }
}

/// The reason phrase of the status codes we send.
pub fn reason_phrase(status: u16) -> &'static str {
    match status {
        100 => "Continue",
        200 => "OK",
        202 => "Accepted",
        400 => "Bad Request",
        401 => "Unauthorized",
        404 => "Not Found",
        405 => "Method Not Allowed",
        408 => "Request Timeout",
        411 => "Length Required",
        413 => "Content Too Large",
        415 => "Unsupported Media Type",
        422 => "Unprocessable Content",
        429 => "Too Many Requests",
        431 => "Request Header Fields Too Large",
        500 => "Internal Server Error",
        501 => "Not Implemented",
        503 => "Service Unavailable",
        507 => "Insufficient Storage",
        _ => "Unknown",
    }
}

/// Writes a complete response with `Content-Length`.
pub fn write_response<W: Write>(
    w: &mut W,
    status: u16,
    content_type: &str,
    extra: &[(&str, String)],
    body: &[u8],
    keep_alive: bool,
) -> std::io::Result<()> {
    let mut head = format!(
        "HTTP/1.1 {status} {}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\n",
        reason_phrase(status),
        body.len()
    );
    for (k, v) in extra {
        head.push_str(&format!("{k}: {v}\r\n"));
    }
    head.push_str(if keep_alive {
        "Connection: keep-alive\r\n\r\n"
    } else {
        "Connection: close\r\n\r\n"
    });
    w.write_all(head.as_bytes())?;
    w.write_all(body)?;
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    fn req(s: &[u8]) -> Result<(Head, Vec<u8>), HttpError> {
        let mut c = Cursor::new(s.to_vec());
        let h = read_head(&mut c, &HttpLimits::default())?;
        let b = read_body(&mut c, &h)?;
        Ok((h, b))
    }

    /// A POST with a query, headers and a body parses into its parts; keep-alive follows the
    /// version and `Connection`.
    #[test]
    fn parses_a_request() {
        let (h, b) = req(b"\r\nPOST /v1/pairs?left_stamp_ns=5&x=a%20b+c HTTP/1.1\r\nHost: x\r\nContent-Length: 3\r\nAuthorization: Bearer t\r\n\r\nabcEXTRA").unwrap();
        assert_eq!((h.method.as_str(), h.path.as_str(), h.minor), ("POST", "/v1/pairs", 1));
        assert_eq!(h.query("left_stamp_ns"), Some("5"));
        assert_eq!(h.query("x"), Some("a b c"));
        assert_eq!(h.header("authorization"), Some("Bearer t"));
        assert_eq!(b, b"abc");
        assert!(h.keep_alive());
        let (h, _) = req(b"GET / HTTP/1.0\n\n").unwrap();
        assert!(!h.keep_alive());
    }

    /// Each kind of bad request gets its status: malformed 400, oversized head 431, oversized
    /// body 413 (before it is read), chunked 501, short body 400, empty connection `Closed`.
    #[test]
    fn bad_requests_get_their_status() {
        let st = |s: &[u8]| req(s).unwrap_err().status();
        assert_eq!(st(b"GARBAGE\r\n\r\n"), 400);
        assert_eq!(st(b"GET x HTTP/1.1\r\n\r\n"), 400);
        assert_eq!(st(b"GET / HTTP/2.0\r\n\r\n"), 501);
        assert_eq!(st(b"GET / HTTP/1.1\r\nBad Header: x\r\n\r\n"), 400);
        assert_eq!(st(b"POST / HTTP/1.1\r\nContent-Length: 1\r\nContent-Length: 2\r\n\r\nab"), 400);
        assert_eq!(st(b"POST / HTTP/1.1\r\nContent-Length: -1\r\n\r\n"), 400);
        assert_eq!(st(b"POST / HTTP/1.1\r\nContent-Length: 99999999999\r\n\r\n"), 413);
        assert_eq!(st(b"POST / HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n"), 501);
        assert_eq!(st(b"POST / HTTP/1.1\r\nContent-Length: 10\r\n\r\nabc"), 400);
        let mut long = b"GET / HTTP/1.1\r\n".to_vec();
        long.extend(std::iter::repeat_n(b'a', 20_000));
        assert_eq!(st(&long), 431);
        assert_eq!(req(b"").unwrap_err(), HttpError::Closed);
    }

    /// A curl-style multipart body splits into its named parts with exact byte ranges (binary
    /// content with CR LF inside survives); missing boundaries are errors.
    #[test]
    fn multipart_parts() {
        let body = b"--XyZ\r\nContent-Disposition: form-data; name=\"left\"; filename=\"l.png\"\r\nContent-Type: image/png\r\n\r\n\x89PNG\r\n\x1a\n\r\n--XyZ\r\nContent-Disposition: form-data; name=\"left_stamp_ns\"\r\n\r\n42\r\n--XyZ--\r\n";
        let b = multipart_boundary("multipart/form-data; boundary=XyZ").unwrap();
        let parts = parse_multipart(body, &b, &HttpLimits::default()).unwrap();
        assert_eq!(parts.len(), 2);
        assert_eq!(&body[parts[0].range.clone()], b"\x89PNG\r\n\x1a\n");
        assert_eq!((parts[0].name.as_str(), parts[0].filename.as_deref()), ("left", Some("l.png")));
        assert_eq!(&body[parts[1].range.clone()], b"42");
        assert!(parse_multipart(b"nothing", "XyZ", &HttpLimits::default()).is_err());
        assert!(
            parse_multipart(
                b"--XyZ\r\nContent-Disposition: form-data; name=\"a\"\r\n\r\nno end",
                "XyZ",
                &HttpLimits::default()
            )
            .is_err()
        );
        assert!(
            multipart_boundary("application/json")
                .unwrap_err()
                .to_string()
                .contains("multipart/form-data")
        );
    }
}

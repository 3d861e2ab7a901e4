//! The Foxglove live view: a WebSocket server (Foxglove SDK, loopback only) that carries the
//! same messages as the recording, so the Foxglove app shows the fish while it swims
//! (`Open connection` → `ws://127.0.0.1:8765`).

use anyhow::{Result, bail};
use foxglove::{Context, PartialMetadata, RawChannel, WebSocketServer, WebSocketServerHandle};
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use uw_capture::FrameOutput;
use uw_capture::sink::{SinkOptions, encode_frame};

/// A running live view.
pub struct Live {
    ctx: Arc<Context>,
    channels: Mutex<HashMap<&'static str, Arc<RawChannel>>>,
    handle: WebSocketServerHandle,
    addr: SocketAddr,
}

impl std::fmt::Debug for Live {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Live").field("addr", &self.addr).finish()
    }
}

impl Live {
    /// Starts the WebSocket server on `addr` (loopback only; port 0 picks a free one).
    pub fn start(addr: SocketAddr) -> Result<Self> {
        if !addr.ip().is_loopback() {
            bail!("the live view listens on loopback only (got {addr}); use 127.0.0.1:PORT");
        }
        let ctx = Context::new();
        let handle = WebSocketServer::new()
            .name("uw-recon serve")
            .context(&ctx)
            .bind(addr.ip().to_string(), addr.port())
            .start_blocking()?;
        let addr = SocketAddr::new(addr.ip(), handle.port());
        Ok(Live { ctx, channels: Mutex::new(HashMap::new()), handle, addr })
    }

    /// The address clients connect to.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Sends one processed pair to the connected clients (nothing is encoded without clients).
    pub fn publish(&self, out: &FrameOutput<'_>) {
        if self.handle.client_count() == 0 {
            return;
        }
        let mut chans = self.channels.lock().unwrap_or_else(|p| p.into_inner());
        for m in encode_frame(out, &SinkOptions::default()) {
            let ch = match chans.get(m.topic) {
                Some(c) => c.clone(),
                None => {
                    let schema = foxglove::Schema::new(
                        m.schema_name.clone(),
                        m.schema_encoding.clone(),
                        m.schema_data.clone(),
                    );
                    let Ok(c) = self
                        .ctx
                        .channel_builder(m.topic)
                        .schema(schema)
                        .message_encoding(m.message_encoding.clone())
                        .build_raw()
                    else {
                        continue;
                    };
                    chans.insert(m.topic, c.clone());
                    c
                }
            };
            ch.log_with_meta(&m.data, PartialMetadata { log_time: Some(m.log_time) });
        }
    }
}

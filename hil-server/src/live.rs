//! The live view: a Foxglove WebSocket server (the `foxglove` SDK, subprotocol `foxglove.sdk.v1`) that the
//! recording thread publishes every channel to ([`crate::record`]: one publication path for the file and the
//! viewers).
//!
//! The server runs on a tokio runtime of its own (one worker, [`LIVE_THREAD`], at the recorder's lowered
//! priority), never on the simulation loop's. Each viewer is a sink of the server's [`Context`] with a send
//! queue of [`BACKLOG_MESSAGES`]: publishing a message only queues it for the viewers subscribed to its
//! channel; a viewer that reads too slowly loses its oldest messages, and the recording thread (and so the
//! loop) never waits for it. Any number of viewers may connect; the server advertises the `time`
//! capability and broadcasts the simulated time with every scene frame, so Foxglove's clock follows the
//! simulation.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use foxglove::websocket::Capability;
use foxglove::{Context, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};

/// Name of the live server's thread.
pub const LIVE_THREAD: &str = "foxglove-live";

/// Messages queued per viewer before its oldest are dropped (several seconds of every channel at real
/// time, well under a second at the loop's fastest).
pub const BACKLOG_MESSAGES: usize = 4096;

/// How long stopping waits for the viewers' connections to close.
const STOP_TIMEOUT: Duration = Duration::from_secs(1);

/// The live server could not start.
#[derive(Debug, thiserror::Error)]
#[error("cannot serve Foxglove on {address}: {message}")]
pub struct LiveError {
    /// Where it was to listen.
    pub address: SocketAddr,
    /// What went wrong.
    pub message: String,
}

/// A running live server and its channels' context.
pub struct LiveServer {
    context: Arc<Context>,
    handle: Option<WebSocketServerHandle>,
    runtime: Option<tokio::runtime::Runtime>,
    address: SocketAddr,
}

impl LiveServer {
    /// Starts serving on `address` (port 0: any free port; see [`LiveServer::address`]). May be called from
    /// any thread, async or not: the server starts on its own runtime.
    pub fn start(address: SocketAddr) -> Result<LiveServer, LiveError> {
        let fail = |message: String| LiveError { address, message };
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name(LIVE_THREAD)
            .on_thread_start(crate::record::lower_priority)
            .enable_all()
            .build()
            .map_err(|e| fail(e.to_string()))?;
        let context = Context::new();
        let server = WebSocketServer::new()
            .name(concat!("hil-server ", env!("CARGO_PKG_VERSION")))
            .bind(address.ip().to_string(), address.port())
            .capabilities([Capability::Time])
            .message_backlog_size(BACKLOG_MESSAGES)
            .context(&context);
        // Started from a thread of its own: the caller may be inside the loop's runtime, where blocking on
        // another one is not allowed.
        let started = std::thread::scope(|scope| {
            scope
                .spawn(|| runtime.block_on(server.start()))
                .join()
                .map_err(|_| fail("the server's start panicked".into()))
        })?;
        let handle = started.map_err(|e| fail(e.to_string()))?;
        let address = SocketAddr::new(address.ip(), handle.port());
        tracing::info!(
            "Foxglove live on ws://{address} (in Foxglove: Open connection → Foxglove WebSocket)"
        );
        Ok(LiveServer {
            context,
            handle: Some(handle),
            runtime: Some(runtime),
            address,
        })
    }

    /// Where it listens.
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// Viewers connected now.
    #[cfg(test)]
    pub fn viewers(&self) -> usize {
        self.handle
            .as_ref()
            .map_or(0, WebSocketServerHandle::client_count)
    }

    /// Advertises a channel to every viewer, now and on connecting.
    pub fn channel(
        &self,
        topic: &str,
        message_encoding: &str,
        schema: Option<Schema>,
        metadata: BTreeMap<String, String>,
    ) -> Result<Arc<RawChannel>, foxglove::FoxgloveError> {
        self.context
            .channel_builder(topic)
            .message_encoding(message_encoding)
            .schema(schema)
            .metadata(metadata)
            .build_raw()
    }

    /// Sets the viewers' clock to `ns` (the recording's log time).
    pub fn broadcast_time(&self, ns: u64) {
        if let (Some(handle), Some(runtime)) = (&self.handle, &self.runtime) {
            let _context = runtime.enter();
            handle.broadcast_time(ns);
        }
    }

    /// Closes the viewers' connections and stops the server. Must not be called from async code.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        if let (Some(handle), Some(runtime)) = (self.handle.take(), self.runtime.as_ref()) {
            let _context = runtime.enter();
            let stopping = handle.stop();
            let _ = runtime.block_on(tokio::time::timeout(STOP_TIMEOUT, stopping.wait()));
        }
        if let Some(runtime) = self.runtime.take() {
            runtime.shutdown_timeout(STOP_TIMEOUT);
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_taken_port_is_refused_with_the_address_and_a_free_one_serves() {
        let first = LiveServer::start("127.0.0.1:0".parse().expect("address")).expect("starts");
        assert_ne!(first.address().port(), 0);
        assert_eq!(first.viewers(), 0);
        let taken = first.address();
        let error = match LiveServer::start(taken) {
            Err(error) => error.to_string(),
            Ok(_) => panic!("two servers on {taken}"),
        };
        assert!(
            error.starts_with(&format!("cannot serve Foxglove on {taken}: ")),
            "{error}"
        );
        first.stop();
    }
}

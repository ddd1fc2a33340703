//! A gRPC sink that never blocks the program on a missing or vanished viewer.
//!
//! Rerun's `GrpcSink` keeps retrying to connect and queues up to 100 messages meanwhile;
//! past that its `send` blocks, and every flush waits up to its connect timeout. That is
//! right for a script whose whole point is the viewer, wrong for an inspector that records
//! on the side. This wrapper holds messages itself while the connection is young (so a
//! viewer that is still starting, e.g. after `--spawn`, gets everything), forwards them once
//! connected, and drops them — counting — when no viewer answered within the grace period
//! or the viewer went away. The status is polled from the recorder (`Recorder::status`).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use rerun::log::{ChunkBatcherConfig, LogMsg};
use rerun::sink::{GrpcSink, GrpcSinkConnectionState, LogSink, SinkFlushError};

/// How long a new connection may take before the viewer counts as unreachable.
pub(super) const GRACE: Duration = Duration::from_secs(3);

/// Messages held while connecting; beyond this they are dropped (and counted). Rows are
/// batched into chunks, so a whole pipeline run is a few hundred messages.
const MAX_PENDING: usize = 4096;

/// The state of the link to a viewer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ViewerState {
    /// Still trying to connect, within the grace period: data is held for it.
    Connecting,
    /// Connected: data streams to the viewer.
    Connected,
    /// No viewer answered within the grace period: data for it is dropped. Streaming starts
    /// (with later data) if one appears.
    Unreachable,
    /// The viewer closed the connection or it failed: data for it is dropped.
    Disconnected {
        /// Why, as the SDK reports it.
        reason: String,
    },
}

/// What the sink and the recorder share.
pub(super) struct Link {
    grpc: GrpcSink,
    created: Instant,
    pending: Mutex<Vec<LogMsg>>,
    dropped: AtomicU64,
    /// Why a flush to a connected viewer failed: the connection can break between the
    /// state check and the flush, before the SDK's own status says so.
    severed: Mutex<Option<String>>,
}

impl Link {
    pub(super) fn new(grpc: GrpcSink) -> Arc<Self> {
        Arc::new(Self {
            grpc,
            created: Instant::now(),
            pending: Mutex::new(Vec::new()),
            dropped: AtomicU64::new(0),
            severed: Mutex::new(None),
        })
    }

    pub(super) fn state(&self) -> ViewerState {
        if let Some(reason) = self
            .severed
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
        {
            return ViewerState::Disconnected { reason };
        }
        match self.grpc.status() {
            GrpcSinkConnectionState::Connected => ViewerState::Connected,
            GrpcSinkConnectionState::Connecting { .. } => {
                if self.created.elapsed() < GRACE {
                    ViewerState::Connecting
                } else {
                    ViewerState::Unreachable
                }
            }
            GrpcSinkConnectionState::Disconnected(Ok(())) => ViewerState::Disconnected {
                reason: "the viewer closed the connection".to_owned(),
            },
            GrpcSinkConnectionState::Disconnected(Err(err)) => ViewerState::Disconnected {
                reason: err.to_string(),
            },
        }
    }

    /// The held messages; a panic elsewhere while holding them leaves a valid `Vec`.
    fn pending(&self) -> MutexGuard<'_, Vec<LogMsg>> {
        self.pending.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Messages that never reached the viewer.
    pub(super) fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    fn drop_msgs(&self, n: usize) {
        self.dropped.fetch_add(n as u64, Ordering::Relaxed);
    }

    /// Sends what was held while connecting.
    fn forward_pending(&self) {
        let held = std::mem::take(&mut *self.pending());
        for msg in held {
            self.grpc.send(msg);
        }
    }
}

/// The sink given to the recording stream.
pub(super) struct WatchedGrpcSink(pub(super) Arc<Link>);

impl LogSink for WatchedGrpcSink {
    fn send(&self, msg: LogMsg) {
        let link = &self.0;
        match link.state() {
            ViewerState::Connected => {
                link.forward_pending();
                link.grpc.send(msg);
            }
            ViewerState::Connecting => {
                let mut pending = link.pending();
                if pending.len() < MAX_PENDING {
                    pending.push(msg);
                } else {
                    link.drop_msgs(1);
                }
            }
            ViewerState::Unreachable | ViewerState::Disconnected { .. } => {
                let held = std::mem::take(&mut *link.pending());
                link.drop_msgs(held.len() + 1);
            }
        }
    }

    fn flush_blocking(&self, timeout: Duration) -> Result<(), SinkFlushError> {
        // Only a live connection is worth waiting for; otherwise the status says why.
        let link = &self.0;
        if link.state() == ViewerState::Connected {
            link.forward_pending();
            // A viewer that goes away is a state to report, not an error of the recording:
            // the file sink (if any) must not fail with it.
            match link.grpc.flush_blocking(timeout) {
                Ok(()) => {}
                // A slow viewer still has the data queued.
                Err(SinkFlushError::Timeout) => {
                    tracing::warn!("the Rerun viewer did not take everything within {timeout:?}");
                }
                Err(err) => {
                    tracing::warn!("the Rerun viewer link broke: {err}");
                    *link.severed.lock().unwrap_or_else(PoisonError::into_inner) =
                        Some(err.to_string());
                }
            }
        }
        Ok(())
    }

    fn default_batcher_config(&self) -> ChunkBatcherConfig {
        self.0.grpc.default_batcher_config()
    }
}

impl Drop for WatchedGrpcSink {
    /// Gives a viewer that is still starting the rest of the grace period, so a short run
    /// with `--spawn` is not lost; then hands over or drops what is held.
    fn drop(&mut self) {
        let link = &self.0;
        while link.state() == ViewerState::Connecting {
            std::thread::sleep(Duration::from_millis(20));
        }
        if link.state() == ViewerState::Connected {
            link.forward_pending();
        } else {
            let held = std::mem::take(&mut *link.pending());
            link.drop_msgs(held.len());
        }
    }
}

//! One shutdown path (SIGTERM, Ctrl-C, and the control socket's tasks all share it): a
//! cancellation token that every task watches, and a completion signal that fires when the
//! last task holding a [`ShutdownGuard`] has dropped it.

use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;

/// The shutdown signal and its completion tracker.
#[derive(Debug)]
pub struct Shutdown {
    token: CancellationToken,
    done_tx: Option<mpsc::Sender<()>>,
    done_rx: mpsc::Receiver<()>,
}

/// Held by a task that must finish before the process exits.
#[derive(Debug, Clone)]
pub struct ShutdownGuard {
    token: CancellationToken,
    _done: mpsc::Sender<()>,
}

impl Default for Shutdown {
    fn default() -> Self {
        Self::new()
    }
}

impl Shutdown {
    /// A shutdown that has not been triggered.
    pub fn new() -> Self {
        let (tx, rx) = mpsc::channel(1);
        Shutdown {
            token: CancellationToken::new(),
            done_tx: Some(tx),
            done_rx: rx,
        }
    }

    /// A guard for a task.
    pub fn guard(&self) -> ShutdownGuard {
        ShutdownGuard {
            token: self.token.clone(),
            _done: self
                .done_tx
                .clone()
                .expect("guards are made before shutdown completes"),
        }
    }

    /// The token tasks watch.
    pub fn token(&self) -> CancellationToken {
        self.token.clone()
    }

    /// Triggers the shutdown.
    pub fn trigger(&self) {
        self.token.cancel();
    }

    /// Triggers the shutdown and waits until every guard is dropped.
    pub async fn complete(mut self) {
        self.token.cancel();
        drop(self.done_tx.take());
        let _ = self.done_rx.recv().await;
    }
}

impl ShutdownGuard {
    /// Whether shutdown has been triggered.
    pub fn is_shutdown(&self) -> bool {
        self.token.is_cancelled()
    }

    /// Resolves when shutdown is triggered.
    pub async fn triggered(&self) {
        self.token.cancelled().await
    }

    /// The token.
    pub fn token(&self) -> CancellationToken {
        self.token.clone()
    }
}

/// Resolves on SIGTERM or SIGINT (Ctrl-C).
pub async fn signal() -> std::io::Result<&'static str> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut term = signal(SignalKind::terminate())?;
    let mut int = signal(SignalKind::interrupt())?;
    Ok(tokio::select! {
        _ = term.recv() => "SIGTERM",
        _ = int.recv() => "SIGINT",
    })
}

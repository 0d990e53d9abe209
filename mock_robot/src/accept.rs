//! One accept policy for every port of the mock, as a controller serves several hosts: a
//! cap in total and per peer address, and an idle timeout, so that one client that floods
//! or holds connections keeps the others served.
//!
//! A connection over a cap is accepted and closed at once (a client sees the close, not a
//! hang). A connection with no data either way for the idle timeout is closed; the kernel
//! keeps the times (`TCP_INFO`), so a handler needs no bookkeeping. A stream such as RTDE
//! or the primary interface's state messages is never idle while it streams.

use std::collections::HashMap;
use std::future::Future;
use std::net::IpAddr;
use std::os::fd::{AsRawFd, RawFd};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::net::{TcpListener, TcpStream};
use tokio::task::JoinSet;

/// How a port admits and keeps its clients.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AcceptPolicy {
    /// Connections one port serves at once.
    pub max_connections: usize,
    /// Connections one peer address may hold on one port.
    pub max_per_peer: usize,
    /// A connection with no data in either direction for this long is closed: longer than
    /// the slowest answer (a camera frame's render), which carries no data while it runs.
    pub idle_timeout: Duration,
}

impl AcceptPolicy {
    /// Connections per port by default.
    pub const DEFAULT_MAX_CONNECTIONS: usize = 128;
    /// Connections per peer and port by default: a quarter of a port, so four hosts that
    /// each hold their most still leave nothing out that a controller would serve.
    pub const DEFAULT_MAX_PER_PEER: usize = 32;
    /// The idle timeout by default (s): long against any pause of a session at a pendant.
    pub const DEFAULT_IDLE_TIMEOUT_S: f64 = 300.0;

    /// Checks the numbers: caps of at least one, a per-peer cap within the total, an idle
    /// timeout that is positive.
    pub fn validate(&self) -> Result<(), String> {
        if self.max_connections == 0 || self.max_per_peer == 0 {
            return Err(format!(
                "connection caps must be at least 1 (max {}, per peer {})",
                self.max_connections, self.max_per_peer
            ));
        }
        if self.max_per_peer > self.max_connections {
            return Err(format!(
                "the per-peer cap {} exceeds the port's {}",
                self.max_per_peer, self.max_connections
            ));
        }
        if self.idle_timeout.is_zero() {
            return Err("the idle timeout must be positive".into());
        }
        Ok(())
    }
}

impl Default for AcceptPolicy {
    fn default() -> Self {
        AcceptPolicy {
            max_connections: Self::DEFAULT_MAX_CONNECTIONS,
            max_per_peer: Self::DEFAULT_MAX_PER_PEER,
            idle_timeout: Duration::from_secs_f64(Self::DEFAULT_IDLE_TIMEOUT_S),
        }
    }
}

/// The connections of one port open now, in total and per peer address.
#[derive(Debug, Default)]
struct Open {
    total: usize,
    per_peer: HashMap<IpAddr, usize>,
}

/// A place taken on a port; dropping it frees it.
struct Place {
    open: Arc<Mutex<Open>>,
    peer: IpAddr,
}

impl Drop for Place {
    fn drop(&mut self) {
        let mut open = self.open.lock().unwrap_or_else(|e| e.into_inner());
        open.total = open.total.saturating_sub(1);
        if let Some(n) = open.per_peer.get_mut(&self.peer) {
            *n = n.saturating_sub(1);
            if *n == 0 {
                open.per_peer.remove(&self.peer);
            }
        }
    }
}

fn admit(open: &Arc<Mutex<Open>>, policy: &AcceptPolicy, peer: IpAddr) -> Option<Place> {
    let mut o = open.lock().unwrap_or_else(|e| e.into_inner());
    let mine = o.per_peer.get(&peer).copied().unwrap_or(0);
    if o.total >= policy.max_connections || mine >= policy.max_per_peer {
        return None;
    }
    o.total += 1;
    *o.per_peer.entry(peer).or_insert(0) += 1;
    Some(Place {
        open: Arc::clone(open),
        peer,
    })
}

/// How long the TCP connection on `fd` has carried no data either way, by the kernel's
/// count; `None` when the kernel does not say.
fn idle_for(fd: RawFd) -> Option<Duration> {
    // SAFETY: tcp_info is plain old data; zeroed is a valid value.
    let mut info: libc::tcp_info = unsafe { std::mem::zeroed() };
    let mut len = std::mem::size_of::<libc::tcp_info>() as libc::socklen_t;
    // SAFETY: getsockopt writes at most `len` bytes into the tcp_info we own.
    let r = unsafe {
        libc::getsockopt(
            fd,
            libc::IPPROTO_TCP,
            libc::TCP_INFO,
            (&mut info as *mut libc::tcp_info).cast(),
            &mut len,
        )
    };
    (r == 0).then(|| {
        let ms = info.tcpi_last_data_recv.min(info.tcpi_last_data_sent);
        Duration::from_millis(u64::from(ms))
    })
}

/// Accepts on `listener` under `policy` until `shutdown` completes, running `handler` for
/// each admitted connection; connections still open then are dropped (closed).
pub(crate) async fn serve<H, F>(
    listener: TcpListener,
    service: &'static str,
    policy: AcceptPolicy,
    shutdown: impl Future,
    handler: H,
) where
    H: Fn(TcpStream) -> F,
    F: Future<Output = ()> + Send + 'static,
{
    let open = Arc::new(Mutex::new(Open::default()));
    let mut tasks = JoinSet::new();
    let mut backoff = Duration::from_millis(10);
    let check_every =
        (policy.idle_timeout / 4).clamp(Duration::from_millis(10), Duration::from_secs(1));
    tokio::pin!(shutdown);
    loop {
        let accepted = tokio::select! {
            _ = &mut shutdown => break,
            r = listener.accept() => r,
            Some(_) = tasks.join_next(), if !tasks.is_empty() => continue,
        };
        let (stream, peer) = match accepted {
            Ok(x) => x,
            Err(e) => {
                // Out of file descriptors and the like: back off, keep serving.
                tracing::warn!(service, error = %e, "accept failed");
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(1));
                continue;
            }
        };
        backoff = Duration::from_millis(10);
        let Some(place) = admit(&open, &policy, peer.ip()) else {
            tracing::warn!(service, %peer, "too many connections (this peer's or the port's); closing this one");
            continue;
        };
        let _ = stream.set_nodelay(true);
        tracing::debug!(service, %peer, "client connected");
        let fd = stream.as_raw_fd();
        let work = handler(stream);
        let idle_timeout = policy.idle_timeout;
        tasks.spawn(async move {
            tokio::pin!(work);
            let mut check = tokio::time::interval(check_every);
            loop {
                tokio::select! {
                    _ = &mut work => break,
                    _ = check.tick() => {
                        // The handler owns the stream until it ends, so `fd` is its socket.
                        if idle_for(fd).is_some_and(|d| d >= idle_timeout) {
                            tracing::info!(service, %peer, "closing a connection idle for {:.1} s", idle_timeout.as_secs_f64());
                            break;
                        }
                    }
                }
            }
            drop(place);
            tracing::debug!(service, %peer, "client gone");
        });
    }
    tasks.shutdown().await;
}

//! The control socket: a Unix stream socket speaking [`crate::protocol`] JSON lines.
//!
//! Takes its listener and shutdown as arguments (tests bind a temp path). One command at a
//! time per connection; while a command runs, the same connection may still send `stop` and
//! `status`, and closing the connection cancels the command (Ctrl-C in hpctl stops the arm).

use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::sync::Arc;

use tokio::io::{AsyncBufReadExt, AsyncRead, AsyncWriteExt, BufReader};
use tokio::net::{UnixListener, UnixStream};
use tokio::sync::mpsc;

use crate::daemon::Daemon;
use crate::error::Busy;
use crate::protocol::{BadRequest, Command, Reply, Request, MAX_LINE};
use crate::shutdown::ShutdownGuard;
use crate::DaemonError;

/// Binds the control socket at `path` with mode 0660, replacing a stale socket file left by
/// a crash (but never a live one).
pub fn bind(path: &Path) -> Result<UnixListener, DaemonError> {
    if path.exists() {
        if std::os::unix::net::UnixStream::connect(path).is_ok() {
            return Err(DaemonError::io(
                format!("bind control socket {}", path.display()),
                std::io::Error::new(
                    std::io::ErrorKind::AddrInUse,
                    "another hpd is listening on it",
                ),
            ));
        }
        std::fs::remove_file(path)
            .map_err(|e| DaemonError::io(format!("remove stale socket {}", path.display()), e))?;
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)
            .map_err(|e| DaemonError::io(format!("create {}", dir.display()), e))?;
    }
    let listener = UnixListener::bind(path)
        .map_err(|e| DaemonError::io(format!("bind control socket {}", path.display()), e))?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o660))
        .map_err(|e| DaemonError::io(format!("chmod 0660 {}", path.display()), e))?;
    Ok(listener)
}

/// Accepts connections until shutdown.
pub async fn run(listener: UnixListener, daemon: Arc<Daemon>, shutdown: ShutdownGuard) {
    loop {
        let accepted = tokio::select! {
            a = listener.accept() => a,
            _ = shutdown.triggered() => break,
        };
        match accepted {
            Ok((stream, _)) => {
                let daemon = Arc::clone(&daemon);
                let guard = shutdown.clone();
                tokio::spawn(async move {
                    if let Err(e) = connection(stream, daemon, guard).await {
                        tracing::debug!("control connection ended: {e}");
                    }
                });
            }
            Err(e) => {
                tracing::warn!("accept on the control socket failed: {e}");
                tokio::time::sleep(std::time::Duration::from_millis(100)).await;
            }
        }
    }
}

/// Reads one line of at most [`MAX_LINE`] bytes; `Ok(None)` at a clean end of stream.
async fn read_line<R: AsyncRead + Unpin>(
    reader: &mut BufReader<R>,
    buf: &mut Vec<u8>,
) -> std::io::Result<Option<String>> {
    buf.clear();
    let mut limited = (&mut *reader).take(MAX_LINE as u64 + 1);
    let n = limited.read_until(b'\n', buf).await?;
    if n == 0 {
        return Ok(None);
    }
    if buf.len() > MAX_LINE {
        // Skip the rest of the oversized line.
        let mut rest = Vec::new();
        reader.read_until(b'\n', &mut rest).await?;
        return Ok(Some(String::from("\u{0}too long")));
    }
    Ok(Some(String::from_utf8_lossy(buf).into_owned()))
}

use tokio::io::AsyncReadExt as _;

async fn connection(
    stream: UnixStream,
    daemon: Arc<Daemon>,
    shutdown: ShutdownGuard,
) -> std::io::Result<()> {
    let (read, mut write) = stream.into_split();
    let mut reader = BufReader::new(read);
    let mut buf = Vec::new();
    loop {
        let line = tokio::select! {
            l = read_line(&mut reader, &mut buf) => l?,
            _ = shutdown.triggered() => return Ok(()),
        };
        let Some(line) = line else { return Ok(()) };
        if line.trim().is_empty() {
            continue;
        }
        let command = if line.starts_with('\u{0}') {
            Err(DaemonError::BadRequest(BadRequest::TooLong {
                limit: MAX_LINE,
            }))
        } else {
            Request::parse(&line).and_then(Request::validate)
        };
        let command = match command {
            Ok(c) => c,
            Err(e) => {
                write
                    .write_all(Reply::error(&e).to_line().as_bytes())
                    .await?;
                continue;
            }
        };
        if matches!(command, Command::Status | Command::Stop | Command::Capture) {
            let reply = daemon.execute(command, None).await;
            write.write_all(reply.to_line().as_bytes()).await?;
            if let Some(payload) = reply.payload() {
                write.write_all(payload).await?;
            }
            continue;
        }
        // A motion: run it while still listening to this connection.
        let (tx, mut rx) = mpsc::channel::<Reply>(64);
        let d = Arc::clone(&daemon);
        let mut task = tokio::spawn(async move { d.execute(command, Some(tx)).await });
        let reply = loop {
            tokio::select! {
                r = &mut task => break r.unwrap_or_else(|e| Reply::error(&DaemonError::Internal(format!("a command task failed: {e}")))),
                Some(p) = rx.recv() => write.write_all(p.to_line().as_bytes()).await?,
                l = read_line(&mut reader, &mut buf) => match l? {
                    None => {
                        // The client went away: stop what it started.
                        tracing::info!("control client disconnected during a motion; stopping");
                        let _ = daemon.stop().await;
                        let _ = task.await;
                        return Ok(());
                    }
                    Some(l) => {
                        let reply = match Request::parse(&l).and_then(Request::validate) {
                            Ok(c @ (Command::Stop | Command::Status)) => daemon.execute(c, None).await,
                            Ok(_) => Reply::error(&DaemonError::Busy(Busy::ThisConnection)),
                            Err(e) => Reply::error(&e),
                        };
                        write.write_all(reply.to_line().as_bytes()).await?;
                    }
                },
            }
        };
        while let Ok(p) = rx.try_recv() {
            write.write_all(p.to_line().as_bytes()).await?;
        }
        write.write_all(reply.to_line().as_bytes()).await?;
    }
}

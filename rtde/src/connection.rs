//! Socket code that knows packages, not messages: a buffered reader that splits a byte stream
//! by the protocol's own length field (RTDE or primary), and TCP set-up with TCP_NODELAY.
//!
//! Servers (the mock UR3) use [`PackageReader`] too, so both sides frame the same way.

use std::time::Duration;

use bytes::{Buf, BytesMut};
use tokio::io::{AsyncRead, AsyncReadExt};
use tokio::net::TcpStream;

use crate::error::{Error, Result};

/// A length check: `Ok(total)` for a whole package at the start of the buffer,
/// `Err(Incomplete)` for "read more" (see [`crate::rtde::check`], [`crate::primary::check_primary`]).
pub type CheckFn = fn(&[u8]) -> Result<usize>;

/// Reads whole packages from a byte stream.
#[derive(Debug)]
pub struct PackageReader<R> {
    inner: R,
    buf: BytesMut,
    check: CheckFn,
}

impl<R: AsyncRead + Unpin> PackageReader<R> {
    /// A reader splitting by `check`.
    pub fn new(inner: R, check: CheckFn) -> Self {
        Self {
            inner,
            buf: BytesMut::with_capacity(8 * 1024),
            check,
        }
    }

    /// The next whole package (header included), or `Ok(None)` on a clean close between
    /// packages. A close in the middle of a package is [`Error::Closed`] with `mid_package`.
    ///
    /// Cancel-safe: bytes already read stay buffered, so it can sit in a `select!`.
    pub async fn read_package(&mut self) -> Result<Option<BytesMut>> {
        loop {
            match (self.check)(&self.buf) {
                Ok(n) => return Ok(Some(self.buf.split_to(n))),
                Err(Error::Incomplete) => {}
                Err(e) => return Err(e),
            }
            if self.buf.capacity() - self.buf.len() < 4096 {
                self.buf.reserve(8 * 1024);
            }
            if self.inner.read_buf(&mut self.buf).await? == 0 {
                return if self.buf.is_empty() {
                    Ok(None)
                } else {
                    Err(Error::Closed { mid_package: true })
                };
            }
        }
    }

    /// The type byte at `type_offset` of the next package if it is already fully buffered.
    pub fn peek_complete(&self, type_offset: usize) -> Option<u8> {
        match (self.check)(&self.buf) {
            Ok(_) => self.buf.get(type_offset).copied(),
            Err(_) => None,
        }
    }

    /// Drops `n` buffered bytes (a package that was peeked and is to be skipped).
    pub fn skip_buffered(&mut self, n: usize) {
        let n = n.min(self.buf.len());
        self.buf.advance(n);
    }

    /// The buffered bytes not yet returned.
    pub fn buffered(&self) -> &[u8] {
        &self.buf
    }

    /// The wrapped stream.
    pub fn get_mut(&mut self) -> &mut R {
        &mut self.inner
    }
}

/// Connects with a deadline and sets TCP_NODELAY (every reference client does).
pub async fn connect_tcp(host: &str, port: u16, timeout: Duration) -> Result<TcpStream> {
    let stream = match tokio::time::timeout(timeout, TcpStream::connect((host, port))).await {
        Ok(r) => r?,
        Err(_) => return Err(Error::Timeout { after: timeout }),
    };
    stream.set_nodelay(true)?;
    Ok(stream)
}

/// Runs `fut` with a deadline; expiry is [`Error::Timeout`].
pub(crate) async fn with_timeout<T>(
    timeout: Duration,
    fut: impl std::future::Future<Output = Result<T>>,
) -> Result<T> {
    match tokio::time::timeout(timeout, fut).await {
        Ok(r) => r,
        Err(_) => Err(Error::Timeout { after: timeout }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn connect_sets_nodelay_and_times_out() {
        let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let port = l.local_addr().unwrap().port();
        let s = connect_tcp("127.0.0.1", port, Duration::from_secs(2))
            .await
            .unwrap();
        assert!(s.nodelay().unwrap());
        let r = with_timeout(
            Duration::from_millis(10),
            std::future::pending::<Result<()>>(),
        )
        .await;
        assert!(matches!(r, Err(Error::Timeout { .. })));
    }

    #[tokio::test]
    async fn splits_packages_across_reads_and_reports_mid_package_close() {
        let (mut a, b) = tokio::io::duplex(64);
        let mut r = PackageReader::new(b, crate::rtde::check);
        tokio::spawn(async move {
            use tokio::io::AsyncWriteExt;
            for chunk in [&[0u8, 5][..], &[b'V', 0], &[2, 0, 3, b'v', 0, 9]] {
                a.write_all(chunk).await.unwrap();
                a.flush().await.unwrap();
                tokio::task::yield_now().await;
            }
        });
        assert_eq!(
            &r.read_package().await.unwrap().unwrap()[..],
            &[0, 5, b'V', 0, 2]
        );
        assert_eq!(&r.read_package().await.unwrap().unwrap()[..], &[0, 3, b'v']);
        assert!(matches!(
            r.read_package().await,
            Err(Error::Closed { mid_package: true })
        ));
    }
}

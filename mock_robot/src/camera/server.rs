//! The frame server: one grab request in, one rendered frame out (`hp_stereo::wire`).
//!
//! Rendering runs on tokio's blocking pool, only when asked, so an idle server costs
//! nothing. The renderer (its per-pixel rays) is built once per rig and shared.

use std::future::Future;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{SystemTime, UNIX_EPOCH};

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

use crate::accept::AcceptPolicy;

use hp_stereo::wire::{FrameReply, GrabRequest, WireFrame};
use hp_stereo::{PixelFormat, StereoRig};

use super::render::Renderer;
use super::scene::Scene;

/// A renderer shared between connections, rebuilt when the scene's rig changes.
#[derive(Debug, Default, Clone)]
pub struct RenderCache {
    inner: Arc<Mutex<Option<Arc<Renderer>>>>,
}

impl RenderCache {
    /// The renderer for `rig`, built on first use.
    pub fn get(&self, rig: &StereoRig) -> Arc<Renderer> {
        let mut guard = match self.inner.lock() {
            Ok(g) => g,
            Err(poisoned) => poisoned.into_inner(),
        };
        match guard.as_ref() {
            Some(r) if r.rig() == rig => r.clone(),
            _ => {
                let r = Arc::new(Renderer::new(rig));
                *guard = Some(r.clone());
                r
            }
        }
    }
}

/// Serves frames until `shutdown` completes. `scene` is called once per request and
/// returns what the camera sees at that instant (true flange pose × true hand-eye …).
/// Frames go out as 8-bit grey side-by-side unless the client asks for YUYV. Clients are
/// admitted under the default [`AcceptPolicy`].
pub async fn serve<F, S>(listener: TcpListener, scene: F, shutdown: S) -> std::io::Result<()>
where
    F: Fn() -> Scene + Send + Sync + 'static,
    S: Future,
{
    serve_with(listener, scene, shutdown, AcceptPolicy::default()).await
}

/// [`serve`] under `policy`: the mock gives every port the same one.
pub async fn serve_with<F, S>(
    listener: TcpListener,
    scene: F,
    shutdown: S,
    policy: AcceptPolicy,
) -> std::io::Result<()>
where
    F: Fn() -> Scene + Send + Sync + 'static,
    S: Future,
{
    let scene = Arc::new(scene);
    let cache = RenderCache::default();
    let counter = Arc::new(AtomicU64::new(0));
    crate::accept::serve(listener, "camera", policy, shutdown, |stream| {
        let (scene, cache, counter) = (scene.clone(), cache.clone(), counter.clone());
        async move {
            if let Err(e) = handle(stream, scene, cache, counter).await {
                tracing::debug!(error = %e, "camera client gone");
            }
        }
    })
    .await;
    Ok(())
}

async fn handle<F>(
    mut stream: TcpStream,
    scene: Arc<F>,
    cache: RenderCache,
    counter: Arc<AtomicU64>,
) -> std::io::Result<()>
where
    F: Fn() -> Scene + Send + Sync + 'static,
{
    let mut buf = Vec::with_capacity(64);
    let mut chunk = [0u8; 256];
    let mut out = Vec::new();
    loop {
        let req = loop {
            match GrabRequest::decode(&buf) {
                Ok(Some((req, used))) => {
                    buf.drain(..used);
                    break req;
                }
                Ok(None) => {}
                Err(e) => {
                    // Garbage: say why once, then hang up (framing is lost).
                    out.clear();
                    FrameReply::Error {
                        sequence: 0,
                        message: e.to_string(),
                    }
                    .encode(&mut out);
                    stream.write_all(&out).await?;
                    return Ok(());
                }
            }
            let n = stream.read(&mut chunk).await?;
            if n == 0 {
                return Ok(());
            }
            buf.extend_from_slice(&chunk[..n]);
        };
        let mut s = scene();
        let n = counter.fetch_add(1, Ordering::Relaxed);
        s.noise_seed = s
            .noise_seed
            .wrapping_mul(0x9e37_79b9_7f4a_7c15)
            .wrapping_add(n);
        let cache = cache.clone();
        let format = req.format.unwrap_or(PixelFormat::Gray8);
        let rendered = tokio::task::spawn_blocking(move || {
            let renderer = cache.get(&s.rig);
            let frame = renderer.render(&s);
            (frame.width * 2, frame.height, frame.to_side_by_side(format))
        })
        .await;
        let stamp = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        let reply = match rendered {
            Ok((width, height, payload)) => FrameReply::Frame(WireFrame {
                format,
                width,
                height,
                sequence: req.sequence,
                timestamp_ns: stamp,
                payload,
            }),
            Err(e) => FrameReply::Error {
                sequence: req.sequence,
                message: format!("render failed: {e}"),
            },
        };
        out.clear();
        reply.encode(&mut out);
        stream.write_all(&out).await?;
    }
}

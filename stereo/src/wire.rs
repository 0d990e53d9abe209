//! The camera wire protocol between the mock ZED Mini (or any frame server) and
//! [`crate::MockCameraSource`]: bytes only, no sockets, used by both sides.
//!
//! # Format
//! A client sends a grab request; the server renders or captures one frame and answers it.
//! All integers little-endian.
//! ```text
//! request  (12 bytes): "HPCQ" | version u8 = 1 | kind u8 (1 = grab) | format u8 | 0 u8 | sequence u32
//! response (32 bytes + payload): "HPCF" | version u8 = 1 | status u8 (0 frame, 1 error)
//!          | format u8 (1 gray8, 2 yuyv) | 0 u8 | sequence u32 | width u32 | height u32
//!          | timestamp_ns u64 | payload_len u32 | payload
//! ```
//! `width` is the side-by-side width (two eyes). An error's payload is a UTF-8 message.
//! Decoders return `Ok(None)` until a whole message is buffered and check every length
//! before allocating.

use crate::frame::PixelFormat;
use crate::{Result, StereoError};

/// Protocol version.
pub const WIRE_VERSION: u8 = 1;
/// Size of a request.
pub const REQUEST_LEN: usize = 12;
/// Size of a response header.
pub const RESPONSE_HEADER_LEN: usize = 32;
/// Largest payload accepted: a 2K YUYV frame is 11 MB.
pub const MAX_PAYLOAD: usize = 16 << 20;
const REQUEST_MAGIC: &[u8; 4] = b"HPCQ";
const RESPONSE_MAGIC: &[u8; 4] = b"HPCF";

fn format_code(f: PixelFormat) -> u8 {
    match f {
        PixelFormat::Gray8 => 1,
        PixelFormat::Yuyv => 2,
    }
}

fn format_from(code: u8) -> Result<PixelFormat> {
    match code {
        1 => Ok(PixelFormat::Gray8),
        2 => Ok(PixelFormat::Yuyv),
        other => Err(StereoError::Wire(format!("unknown pixel format {other}"))),
    }
}

/// A client's request for one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GrabRequest {
    /// Echoed in the reply.
    pub sequence: u32,
    /// Wanted pixel format; `None` lets the server choose.
    pub format: Option<PixelFormat>,
}

impl GrabRequest {
    /// Encodes the request.
    pub fn encode(&self) -> [u8; REQUEST_LEN] {
        let mut b = [0u8; REQUEST_LEN];
        b[..4].copy_from_slice(REQUEST_MAGIC);
        b[4] = WIRE_VERSION;
        b[5] = 1;
        b[6] = self.format.map(format_code).unwrap_or(0);
        b[8..12].copy_from_slice(&self.sequence.to_le_bytes());
        b
    }

    /// Decodes one request from the front of `buf`: `Ok(None)` when incomplete, else the
    /// request and the bytes it used.
    pub fn decode(buf: &[u8]) -> Result<Option<(GrabRequest, usize)>> {
        if buf.len() < REQUEST_LEN {
            return Ok(None);
        }
        if &buf[..4] != REQUEST_MAGIC || buf[4] != WIRE_VERSION || buf[5] != 1 {
            return Err(StereoError::Wire(format!(
                "bad request header {:02x?}",
                &buf[..6]
            )));
        }
        let format = match buf[6] {
            0 => None,
            c => Some(format_from(c)?),
        };
        let sequence = u32::from_le_bytes([buf[8], buf[9], buf[10], buf[11]]);
        Ok(Some((GrabRequest { sequence, format }, REQUEST_LEN)))
    }
}

/// One frame on the wire.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WireFrame {
    /// Pixel format of `payload`.
    pub format: PixelFormat,
    /// Side-by-side width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// The request's sequence.
    pub sequence: u32,
    /// Capture or render time (ns).
    pub timestamp_ns: u64,
    /// width × height × bytes per pixel.
    pub payload: Vec<u8>,
}

/// A server's reply.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FrameReply {
    /// A frame.
    Frame(WireFrame),
    /// The server could not produce a frame.
    Error {
        /// The request's sequence.
        sequence: u32,
        /// Why.
        message: String,
    },
}

impl FrameReply {
    /// Appends the encoded reply to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        let (status, format, seq, w, h, ts, payload): (u8, u8, u32, u32, u32, u64, &[u8]) =
            match self {
                FrameReply::Frame(f) => (
                    0,
                    format_code(f.format),
                    f.sequence,
                    f.width,
                    f.height,
                    f.timestamp_ns,
                    &f.payload,
                ),
                FrameReply::Error { sequence, message } => {
                    (1, 0, *sequence, 0, 0, 0, message.as_bytes())
                }
            };
        out.extend_from_slice(RESPONSE_MAGIC);
        out.extend_from_slice(&[WIRE_VERSION, status, format, 0]);
        out.extend_from_slice(&seq.to_le_bytes());
        out.extend_from_slice(&w.to_le_bytes());
        out.extend_from_slice(&h.to_le_bytes());
        out.extend_from_slice(&ts.to_le_bytes());
        out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
        out.extend_from_slice(payload);
    }

    /// Decodes one reply from the front of `buf`: `Ok(None)` when incomplete.
    pub fn decode(buf: &[u8]) -> Result<Option<(FrameReply, usize)>> {
        if buf.len() < RESPONSE_HEADER_LEN {
            return Ok(None);
        }
        if &buf[..4] != RESPONSE_MAGIC || buf[4] != WIRE_VERSION {
            return Err(StereoError::Wire(format!(
                "bad reply header {:02x?}",
                &buf[..5]
            )));
        }
        let u32_at = |i: usize| u32::from_le_bytes([buf[i], buf[i + 1], buf[i + 2], buf[i + 3]]);
        let status = buf[5];
        let sequence = u32_at(8);
        let width = u32_at(12);
        let height = u32_at(16);
        let mut ts = [0u8; 8];
        ts.copy_from_slice(&buf[20..28]);
        let timestamp_ns = u64::from_le_bytes(ts);
        let len = u32_at(28) as usize;
        if len > MAX_PAYLOAD {
            return Err(StereoError::Wire(format!(
                "payload of {len} bytes exceeds {MAX_PAYLOAD}"
            )));
        }
        let reply = match status {
            0 => {
                let format = format_from(buf[6])?;
                let need = width as usize * height as usize * format.bytes_per_pixel();
                if need != len || width % 2 != 0 || width == 0 || height == 0 {
                    return Err(StereoError::Wire(format!(
                        "{width}x{height} {format:?} needs {need} bytes, header says {len}"
                    )));
                }
                if buf.len() < RESPONSE_HEADER_LEN + len {
                    return Ok(None);
                }
                FrameReply::Frame(WireFrame {
                    format,
                    width,
                    height,
                    sequence,
                    timestamp_ns,
                    payload: buf[RESPONSE_HEADER_LEN..RESPONSE_HEADER_LEN + len].to_vec(),
                })
            }
            1 => {
                if buf.len() < RESPONSE_HEADER_LEN + len {
                    return Ok(None);
                }
                let text = &buf[RESPONSE_HEADER_LEN..RESPONSE_HEADER_LEN + len];
                FrameReply::Error {
                    sequence,
                    message: String::from_utf8_lossy(text).into_owned(),
                }
            }
            other => return Err(StereoError::Wire(format!("unknown status {other}"))),
        };
        Ok(Some((reply, RESPONSE_HEADER_LEN + len)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_bytes() {
        let r = GrabRequest {
            sequence: 0x0102_0304,
            format: Some(PixelFormat::Yuyv),
        };
        let b = r.encode();
        assert_eq!(b, *b"HPCQ\x01\x01\x02\x00\x04\x03\x02\x01");
        assert_eq!(GrabRequest::decode(&b).unwrap(), Some((r, 12)));
        assert_eq!(GrabRequest::decode(&b[..11]).unwrap(), None);
        assert!(GrabRequest::decode(b"XPCQ\x01\x01\x02\x00\x04\x03\x02\x01").is_err());
        assert!(GrabRequest::decode(b"HPCQ\x01\x01\x09\x00\x04\x03\x02\x01").is_err());
    }

    #[test]
    fn reply_round_trip_incomplete_and_limits() {
        let frame = FrameReply::Frame(WireFrame {
            format: PixelFormat::Gray8,
            width: 4,
            height: 2,
            sequence: 7,
            timestamp_ns: 99,
            payload: (0..8).collect(),
        });
        let mut buf = Vec::new();
        frame.encode(&mut buf);
        assert_eq!(buf.len(), RESPONSE_HEADER_LEN + 8);
        assert_eq!(&buf[..8], b"HPCF\x01\x00\x01\x00");
        for cut in 0..buf.len() {
            assert_eq!(FrameReply::decode(&buf[..cut]).unwrap(), None, "cut {cut}");
        }
        let err = FrameReply::Error {
            sequence: 3,
            message: "no scene".into(),
        };
        err.encode(&mut buf);
        let (a, n) = FrameReply::decode(&buf).unwrap().unwrap();
        assert_eq!(a, frame);
        let (b, m) = FrameReply::decode(&buf[n..]).unwrap().unwrap();
        assert_eq!(b, err);
        assert_eq!(n + m, buf.len());
        // A header whose size disagrees with its payload length is refused before allocating.
        let mut bad = buf[..RESPONSE_HEADER_LEN].to_vec();
        bad[28..32].copy_from_slice(&9u32.to_le_bytes());
        assert!(FrameReply::decode(&bad).is_err());
        bad[28..32].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(FrameReply::decode(&bad).is_err());
    }
}

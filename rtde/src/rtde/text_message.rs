//! `'M'` TEXT_MESSAGE, both directions. The controller may send one at any time, also in the
//! middle of a handshake (PolyScope X: "SafetySetup has not been confirmed yet").
//!
//! # Format
//! ```text
//! v1: u8 level | text (to the end)
//! v2: u8 msg_len | msg | u8 src_len | source | u8 level
//! ```

use super::header::{write_package, PackageType};
use super::protocol_version::ProtocolVersion;
use crate::error::Result;
use crate::wire::{put_str_u8, Reader};

/// Severity of a text message ([PY] `serialize.Message`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageLevel {
    /// 0.
    Exception,
    /// 1.
    Error,
    /// 2.
    Warning,
    /// 3.
    Info,
    /// Any other value, kept as received.
    Other(u8),
}

impl MessageLevel {
    /// From the wire value.
    pub fn from_u8(v: u8) -> Self {
        match v {
            0 => Self::Exception,
            1 => Self::Error,
            2 => Self::Warning,
            3 => Self::Info,
            v => Self::Other(v),
        }
    }

    /// The wire value.
    pub fn as_u8(self) -> u8 {
        match self {
            Self::Exception => 0,
            Self::Error => 1,
            Self::Warning => 2,
            Self::Info => 3,
            Self::Other(v) => v,
        }
    }
}

/// A text message. In v1 only `level` and `message` travel; `source` is empty on decode.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TextMessage {
    /// The text.
    pub message: String,
    /// Who sent it (v2 only).
    pub source: String,
    /// Severity.
    pub level: MessageLevel,
}

impl TextMessage {
    /// Appends the whole package in the given protocol version's layout.
    pub fn encode(&self, version: ProtocolVersion, out: &mut Vec<u8>) -> Result<()> {
        write_package(out, PackageType::TextMessage as u8, |o| {
            match version {
                ProtocolVersion::V1 => {
                    o.push(self.level.as_u8());
                    o.extend_from_slice(self.message.as_bytes());
                }
                ProtocolVersion::V2 => {
                    put_str_u8(o, &self.message, "TEXT_MESSAGE message")?;
                    put_str_u8(o, &self.source, "TEXT_MESSAGE source")?;
                    o.push(self.level.as_u8());
                }
            }
            Ok(())
        })
    }

    /// Parses the payload in the given protocol version's layout.
    pub fn decode(payload: &[u8], version: ProtocolVersion) -> Result<Self> {
        let mut r = Reader::new(payload);
        match version {
            ProtocolVersion::V1 => {
                let level = MessageLevel::from_u8(r.u8("TEXT_MESSAGE level")?);
                Ok(Self {
                    message: r.str_rest(),
                    source: String::new(),
                    level,
                })
            }
            ProtocolVersion::V2 => {
                let message = r.str_u8("TEXT_MESSAGE message")?;
                let source = r.str_u8("TEXT_MESSAGE source")?;
                let level = MessageLevel::from_u8(r.u8("TEXT_MESSAGE level")?);
                r.finish("TEXT_MESSAGE")?;
                Ok(Self {
                    message,
                    source,
                    level,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;

    #[test]
    fn golden_bytes_v1_and_v2() {
        let m = TextMessage {
            message: "hi".into(),
            source: "ur".into(),
            level: MessageLevel::Warning,
        };
        let mut out = Vec::new();
        m.encode(ProtocolVersion::V2, &mut out).unwrap();
        assert_eq!(out, [0, 10, b'M', 2, b'h', b'i', 2, b'u', b'r', 2]);
        assert_eq!(
            TextMessage::decode(&out[3..], ProtocolVersion::V2).unwrap(),
            m
        );
        out.clear();
        m.encode(ProtocolVersion::V1, &mut out).unwrap();
        assert_eq!(out, [0, 6, b'M', 2, b'h', b'i']);
        let back = TextMessage::decode(&out[3..], ProtocolVersion::V1).unwrap();
        assert_eq!(
            (back.message.as_str(), back.level),
            ("hi", MessageLevel::Warning)
        );
    }

    #[test]
    fn v2_length_beyond_payload_is_truncated_not_a_panic() {
        assert!(matches!(
            TextMessage::decode(&[200, b'a'], ProtocolVersion::V2),
            Err(Error::Truncated {
                needed: 200,
                available: 1,
                ..
            })
        ));
        let long = TextMessage {
            message: "x".repeat(256),
            source: String::new(),
            level: MessageLevel::Info,
        };
        let mut out = Vec::new();
        assert!(matches!(
            long.encode(ProtocolVersion::V2, &mut out),
            Err(Error::TooLong { len: 256, .. })
        ));
        assert!(out.is_empty());
    }
}

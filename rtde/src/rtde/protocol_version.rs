//! `'V'` REQUEST_PROTOCOL_VERSION: request `u16 version`, reply `u8 accepted`.
//!
//! # Format
//! ```text
//! request: 00 05 56 | u16 version      (ur_rtde, [PY], URCL send 2: 00 05 56 00 02)
//! reply:   00 04 56 | u8 accepted (1/0)
//! ```

use super::header::{write_package, PackageType};
use crate::error::{Error, Result};
use crate::wire::{put_u16, Reader};

/// The RTDE protocol versions. v2 adds the output frequency, recipe ids on outputs and the
/// structured text message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ProtocolVersion {
    /// Version 1 (CB3 before 3.5).
    V1 = 1,
    /// Version 2.
    V2 = 2,
}

impl ProtocolVersion {
    /// The highest version this crate speaks (URCL `MAX_RTDE_PROTOCOL_VERSION`).
    pub const MAX: ProtocolVersion = ProtocolVersion::V2;

    /// From the wire number.
    pub fn from_u16(v: u16) -> Option<Self> {
        match v {
            1 => Some(Self::V1),
            2 => Some(Self::V2),
            _ => None,
        }
    }

    /// The wire number.
    pub fn as_u16(self) -> u16 {
        self as u16
    }
}

/// Client → controller: "speak this protocol version".
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RequestProtocolVersion {
    /// The version asked for (any number; the controller answers whether it accepts).
    pub version: u16,
}

impl RequestProtocolVersion {
    /// Appends the whole package.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        write_package(out, PackageType::RequestProtocolVersion as u8, |o| {
            put_u16(o, self.version);
            Ok(())
        })
    }

    /// Parses the payload.
    pub fn decode(payload: &[u8]) -> Result<Self> {
        let mut r = Reader::new(payload);
        let version = r.u16("REQUEST_PROTOCOL_VERSION version")?;
        r.finish("REQUEST_PROTOCOL_VERSION")?;
        Ok(Self { version })
    }
}

/// Controller → client: accepted or not.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RequestProtocolVersionReply {
    /// True when the controller speaks the requested version.
    pub accepted: bool,
}

impl RequestProtocolVersionReply {
    /// Appends the whole package.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        write_package(out, PackageType::RequestProtocolVersion as u8, |o| {
            o.push(self.accepted as u8);
            Ok(())
        })
    }

    /// Parses the payload ([PY] checks it is exactly one byte).
    pub fn decode(payload: &[u8]) -> Result<Self> {
        let mut r = Reader::new(payload);
        let v = r.u8("REQUEST_PROTOCOL_VERSION reply")?;
        r.finish("REQUEST_PROTOCOL_VERSION reply")?;
        match v {
            0 | 1 => Ok(Self { accepted: v == 1 }),
            v => Err(Error::BadValue {
                what: "REQUEST_PROTOCOL_VERSION accepted",
                value: v as i64,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_bytes_of_the_reference_clients() {
        // ur_rtde, [PY] and URCL all open with V(2).
        let mut out = Vec::new();
        RequestProtocolVersion { version: 2 }
            .encode(&mut out)
            .unwrap();
        assert_eq!(out, [0x00, 0x05, 0x56, 0x00, 0x02]);
        assert_eq!(
            RequestProtocolVersion::decode(&out[3..]).unwrap().version,
            2
        );
        out.clear();
        RequestProtocolVersionReply { accepted: true }
            .encode(&mut out)
            .unwrap();
        assert_eq!(out, [0x00, 0x04, 0x56, 0x01]);
        assert!(RequestProtocolVersionReply::decode(&[0]).is_ok_and(|r| !r.accepted));
    }

    #[test]
    fn malformed_payloads() {
        assert!(matches!(
            RequestProtocolVersion::decode(&[2]),
            Err(Error::Truncated {
                needed: 2,
                available: 1,
                ..
            })
        ));
        assert!(matches!(
            RequestProtocolVersionReply::decode(&[1, 0]),
            Err(Error::Leftover { bytes: 1, .. })
        ));
        assert!(matches!(
            RequestProtocolVersionReply::decode(&[7]),
            Err(Error::BadValue { value: 7, .. })
        ));
    }
}

//! `'S'` CONTROL_PACKAGE_START: empty request, `u8 accepted` reply. The controller refuses
//! `S` without an output recipe.
//!
//! # Format
//! ```text
//! request: 00 03 53
//! reply:   00 04 53 | u8 accepted
//! ```

use super::accepted::{decode_accepted, decode_empty, encode_accepted};
use super::header::{write_package, PackageType};
use crate::error::Result;

/// Client → controller: start streaming outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Start;

impl Start {
    /// Appends the whole package.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        write_package(out, PackageType::Start as u8, |_| Ok(()))
    }

    /// Parses the (empty) payload.
    pub fn decode(payload: &[u8]) -> Result<Self> {
        decode_empty(payload, "CONTROL_PACKAGE_START").map(|_| Self)
    }
}

/// Controller → client: whether streaming started.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StartReply {
    /// True when accepted.
    pub accepted: bool,
}

impl StartReply {
    /// Appends the whole package.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        encode_accepted(PackageType::Start, self.accepted, out)
    }

    /// Parses the payload (exactly one byte, 0 or 1).
    pub fn decode(payload: &[u8]) -> Result<Self> {
        decode_accepted(payload, "CONTROL_PACKAGE_START reply").map(|accepted| Self { accepted })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;

    #[test]
    fn golden_bytes() {
        let mut out = Vec::new();
        Start.encode(&mut out).unwrap();
        StartReply { accepted: true }.encode(&mut out).unwrap();
        assert_eq!(out, [0, 3, b'S', 0, 4, b'S', 1]);
        assert!(StartReply::decode(&[1]).unwrap().accepted);
        assert!(matches!(Start::decode(&[0]), Err(Error::Leftover { .. })));
        assert!(matches!(
            StartReply::decode(&[]),
            Err(Error::Truncated { .. })
        ));
        assert!(matches!(
            StartReply::decode(&[1, 1]),
            Err(Error::Leftover { .. })
        ));
    }
}

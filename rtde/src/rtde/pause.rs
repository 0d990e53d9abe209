//! `'P'` CONTROL_PACKAGE_PAUSE: empty request, `u8 accepted` reply; inputs stay set up.
//!
//! # Format
//! ```text
//! request: 00 03 50
//! reply:   00 04 50 | u8 accepted
//! ```

use super::accepted::{decode_accepted, decode_empty, encode_accepted};
use super::header::{write_package, PackageType};
use crate::error::Result;

/// Client → controller: stop streaming outputs (inputs stay set up).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Pause;

impl Pause {
    /// Appends the whole package.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        write_package(out, PackageType::Pause as u8, |_| Ok(()))
    }

    /// Parses the (empty) payload.
    pub fn decode(payload: &[u8]) -> Result<Self> {
        decode_empty(payload, "CONTROL_PACKAGE_PAUSE").map(|_| Self)
    }
}

/// Controller → client: whether streaming paused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PauseReply {
    /// True when accepted.
    pub accepted: bool,
}

impl PauseReply {
    /// Appends the whole package.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        encode_accepted(PackageType::Pause, self.accepted, out)
    }

    /// Parses the payload (exactly one byte, 0 or 1).
    pub fn decode(payload: &[u8]) -> Result<Self> {
        decode_accepted(payload, "CONTROL_PACKAGE_PAUSE reply").map(|accepted| Self { accepted })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;

    #[test]
    fn golden_bytes() {
        let mut out = Vec::new();
        Pause.encode(&mut out).unwrap();
        PauseReply { accepted: false }.encode(&mut out).unwrap();
        assert_eq!(out, [0, 3, b'P', 0, 4, b'P', 0]);
        assert!(!PauseReply::decode(&[0]).unwrap().accepted);
        assert!(matches!(
            PauseReply::decode(&[2]),
            Err(Error::BadValue { value: 2, .. })
        ));
        assert!(matches!(Pause::decode(&[7]), Err(Error::Leftover { .. })));
    }
}

//! `'S'` CONTROL_PACKAGE_START and `'P'` CONTROL_PACKAGE_PAUSE: empty requests, `u8 accepted`
//! replies. The controller refuses `S` without an output recipe.
//!
//! # Format
//! ```text
//! request: 00 03 53  (start) / 00 03 50  (pause)
//! reply:   00 04 53 | u8 accepted    /    00 04 50 | u8 accepted
//! ```

use super::header::{write_package, PackageType};
use crate::error::{Error, Result};
use crate::wire::Reader;

fn decode_empty(payload: &[u8], what: &'static str) -> Result<()> {
    Reader::new(payload).finish(what)
}

fn decode_accepted(payload: &[u8], what: &'static str) -> Result<bool> {
    let mut r = Reader::new(payload);
    let v = r.u8(what)?;
    r.finish(what)?;
    match v {
        0 | 1 => Ok(v == 1),
        v => Err(Error::BadValue {
            what,
            value: v as i64,
        }),
    }
}

fn encode_accepted(code: PackageType, accepted: bool, out: &mut Vec<u8>) -> Result<()> {
    write_package(out, code as u8, |o| {
        o.push(accepted as u8);
        Ok(())
    })
}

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

    #[test]
    fn golden_bytes() {
        let mut out = Vec::new();
        Start.encode(&mut out).unwrap();
        Pause.encode(&mut out).unwrap();
        StartReply { accepted: true }.encode(&mut out).unwrap();
        PauseReply { accepted: false }.encode(&mut out).unwrap();
        assert_eq!(out, [0, 3, b'S', 0, 3, b'P', 0, 4, b'S', 1, 0, 4, b'P', 0]);
        assert!(StartReply::decode(&[1]).unwrap().accepted);
        assert!(!PauseReply::decode(&[0]).unwrap().accepted);
        assert!(matches!(Start::decode(&[0]), Err(Error::Leftover { .. })));
        assert!(matches!(
            StartReply::decode(&[]),
            Err(Error::Truncated { .. })
        ));
        assert!(matches!(
            PauseReply::decode(&[2]),
            Err(Error::BadValue { value: 2, .. })
        ));
    }
}

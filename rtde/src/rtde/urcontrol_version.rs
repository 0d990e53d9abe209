//! `'v'` GET_URCONTROL_VERSION: empty request; reply `u32 major, minor, bugfix, build`.
//!
//! # Format
//! ```text
//! request: 00 03 76
//! reply:   00 13 76 | u32 major | u32 minor | u32 bugfix | u32 build   (16 bytes, [PY] checks)
//! ```

use super::header::{write_package, PackageType};
use crate::error::Result;
use crate::wire::{put_u32, Reader};

/// The controller's maximum output frequency on CB3 (URCL `CB3_MAX_FREQUENCY`), Hz.
pub const CB3_MAX_FREQUENCY: f64 = 125.0;
/// The controller's maximum output frequency on e-Series (URCL `URE_MAX_FREQUENCY`), Hz.
pub const URE_MAX_FREQUENCY: f64 = 500.0;

/// Client → controller: "which URControl version are you?"
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GetUrControlVersion;

impl GetUrControlVersion {
    /// Appends the whole package.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        write_package(out, PackageType::GetUrControlVersion as u8, |_| Ok(()))
    }

    /// Parses the (empty) payload.
    pub fn decode(payload: &[u8]) -> Result<Self> {
        Reader::new(payload).finish("GET_URCONTROL_VERSION")?;
        Ok(Self)
    }
}

/// Controller → client: the URControl version, e.g. 3.15.7.106331 (CB3) or 5.11.1.108318.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct UrControlVersion {
    /// Major: 3 = CB3, 5 = e-Series, 10 = PolyScope X.
    pub major: u32,
    /// Minor.
    pub minor: u32,
    /// Bugfix.
    pub bugfix: u32,
    /// Build.
    pub build: u32,
}

impl UrControlVersion {
    /// The highest output frequency this controller delivers: 125 Hz for CB3 (major < 5, as
    /// URCL decides), 500 Hz otherwise.
    pub fn max_frequency(&self) -> f64 {
        if self.major < 5 {
            CB3_MAX_FREQUENCY
        } else {
            URE_MAX_FREQUENCY
        }
    }

    /// Appends the whole package.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        write_package(out, PackageType::GetUrControlVersion as u8, |o| {
            for v in [self.major, self.minor, self.bugfix, self.build] {
                put_u32(o, v);
            }
            Ok(())
        })
    }

    /// Parses the payload (exactly 16 bytes).
    pub fn decode(payload: &[u8]) -> Result<Self> {
        const W: &str = "GET_URCONTROL_VERSION reply";
        let mut r = Reader::new(payload);
        let v = Self {
            major: r.u32(W)?,
            minor: r.u32(W)?,
            bugfix: r.u32(W)?,
            build: r.u32(W)?,
        };
        r.finish(W)?;
        Ok(v)
    }
}

impl std::fmt::Display for UrControlVersion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}.{}.{}.{}",
            self.major, self.minor, self.bugfix, self.build
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;

    #[test]
    fn golden_bytes() {
        let mut out = Vec::new();
        GetUrControlVersion.encode(&mut out).unwrap();
        assert_eq!(out, [0x00, 0x03, 0x76]);
        out.clear();
        let v = UrControlVersion {
            major: 5,
            minor: 11,
            bugfix: 1,
            build: 108318,
        };
        v.encode(&mut out).unwrap();
        assert_eq!(
            out,
            [0x00, 0x13, 0x76, 0, 0, 0, 5, 0, 0, 0, 11, 0, 0, 0, 1, 0x00, 0x01, 0xA7, 0x1E]
        );
        assert_eq!(UrControlVersion::decode(&out[3..]).unwrap(), v);
        assert_eq!(v.to_string(), "5.11.1.108318");
        assert_eq!(v.max_frequency(), 500.0);
        let cb3 = UrControlVersion {
            major: 3,
            minor: 15,
            bugfix: 7,
            build: 106331,
        };
        assert_eq!(cb3.max_frequency(), 125.0);
        assert!(matches!(
            UrControlVersion::decode(&out[3..18]),
            Err(Error::Truncated { .. })
        ));
        assert!(matches!(
            GetUrControlVersion::decode(&[1]),
            Err(Error::Leftover { .. })
        ));
    }
}

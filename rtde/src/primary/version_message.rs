//! ROBOT_MESSAGE type 3, VERSION: sent once on connect.
//!
//! # Format
//! ```text
//! i8 project_name_len | project_name | u8 major | u8 minor | i32 bugfix (svn) | i32 build
//! | build_date (to the end)
//! ```

use crate::error::{Error, Result};
use crate::wire::{put_i32, Reader};

/// The controller's software version as the primary interface reports it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VersionMessage {
    /// "URControl".
    pub project_name: String,
    /// Major (3 = CB3, 5 = e-Series).
    pub major: u8,
    /// Minor.
    pub minor: u8,
    /// Bugfix (svn revision in older firmware).
    pub bugfix: i32,
    /// Build number.
    pub build: i32,
    /// Build date text.
    pub build_date: String,
}

impl VersionMessage {
    pub(crate) fn decode(r: &mut Reader<'_>) -> Result<Self> {
        const W: &str = "VERSION";
        let n = r.i8("VERSION project name length")?;
        if n < 0 {
            return Err(Error::BadValue {
                what: "VERSION project name length",
                value: n as i64,
            });
        }
        let project_name = crate::wire::text(r.bytes(n as usize, W)?);
        Ok(Self {
            project_name,
            major: r.u8(W)?,
            minor: r.u8(W)?,
            bugfix: r.i32(W)?,
            build: r.i32(W)?,
            build_date: r.str_rest(),
        })
    }

    pub(crate) fn encode(&self, o: &mut Vec<u8>) -> Result<()> {
        let len = self.project_name.len();
        let n = i8::try_from(len).map_err(|_| Error::TooLong {
            what: "VERSION project name",
            len,
            max: 127,
        })?;
        o.push(n as u8);
        o.extend_from_slice(self.project_name.as_bytes());
        o.push(self.major);
        o.push(self.minor);
        put_i32(o, self.bugfix);
        put_i32(o, self.build);
        o.extend_from_slice(self.build_date.as_bytes());
        Ok(())
    }
}

impl std::fmt::Display for VersionMessage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} {}.{}.{}.{} ({})",
            self.project_name, self.major, self.minor, self.bugfix, self.build, self.build_date
        )
    }
}

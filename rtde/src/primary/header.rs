//! Primary/secondary interface framing (ports 30001/30002): `i32 length` (including the
//! 5 header bytes) + `u8 type`, big-endian. Split by the length field, as RTDE.
//!
//! # Format
//! ```text
//! +------------------+------+-------------+
//! | length (i32, BE) | type | payload ... |   length = 5 + payload length
//! +------------------+------+-------------+
//! ```

use crate::error::{Error, Result};

/// Bytes of the header: `i32 length` + `u8 type`.
pub const PRIMARY_HEADER_SIZE: usize = 5;

/// The stream decoder's guard: real packages are a few kB; a larger length means a broken
/// stream, and nothing is buffered for it.
pub const MAX_PRIMARY_PACKAGE_SIZE: usize = 1 << 20;

/// The primary interface port (all robot messages, accepts URScript).
pub const PRIMARY_PORT: u16 = 30001;
/// The secondary interface port (state and VERSION only, accepts URScript).
pub const SECONDARY_PORT: u16 = 30002;

/// Primary package types (URCL `primary/package_header.h` `RobotPackageType`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageType {
    /// 255 (-1 as i8): DISCONNECT.
    Disconnect,
    /// 5: MODBUS_INFO_MESSAGE.
    ModbusInfo,
    /// 16: ROBOT_STATE, a list of sub-packages.
    RobotState,
    /// 20: ROBOT_MESSAGE (text, version, key, error code, runtime exception, ...).
    RobotMessage,
    /// 22: HMC_MESSAGE.
    HmcMessage,
    /// 23: SAFETY_SETUP_BROADCAST_MESSAGE.
    SafetySetupBroadcast,
    /// 24: SAFETY_COMPLIANCE_TOLERANCES_MESSAGE.
    SafetyComplianceTolerances,
    /// 25: PROGRAM_STATE_MESSAGE.
    ProgramState,
    /// Anything else.
    Unknown(u8),
}

impl MessageType {
    /// From the wire value.
    pub fn from_u8(v: u8) -> Self {
        match v {
            255 => Self::Disconnect,
            5 => Self::ModbusInfo,
            16 => Self::RobotState,
            20 => Self::RobotMessage,
            22 => Self::HmcMessage,
            23 => Self::SafetySetupBroadcast,
            24 => Self::SafetyComplianceTolerances,
            25 => Self::ProgramState,
            v => Self::Unknown(v),
        }
    }

    /// The wire value.
    pub fn as_u8(self) -> u8 {
        match self {
            Self::Disconnect => 255,
            Self::ModbusInfo => 5,
            Self::RobotState => 16,
            Self::RobotMessage => 20,
            Self::HmcMessage => 22,
            Self::SafetySetupBroadcast => 23,
            Self::SafetyComplianceTolerances => 24,
            Self::ProgramState => 25,
            Self::Unknown(v) => v,
        }
    }
}

/// One whole primary package inside a buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PrimaryFrame<'a> {
    /// The type byte.
    pub code: u8,
    /// The payload, exactly `length - 5` bytes.
    pub payload: &'a [u8],
}

/// Checks whether `buf` starts with a whole primary package and returns its length.
///
/// `Err(Incomplete)` means "buffer more"; a length below 5 or above
/// [`MAX_PRIMARY_PACKAGE_SIZE`] is [`Error::BadLength`] (the stream must be closed).
pub fn check_primary(buf: &[u8]) -> Result<usize> {
    if buf.len() < 4 {
        return Err(Error::Incomplete);
    }
    let len = i32::from_be_bytes([buf[0], buf[1], buf[2], buf[3]]) as i64;
    if len < PRIMARY_HEADER_SIZE as i64 || len > MAX_PRIMARY_PACKAGE_SIZE as i64 {
        return Err(Error::BadLength {
            what: "primary package length",
            length: len,
            min: PRIMARY_HEADER_SIZE as i64,
            max: MAX_PRIMARY_PACKAGE_SIZE as i64,
        });
    }
    let len = len as usize;
    if buf.len() < len {
        return Err(Error::Incomplete);
    }
    Ok(len)
}

/// Splits the first primary package off `buf`: the frame and the bytes it used.
pub fn parse_primary(buf: &[u8]) -> Result<(PrimaryFrame<'_>, usize)> {
    let len = check_primary(buf)?;
    Ok((
        PrimaryFrame {
            code: buf[4],
            payload: &buf[PRIMARY_HEADER_SIZE..len],
        },
        len,
    ))
}

/// Appends one package with a 4-byte length + 1-byte type header (used for packages and
/// ROBOT_STATE sub-packages alike); patches the length afterwards.
pub(crate) fn write_with_header(
    out: &mut Vec<u8>,
    code: u8,
    payload: impl FnOnce(&mut Vec<u8>) -> Result<()>,
) -> Result<()> {
    let start = out.len();
    out.extend_from_slice(&[0, 0, 0, 0, code]);
    if let Err(e) = payload(out) {
        out.truncate(start);
        return Err(e);
    }
    let len = out.len() - start;
    if len > MAX_PRIMARY_PACKAGE_SIZE {
        out.truncate(start);
        return Err(Error::TooLong {
            what: "primary package",
            len,
            max: MAX_PRIMARY_PACKAGE_SIZE,
        });
    }
    out[start..start + 4].copy_from_slice(&(len as u32).to_be_bytes());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn framing_incomplete_and_guards() {
        let pkg = [0, 0, 0, 7, 20, 0xAA, 0xBB];
        for n in 0..pkg.len() {
            assert!(matches!(check_primary(&pkg[..n]), Err(Error::Incomplete)));
        }
        let (f, used) = parse_primary(&pkg).unwrap();
        assert_eq!((f.code, f.payload, used), (20, &[0xAA, 0xBB][..], 7));
        assert!(matches!(
            check_primary(&[0, 0, 0, 4, 16]),
            Err(Error::BadLength { length: 4, .. })
        ));
        assert!(matches!(
            check_primary(&[0x7F, 0xFF, 0xFF, 0xFF]),
            Err(Error::BadLength { .. })
        ));
        assert!(matches!(
            check_primary(&[0xFF, 0xFF, 0xFF, 0xFF]),
            Err(Error::BadLength { length: -1, .. })
        ));
        assert_eq!(MessageType::from_u8(255), MessageType::Disconnect);
        assert_eq!(MessageType::from_u8(16).as_u8(), 16);
    }
}

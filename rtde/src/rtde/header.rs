//! RTDE package framing: `u16 size` (including the 3 header bytes) + `u8 type`, big-endian.
//!
//! TCP is a byte stream, so packages are split by the size field, never by `read()`:
//! [`check`] walks one package without allocating and answers [`Error::Incomplete`] until it
//! is fully buffered; [`parse`] then hands out the package's type and payload.
//!
//! # Format
//! ```text
//! +--------+--------+------+-----------------+
//! | size (u16, BE)  | type | payload ...     |   size = 3 + payload length
//! +--------+--------+------+-----------------+
//! ```

use crate::error::{Error, Result};

/// Bytes of the header: `u16 size` + `u8 type`.
pub const HEADER_SIZE: usize = 3;

/// The largest package the size field can describe (the guard of the stream decoder).
pub const MAX_PACKAGE_SIZE: usize = u16::MAX as usize;

/// RTDE package types, with their ASCII letter and value (URCL `rtde/package_header.h`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum PackageType {
    /// `'V'` = 86: REQUEST_PROTOCOL_VERSION.
    RequestProtocolVersion = b'V',
    /// `'v'` = 118: GET_URCONTROL_VERSION.
    GetUrControlVersion = b'v',
    /// `'M'` = 77: TEXT_MESSAGE.
    TextMessage = b'M',
    /// `'U'` = 85: DATA_PACKAGE.
    DataPackage = b'U',
    /// `'O'` = 79: CONTROL_PACKAGE_SETUP_OUTPUTS.
    SetupOutputs = b'O',
    /// `'I'` = 73: CONTROL_PACKAGE_SETUP_INPUTS.
    SetupInputs = b'I',
    /// `'S'` = 83: CONTROL_PACKAGE_START.
    Start = b'S',
    /// `'P'` = 80: CONTROL_PACKAGE_PAUSE.
    Pause = b'P',
}

impl PackageType {
    /// The type for a wire value; `None` for values RTDE does not define.
    pub fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            b'V' => Self::RequestProtocolVersion,
            b'v' => Self::GetUrControlVersion,
            b'M' => Self::TextMessage,
            b'U' => Self::DataPackage,
            b'O' => Self::SetupOutputs,
            b'I' => Self::SetupInputs,
            b'S' => Self::Start,
            b'P' => Self::Pause,
            _ => return None,
        })
    }

    /// The wire value.
    pub fn as_u8(self) -> u8 {
        self as u8
    }

    /// A readable name for logs and errors.
    pub fn name(self) -> &'static str {
        match self {
            Self::RequestProtocolVersion => "REQUEST_PROTOCOL_VERSION",
            Self::GetUrControlVersion => "GET_URCONTROL_VERSION",
            Self::TextMessage => "TEXT_MESSAGE",
            Self::DataPackage => "DATA_PACKAGE",
            Self::SetupOutputs => "CONTROL_PACKAGE_SETUP_OUTPUTS",
            Self::SetupInputs => "CONTROL_PACKAGE_SETUP_INPUTS",
            Self::Start => "CONTROL_PACKAGE_START",
            Self::Pause => "CONTROL_PACKAGE_PAUSE",
        }
    }
}

/// One whole package inside a buffer: its type byte and payload (header stripped).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame<'a> {
    /// The raw type byte (see [`PackageType::from_u8`]).
    pub code: u8,
    /// The payload, exactly `size - 3` bytes.
    pub payload: &'a [u8],
}

impl Frame<'_> {
    /// The package type, if RTDE defines the code.
    pub fn package_type(&self) -> Option<PackageType> {
        PackageType::from_u8(self.code)
    }
}

/// Checks whether `buf` starts with a whole package and returns its total size.
///
/// `Err(Incomplete)` means "buffer more bytes"; a size below the header's own 3 bytes is a
/// [`Error::BadLength`] (the stream can not be re-synchronised and must be closed).
pub fn check(buf: &[u8]) -> Result<usize> {
    if buf.len() < HEADER_SIZE {
        return Err(Error::Incomplete);
    }
    let size = u16::from_be_bytes([buf[0], buf[1]]) as usize;
    if size < HEADER_SIZE {
        return Err(Error::BadLength {
            what: "RTDE package size",
            length: size as i64,
            min: HEADER_SIZE as i64,
            max: MAX_PACKAGE_SIZE as i64,
        });
    }
    if buf.len() < size {
        return Err(Error::Incomplete);
    }
    Ok(size)
}

/// Splits the first package off `buf`: the frame and the number of bytes it used.
pub fn parse(buf: &[u8]) -> Result<(Frame<'_>, usize)> {
    let size = check(buf)?;
    Ok((
        Frame {
            code: buf[2],
            payload: &buf[HEADER_SIZE..size],
        },
        size,
    ))
}

/// Appends one package: header, then whatever `payload` writes; patches the size afterwards.
pub(crate) fn write_package(
    out: &mut Vec<u8>,
    code: u8,
    payload: impl FnOnce(&mut Vec<u8>) -> Result<()>,
) -> Result<()> {
    let start = out.len();
    out.extend_from_slice(&[0, 0, code]);
    if let Err(e) = payload(out) {
        out.truncate(start);
        return Err(e);
    }
    let size = out.len() - start;
    if size > MAX_PACKAGE_SIZE {
        out.truncate(start);
        return Err(Error::TooLong {
            what: "RTDE package",
            len: size,
            max: MAX_PACKAGE_SIZE,
        });
    }
    out[start..start + 2].copy_from_slice(&(size as u16).to_be_bytes());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn incomplete_until_whole_package_is_buffered() {
        let pkg = [0x00, 0x05, b'V', 0x00, 0x02];
        for n in 0..pkg.len() {
            assert!(matches!(check(&pkg[..n]), Err(Error::Incomplete)), "{n}");
        }
        assert_eq!(check(&pkg).unwrap(), 5);
        let mut two = pkg.to_vec();
        two.extend_from_slice(&[0x00, 0x03, b'v']);
        let (frame, used) = parse(&two).unwrap();
        assert_eq!((frame.code, frame.payload, used), (b'V', &[0u8, 2][..], 5));
        let (frame, used) = parse(&two[5..]).unwrap();
        assert_eq!((frame.code, frame.payload.len(), used), (b'v', 0, 3));
    }

    #[test]
    fn size_below_header_is_an_error() {
        for size in 0..3u8 {
            let err = check(&[0, size, b'U', 0, 0]).unwrap_err();
            assert!(matches!(err, Error::BadLength { length, .. } if length == size as i64));
        }
    }

    #[test]
    fn package_type_letters() {
        let all = [
            (PackageType::RequestProtocolVersion, 86),
            (PackageType::GetUrControlVersion, 118),
            (PackageType::TextMessage, 77),
            (PackageType::DataPackage, 85),
            (PackageType::SetupOutputs, 79),
            (PackageType::SetupInputs, 73),
            (PackageType::Start, 83),
            (PackageType::Pause, 80),
        ];
        for (t, v) in all {
            assert_eq!(t.as_u8(), v);
            assert_eq!(PackageType::from_u8(v), Some(t));
        }
        assert_eq!(PackageType::from_u8(b'X'), None);
    }

    #[test]
    fn oversized_package_is_refused_and_buffer_untouched() {
        let mut out = vec![1, 2];
        let err = write_package(&mut out, b'M', |o| {
            o.resize(o.len() + MAX_PACKAGE_SIZE, 0);
            Ok(())
        })
        .unwrap_err();
        assert!(matches!(err, Error::TooLong { .. }));
        assert_eq!(out, vec![1, 2]);
    }
}

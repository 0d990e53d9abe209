//! ROBOT_MESSAGE type 6, ERROR_CODE (C<code>A<argument>).
//!
//! # Format
//! ```text
//! i32 code | i32 argument | i32 report_level | u8 data_type | u32 data | text (to the end)
//! ```
//! `data_type` is one byte as in UR's client interface description and URCL's
//! `ErrorCodeMessage` (printed via `static_cast<int>`); the reference notes list it as u32.

use crate::error::Result;
use crate::wire::{put_i32, put_u32, Reader};

/// Report level of an error code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ReportLevel {
    /// 0.
    Debug,
    /// 1.
    Info,
    /// 2 (protective stops are reported with this level).
    Warning,
    /// 3.
    Violation,
    /// 4.
    Fault,
    /// 5.
    CriticalFault,
    /// 128 + n: developer levels, and anything else.
    Other(i32),
}

impl ReportLevel {
    /// From the wire value.
    pub fn from_i32(v: i32) -> Self {
        match v {
            0 => Self::Debug,
            1 => Self::Info,
            2 => Self::Warning,
            3 => Self::Violation,
            4 => Self::Fault,
            5 => Self::CriticalFault,
            v => Self::Other(v),
        }
    }

    /// The wire value.
    pub fn as_i32(self) -> i32 {
        match self {
            Self::Debug => 0,
            Self::Info => 1,
            Self::Warning => 2,
            Self::Violation => 3,
            Self::Fault => 4,
            Self::CriticalFault => 5,
            Self::Other(v) => v,
        }
    }

    /// VIOLATION, FAULT and CRITICAL_FAULT stop a program (URCL `sendScriptMonitorExecution`).
    pub fn is_error(self) -> bool {
        matches!(self, Self::Violation | Self::Fault | Self::CriticalFault)
    }

    /// The level's name.
    pub fn name(self) -> String {
        match self {
            Self::Debug => "DEBUG".into(),
            Self::Info => "INFO".into(),
            Self::Warning => "WARNING".into(),
            Self::Violation => "VIOLATION".into(),
            Self::Fault => "FAULT".into(),
            Self::CriticalFault => "CRITICAL_FAULT".into(),
            Self::Other(v) => format!("LEVEL_{v}"),
        }
    }
}

/// An error code message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ErrorCodeMessage {
    /// Code (C…); 210 = the interface is read-only (not in remote control).
    pub code: i32,
    /// Argument (A…).
    pub argument: i32,
    /// Report level.
    pub level: ReportLevel,
    /// Data type.
    pub data_type: u8,
    /// Data.
    pub data: u32,
    /// Text.
    pub text: String,
}

impl ErrorCodeMessage {
    pub(crate) fn decode(r: &mut Reader<'_>) -> Result<Self> {
        const W: &str = "ERROR_CODE";
        Ok(Self {
            code: r.i32(W)?,
            argument: r.i32(W)?,
            level: ReportLevel::from_i32(r.i32(W)?),
            data_type: r.u8(W)?,
            data: r.u32(W)?,
            text: r.str_rest(),
        })
    }

    pub(crate) fn encode(&self, o: &mut Vec<u8>) -> Result<()> {
        put_i32(o, self.code);
        put_i32(o, self.argument);
        put_i32(o, self.level.as_i32());
        o.push(self.data_type);
        put_u32(o, self.data);
        o.extend_from_slice(self.text.as_bytes());
        Ok(())
    }
}

//! ROBOT_MESSAGE (type 20): `u64 timestamp | i8 source | u8 message_type | body`.
//!
//! Message types: 0 TEXT (text to the end), 3 VERSION, 6 ERROR_CODE, 7 KEY,
//! 10 RUNTIME_EXCEPTION; others are kept raw.

use super::error_code::ErrorCodeMessage;
use super::key_message::KeyMessage;
use super::runtime_exception::RuntimeExceptionMessage;
use super::version_message::VersionMessage;
use crate::error::Result;
use crate::wire::{put_u64, Reader};

/// Robot message type numbers.
pub mod message_type {
    /// TEXT.
    pub const TEXT: u8 = 0;
    /// VERSION.
    pub const VERSION: u8 = 3;
    /// SAFETY_MODE.
    pub const SAFETY_MODE: u8 = 5;
    /// ERROR_CODE.
    pub const ERROR_CODE: u8 = 6;
    /// KEY.
    pub const KEY: u8 = 7;
    /// RUNTIME_EXCEPTION.
    pub const RUNTIME_EXCEPTION: u8 = 10;
}

/// The body of a robot message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RobotMessageBody {
    /// 0: plain text (e.g. `textmsg` output).
    Text(String),
    /// 3.
    Version(VersionMessage),
    /// 6.
    ErrorCode(ErrorCodeMessage),
    /// 7.
    Key(KeyMessage),
    /// 10.
    RuntimeException(RuntimeExceptionMessage),
    /// Any other message type, body kept raw.
    Unknown {
        /// The message type.
        kind: u8,
        /// The body.
        body: Vec<u8>,
    },
}

impl RobotMessageBody {
    /// The message type number.
    pub fn kind(&self) -> u8 {
        match self {
            Self::Text(_) => message_type::TEXT,
            Self::Version(_) => message_type::VERSION,
            Self::ErrorCode(_) => message_type::ERROR_CODE,
            Self::Key(_) => message_type::KEY,
            Self::RuntimeException(_) => message_type::RUNTIME_EXCEPTION,
            Self::Unknown { kind, .. } => *kind,
        }
    }
}

/// A robot message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RobotMessage {
    /// Controller time stamp.
    pub timestamp: u64,
    /// Source (-2 for VERSION on real controllers).
    pub source: i8,
    /// The message.
    pub body: RobotMessageBody,
}

impl RobotMessage {
    /// A message with timestamp 0 and source -2, as the mock sends them.
    pub fn new(body: RobotMessageBody) -> Self {
        Self {
            timestamp: 0,
            source: -2,
            body,
        }
    }

    /// Parses the payload of a type-20 package. Every body ends with text to the end of the
    /// package, so there are no leftovers to check.
    pub fn decode(payload: &[u8]) -> Result<Self> {
        let mut r = Reader::new(payload);
        let timestamp = r.u64("ROBOT_MESSAGE timestamp")?;
        let source = r.i8("ROBOT_MESSAGE source")?;
        let kind = r.u8("ROBOT_MESSAGE type")?;
        let body = match kind {
            message_type::TEXT => RobotMessageBody::Text(r.str_rest()),
            message_type::VERSION => RobotMessageBody::Version(VersionMessage::decode(&mut r)?),
            message_type::ERROR_CODE => {
                RobotMessageBody::ErrorCode(ErrorCodeMessage::decode(&mut r)?)
            }
            message_type::KEY => RobotMessageBody::Key(KeyMessage::decode(&mut r)?),
            message_type::RUNTIME_EXCEPTION => {
                RobotMessageBody::RuntimeException(RuntimeExceptionMessage::decode(&mut r)?)
            }
            kind => RobotMessageBody::Unknown {
                kind,
                body: r.rest().to_vec(),
            },
        };
        Ok(Self {
            timestamp,
            source,
            body,
        })
    }

    pub(crate) fn encode_payload(&self, o: &mut Vec<u8>) -> Result<()> {
        put_u64(o, self.timestamp);
        o.push(self.source as u8);
        o.push(self.body.kind());
        match &self.body {
            RobotMessageBody::Text(t) => {
                o.extend_from_slice(t.as_bytes());
                Ok(())
            }
            RobotMessageBody::Version(m) => m.encode(o),
            RobotMessageBody::ErrorCode(m) => m.encode(o),
            RobotMessageBody::Key(m) => m.encode(o),
            RobotMessageBody::RuntimeException(m) => m.encode(o),
            RobotMessageBody::Unknown { body, .. } => {
                o.extend_from_slice(body);
                Ok(())
            }
        }
    }
}

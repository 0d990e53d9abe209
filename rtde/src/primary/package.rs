//! Every primary-interface package the controller sends, decoded by type.

use super::header::{write_with_header, MessageType, PrimaryFrame};
use super::robot_message::RobotMessage;
use super::robot_state::{ParseMode, RobotState};
use crate::error::Result;

/// A package from the primary (or secondary) interface.
#[derive(Debug, Clone, PartialEq)]
pub enum PrimaryPackage {
    /// 16.
    RobotState(RobotState),
    /// 20.
    RobotMessage(RobotMessage),
    /// Any other type (HMC, MODBUS, safety setup, program state...), kept raw.
    Unknown {
        /// The type byte.
        code: u8,
        /// The payload.
        payload: Vec<u8>,
    },
}

impl PrimaryPackage {
    /// Decodes one frame (see [`super::header::parse_primary`]).
    pub fn decode(frame: PrimaryFrame<'_>, mode: ParseMode) -> Result<Self> {
        Ok(match MessageType::from_u8(frame.code) {
            MessageType::RobotState => Self::RobotState(RobotState::decode(frame.payload, mode)?),
            MessageType::RobotMessage => Self::RobotMessage(RobotMessage::decode(frame.payload)?),
            _ => Self::Unknown {
                code: frame.code,
                payload: frame.payload.to_vec(),
            },
        })
    }

    /// Appends the whole package.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        match self {
            Self::RobotState(s) => write_with_header(out, 16, |o| s.encode_payload(o)),
            Self::RobotMessage(m) => write_with_header(out, 20, |o| m.encode_payload(o)),
            Self::Unknown { code, payload } => write_with_header(out, *code, |o| {
                o.extend_from_slice(payload);
                Ok(())
            }),
        }
    }
}

//! Every RTDE package, by direction: what a client sends ([`ClientPackage`], decoded by the
//! mock) and what a controller sends ([`ControllerPackage`], decoded by the client).
//!
//! The direction matters because request and reply share a type letter but not a layout; the
//! protocol version matters for `O`, `M` and output `U`. Unknown type letters decode to
//! `Unknown` so a stream can skip them.

use super::data_package::DataPackage;
use super::header::{Frame, PackageType};
use super::pause::{Pause, PauseReply};
use super::protocol_version::{
    ProtocolVersion, RequestProtocolVersion, RequestProtocolVersionReply,
};
use super::setup_inputs::{SetupInputs, SetupInputsReply};
use super::setup_outputs::{SetupOutputs, SetupOutputsReply};
use super::start::{Start, StartReply};
use super::text_message::TextMessage;
use super::urcontrol_version::{GetUrControlVersion, UrControlVersion};
use crate::error::Result;

/// A package from client to controller.
#[derive(Debug, Clone, PartialEq)]
pub enum ClientPackage {
    /// `V`.
    RequestProtocolVersion(RequestProtocolVersion),
    /// `v`.
    GetUrControlVersion(GetUrControlVersion),
    /// `M`.
    TextMessage(TextMessage),
    /// `O`.
    SetupOutputs(SetupOutputs),
    /// `I`.
    SetupInputs(SetupInputs),
    /// `S`.
    Start(Start),
    /// `P`.
    Pause(Pause),
    /// `U` (inputs; always with recipe id).
    Data(DataPackage),
    /// A type letter RTDE does not define, kept raw.
    Unknown {
        /// The type byte.
        code: u8,
        /// The payload.
        payload: Vec<u8>,
    },
}

impl ClientPackage {
    /// Decodes one frame (see [`super::header::parse`]).
    pub fn decode(frame: Frame<'_>, version: ProtocolVersion) -> Result<Self> {
        let p = frame.payload;
        Ok(match frame.package_type() {
            Some(PackageType::RequestProtocolVersion) => {
                Self::RequestProtocolVersion(RequestProtocolVersion::decode(p)?)
            }
            Some(PackageType::GetUrControlVersion) => {
                Self::GetUrControlVersion(GetUrControlVersion::decode(p)?)
            }
            Some(PackageType::TextMessage) => Self::TextMessage(TextMessage::decode(p, version)?),
            Some(PackageType::SetupOutputs) => {
                Self::SetupOutputs(SetupOutputs::decode(p, version)?)
            }
            Some(PackageType::SetupInputs) => Self::SetupInputs(SetupInputs::decode(p)?),
            Some(PackageType::Start) => Self::Start(Start::decode(p)?),
            Some(PackageType::Pause) => Self::Pause(Pause::decode(p)?),
            Some(PackageType::DataPackage) => Self::Data(DataPackage::decode(p, true)?),
            None => Self::Unknown {
                code: frame.code,
                payload: p.to_vec(),
            },
        })
    }

    /// Appends the whole package (`version` selects the text message layout).
    pub fn encode(&self, version: ProtocolVersion, out: &mut Vec<u8>) -> Result<()> {
        match self {
            Self::RequestProtocolVersion(m) => m.encode(out),
            Self::GetUrControlVersion(m) => m.encode(out),
            Self::TextMessage(m) => m.encode(version, out),
            Self::SetupOutputs(m) => m.encode(out),
            Self::SetupInputs(m) => m.encode(out),
            Self::Start(m) => m.encode(out),
            Self::Pause(m) => m.encode(out),
            Self::Data(m) => m.encode(out),
            Self::Unknown { code, payload } => super::header::write_package(out, *code, |o| {
                o.extend_from_slice(payload);
                Ok(())
            }),
        }
    }

    /// A short name for logs and errors.
    pub fn name(&self) -> String {
        match self {
            Self::RequestProtocolVersion(_) => "REQUEST_PROTOCOL_VERSION".into(),
            Self::GetUrControlVersion(_) => "GET_URCONTROL_VERSION".into(),
            Self::TextMessage(_) => "TEXT_MESSAGE".into(),
            Self::SetupOutputs(_) => "CONTROL_PACKAGE_SETUP_OUTPUTS".into(),
            Self::SetupInputs(_) => "CONTROL_PACKAGE_SETUP_INPUTS".into(),
            Self::Start(_) => "CONTROL_PACKAGE_START".into(),
            Self::Pause(_) => "CONTROL_PACKAGE_PAUSE".into(),
            Self::Data(_) => "DATA_PACKAGE".into(),
            Self::Unknown { code, .. } => format!("unknown package type {code}"),
        }
    }
}

/// A package from controller to client.
#[derive(Debug, Clone, PartialEq)]
pub enum ControllerPackage {
    /// `V` reply.
    ProtocolVersionReply(RequestProtocolVersionReply),
    /// `v` reply.
    UrControlVersion(UrControlVersion),
    /// `M`.
    TextMessage(TextMessage),
    /// `O` reply.
    SetupOutputsReply(SetupOutputsReply),
    /// `I` reply.
    SetupInputsReply(SetupInputsReply),
    /// `S` reply.
    StartReply(StartReply),
    /// `P` reply.
    PauseReply(PauseReply),
    /// `U` (outputs; recipe id only from v2).
    Data(DataPackage),
    /// A type letter RTDE does not define, kept raw.
    Unknown {
        /// The type byte.
        code: u8,
        /// The payload.
        payload: Vec<u8>,
    },
}

impl ControllerPackage {
    /// Decodes one frame (see [`super::header::parse`]).
    pub fn decode(frame: Frame<'_>, version: ProtocolVersion) -> Result<Self> {
        let p = frame.payload;
        Ok(match frame.package_type() {
            Some(PackageType::RequestProtocolVersion) => {
                Self::ProtocolVersionReply(RequestProtocolVersionReply::decode(p)?)
            }
            Some(PackageType::GetUrControlVersion) => {
                Self::UrControlVersion(UrControlVersion::decode(p)?)
            }
            Some(PackageType::TextMessage) => Self::TextMessage(TextMessage::decode(p, version)?),
            Some(PackageType::SetupOutputs) => {
                Self::SetupOutputsReply(SetupOutputsReply::decode(p, version)?)
            }
            Some(PackageType::SetupInputs) => Self::SetupInputsReply(SetupInputsReply::decode(p)?),
            Some(PackageType::Start) => Self::StartReply(StartReply::decode(p)?),
            Some(PackageType::Pause) => Self::PauseReply(PauseReply::decode(p)?),
            Some(PackageType::DataPackage) => {
                Self::Data(DataPackage::decode(p, version >= ProtocolVersion::V2)?)
            }
            None => Self::Unknown {
                code: frame.code,
                payload: p.to_vec(),
            },
        })
    }

    /// Appends the whole package (`version` selects the text message layout).
    pub fn encode(&self, version: ProtocolVersion, out: &mut Vec<u8>) -> Result<()> {
        match self {
            Self::ProtocolVersionReply(m) => m.encode(out),
            Self::UrControlVersion(m) => m.encode(out),
            Self::TextMessage(m) => m.encode(version, out),
            Self::SetupOutputsReply(m) => m.encode(out),
            Self::SetupInputsReply(m) => m.encode(out),
            Self::StartReply(m) => m.encode(out),
            Self::PauseReply(m) => m.encode(out),
            Self::Data(m) => m.encode(out),
            Self::Unknown { code, payload } => super::header::write_package(out, *code, |o| {
                o.extend_from_slice(payload);
                Ok(())
            }),
        }
    }

    /// A short name for logs and errors.
    pub fn name(&self) -> String {
        match self {
            Self::ProtocolVersionReply(_) => "REQUEST_PROTOCOL_VERSION reply".into(),
            Self::UrControlVersion(_) => "GET_URCONTROL_VERSION reply".into(),
            Self::TextMessage(_) => "TEXT_MESSAGE".into(),
            Self::SetupOutputsReply(_) => "CONTROL_PACKAGE_SETUP_OUTPUTS reply".into(),
            Self::SetupInputsReply(_) => "CONTROL_PACKAGE_SETUP_INPUTS reply".into(),
            Self::StartReply(_) => "CONTROL_PACKAGE_START reply".into(),
            Self::PauseReply(_) => "CONTROL_PACKAGE_PAUSE reply".into(),
            Self::Data(_) => "DATA_PACKAGE".into(),
            Self::Unknown { code, .. } => format!("unknown package type {code}"),
        }
    }
}

//! ROBOT_STATE (type 16): a list of sub-packages, each `u32 length` (including its 5-byte
//! header) + `u8 type` + body. Every sub-package is parsed by a reader bounded to its own
//! length, so a wrong body can never run into the next one; unknown types are skipped.

use super::header::write_with_header;
use super::joint_data::JointData;
use super::kinematics_info::KinematicsInfo;
use super::robot_mode_data::RobotModeData;
use crate::error::{Error, Result};
use crate::wire::Reader;

/// How strictly to parse: live streams are lenient (a newer firmware may append fields),
/// tests are strict (URCL `setStrictMode`, "meant for testing only").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ParseMode {
    /// Leftover bytes of a known sub-package are ignored; a known sub-package too short for
    /// its fields is kept as `Unknown`.
    #[default]
    Lenient,
    /// Leftover or missing bytes are errors.
    Strict,
}

/// ROBOT_STATE sub-package type numbers.
pub mod sub_type {
    /// ROBOT_MODE_DATA.
    pub const ROBOT_MODE_DATA: u8 = 0;
    /// JOINT_DATA.
    pub const JOINT_DATA: u8 = 1;
    /// TOOL_DATA.
    pub const TOOL_DATA: u8 = 2;
    /// MASTERBOARD_DATA.
    pub const MASTERBOARD_DATA: u8 = 3;
    /// CARTESIAN_INFO.
    pub const CARTESIAN_INFO: u8 = 4;
    /// KINEMATICS_INFO.
    pub const KINEMATICS_INFO: u8 = 5;
    /// CONFIGURATION_DATA.
    pub const CONFIGURATION_DATA: u8 = 6;
    /// FORCE_MODE_DATA.
    pub const FORCE_MODE_DATA: u8 = 7;
    /// ADDITIONAL_INFO.
    pub const ADDITIONAL_INFO: u8 = 8;
    /// CALIBRATION_DATA.
    pub const CALIBRATION_DATA: u8 = 9;
    /// SAFETY_DATA.
    pub const SAFETY_DATA: u8 = 10;
    /// TOOL_COMM_INFO.
    pub const TOOL_COMM_INFO: u8 = 11;
    /// TOOL_MODE_INFO.
    pub const TOOL_MODE_INFO: u8 = 12;
}

/// One sub-package of ROBOT_STATE.
#[derive(Debug, Clone, PartialEq)]
pub enum SubPackage {
    /// 0.
    RobotModeData(RobotModeData),
    /// 1.
    JointData(JointData),
    /// 5.
    KinematicsInfo(KinematicsInfo),
    /// Any other type, body kept raw.
    Unknown {
        /// The sub-package type.
        kind: u8,
        /// Its body.
        body: Vec<u8>,
    },
}

impl SubPackage {
    /// The sub-package type number.
    pub fn kind(&self) -> u8 {
        match self {
            Self::RobotModeData(_) => sub_type::ROBOT_MODE_DATA,
            Self::JointData(_) => sub_type::JOINT_DATA,
            Self::KinematicsInfo(_) => sub_type::KINEMATICS_INFO,
            Self::Unknown { kind, .. } => *kind,
        }
    }

    fn decode(kind: u8, body: &[u8], mode: ParseMode) -> Result<Self> {
        let mut r = Reader::new(body);
        let (parsed, what) = match kind {
            sub_type::ROBOT_MODE_DATA => (
                RobotModeData::decode(&mut r).map(Self::RobotModeData),
                "ROBOT_MODE_DATA",
            ),
            sub_type::JOINT_DATA => (JointData::decode(&mut r).map(Self::JointData), "JOINT_DATA"),
            sub_type::KINEMATICS_INFO => (
                KinematicsInfo::decode(&mut r).map(Self::KinematicsInfo),
                "KINEMATICS_INFO",
            ),
            _ => {
                return Ok(Self::Unknown {
                    kind,
                    body: body.to_vec(),
                })
            }
        };
        match (parsed, mode) {
            (Ok(p), ParseMode::Strict) => r.finish(what).map(|_| p),
            (Ok(p), ParseMode::Lenient) => {
                if r.remaining() > 0 {
                    tracing::debug!(
                        sub_package = what,
                        bytes = r.remaining(),
                        "ignoring leftover bytes"
                    );
                }
                Ok(p)
            }
            (Err(e), ParseMode::Strict) => Err(e),
            (Err(e), ParseMode::Lenient) => {
                tracing::debug!(sub_package = what, error = %e, "keeping unparsable sub-package raw");
                Ok(Self::Unknown {
                    kind,
                    body: body.to_vec(),
                })
            }
        }
    }

    fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        write_with_header(out, self.kind(), |o| {
            match self {
                Self::RobotModeData(m) => m.encode(o),
                Self::JointData(m) => m.encode(o),
                Self::KinematicsInfo(m) => m.encode(o),
                Self::Unknown { body, .. } => o.extend_from_slice(body),
            }
            Ok(())
        })
    }
}

/// A ROBOT_STATE package.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RobotState {
    /// The sub-packages in wire order.
    pub sub_packages: Vec<SubPackage>,
}

impl RobotState {
    /// Parses the payload of a type-16 package.
    pub fn decode(payload: &[u8], mode: ParseMode) -> Result<Self> {
        let mut r = Reader::new(payload);
        let mut sub_packages = Vec::new();
        while r.remaining() > 0 {
            let len = r.u32("ROBOT_STATE sub-package length")? as usize;
            let kind = r.u8("ROBOT_STATE sub-package type")?;
            if len < 5 {
                return Err(Error::BadLength {
                    what: "ROBOT_STATE sub-package length",
                    length: len as i64,
                    min: 5,
                    max: payload.len() as i64,
                });
            }
            let body = r.bytes(len - 5, "ROBOT_STATE sub-package body")?;
            sub_packages.push(SubPackage::decode(kind, body, mode)?);
        }
        Ok(Self { sub_packages })
    }

    /// Appends the sub-packages (the payload of a type-16 package).
    pub(crate) fn encode_payload(&self, out: &mut Vec<u8>) -> Result<()> {
        self.sub_packages.iter().try_for_each(|s| s.encode(out))
    }

    /// The ROBOT_MODE_DATA sub-package, if present.
    pub fn robot_mode_data(&self) -> Option<&RobotModeData> {
        self.sub_packages.iter().find_map(|s| match s {
            SubPackage::RobotModeData(m) => Some(m),
            _ => None,
        })
    }

    /// The JOINT_DATA sub-package, if present.
    pub fn joint_data(&self) -> Option<&JointData> {
        self.sub_packages.iter().find_map(|s| match s {
            SubPackage::JointData(m) => Some(m),
            _ => None,
        })
    }

    /// The KINEMATICS_INFO sub-package, if present.
    pub fn kinematics_info(&self) -> Option<&KinematicsInfo> {
        self.sub_packages.iter().find_map(|s| match s {
            SubPackage::KinematicsInfo(m) => Some(m),
            _ => None,
        })
    }
}

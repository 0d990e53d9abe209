//! The primary interface (30001; 30002 carries state and VERSION only): framing, ROBOT_STATE
//! sub-packages and robot messages, decode and encode. Bytes only: no sockets here.

mod error_code;
mod header;
mod joint_data;
mod key_message;
mod kinematics_info;
mod package;
mod robot_message;
mod robot_mode_data;
mod robot_state;
mod runtime_exception;
mod version_message;

pub use error_code::{ErrorCodeMessage, ReportLevel};
pub use header::{
    check_primary, parse_primary, MessageType, PrimaryFrame, MAX_PRIMARY_PACKAGE_SIZE,
    PRIMARY_HEADER_SIZE, PRIMARY_PORT, SECONDARY_PORT,
};
pub use joint_data::{JointData, JointState};
pub use key_message::{KeyMessage, PROGRAM_STARTED, PROGRAM_STOPPED};
pub use kinematics_info::KinematicsInfo;
pub use package::PrimaryPackage;
pub use robot_message::{message_type, RobotMessage, RobotMessageBody};
pub use robot_mode_data::RobotModeData;
pub use robot_state::{sub_type, ParseMode, RobotState, SubPackage};
pub use runtime_exception::RuntimeExceptionMessage;
pub use version_message::VersionMessage;

#[cfg(test)]
mod tests;

//! RTDE (port 30004): framing, every package type in both directions, the field table and
//! recipes. Bytes only: no sockets here.

mod accepted;
mod data_package;
mod field_table;
mod header;
mod package;
mod pause;
mod protocol_version;
mod recipe;
mod setup_inputs;
mod setup_outputs;
mod start;
mod text_message;
mod types;
mod ur_rtde_recipe;
mod urcontrol_version;

/// The RTDE port of a UR controller.
pub const RTDE_PORT: u16 = 30004;

pub use data_package::{decode_values, encode_data, split_data, DataPackage};
pub use field_table::FIELDS;
pub use header::{check, parse, Frame, PackageType, HEADER_SIZE, MAX_PACKAGE_SIZE};
pub use package::{ClientPackage, ControllerPackage};
pub use pause::{Pause, PauseReply};
pub use protocol_version::{ProtocolVersion, RequestProtocolVersion, RequestProtocolVersionReply};
pub use recipe::{field_type, join_names, split_names, Recipe, RecipeField, MAX_NAME_LIST_BYTES};
pub use setup_inputs::{SetupInputs, SetupInputsReply};
pub use setup_outputs::{SetupOutputs, SetupOutputsReply};
pub use start::{Start, StartReply};
pub use text_message::{MessageLevel, TextMessage};
pub use types::{FieldStatus, RtdeType, Value};
pub use ur_rtde_recipe::UR_RTDE_RECEIVE_RECIPE;
pub use urcontrol_version::{
    GetUrControlVersion, UrControlVersion, CB3_MAX_FREQUENCY, URE_MAX_FREQUENCY,
};

//! mock-ur3: a simulated UR3 controller and ZED Mini that speaks the real UR protocols.
#![deny(missing_docs)]

mod error;
pub mod script;
pub mod sim;

pub use error::MockError;

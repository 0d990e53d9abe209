//! URScript: typed instructions and programs framed as the controller wants them. Every
//! number is checked finite and every name and text validated when the value is built, so
//! nothing a caller passes can inject script text.

mod number;
mod program;

pub use number::{Ident, Num, Register, Text, EXTERNAL_REGISTER_MIN, REGISTER_MAX};
pub use program::{Instruction, JointTarget, MoveJ, Program, ProgramKind, ScriptText};

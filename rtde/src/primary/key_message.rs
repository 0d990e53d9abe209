//! ROBOT_MESSAGE type 7, KEY: program start/stop notifications among others.
//!
//! # Format
//! ```text
//! i32 code | i32 argument | u8 title_len | title | text (to the end)
//! ```

use crate::error::Result;
use crate::wire::{put_i32, put_str_u8, Reader};

/// KEY title when a program started; the text is the program name.
pub const PROGRAM_STARTED: &str = "PROGRAM_XXX_STARTED";
/// KEY title when a program stopped; the text is the program name.
pub const PROGRAM_STOPPED: &str = "PROGRAM_XXX_STOPPED";

/// A KEY message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyMessage {
    /// Message code.
    pub code: i32,
    /// Message argument.
    pub argument: i32,
    /// Title, e.g. [`PROGRAM_STARTED`].
    pub title: String,
    /// Text, e.g. the program name.
    pub text: String,
}

impl KeyMessage {
    /// A "program started" message for `program`.
    pub fn program_started(program: &str) -> Self {
        Self {
            code: 0,
            argument: 0,
            title: PROGRAM_STARTED.into(),
            text: program.into(),
        }
    }

    /// A "program stopped" message for `program`.
    pub fn program_stopped(program: &str) -> Self {
        Self {
            code: 0,
            argument: 0,
            title: PROGRAM_STOPPED.into(),
            text: program.into(),
        }
    }

    pub(crate) fn decode(r: &mut Reader<'_>) -> Result<Self> {
        const W: &str = "KEY";
        Ok(Self {
            code: r.i32(W)?,
            argument: r.i32(W)?,
            title: r.str_u8("KEY title")?,
            text: r.str_rest(),
        })
    }

    pub(crate) fn encode(&self, o: &mut Vec<u8>) -> Result<()> {
        put_i32(o, self.code);
        put_i32(o, self.argument);
        put_str_u8(o, &self.title, "KEY title")?;
        o.extend_from_slice(self.text.as_bytes());
        Ok(())
    }
}

//! ROBOT_MESSAGE type 10, RUNTIME_EXCEPTION: a compile or runtime error of a program.
//!
//! # Format
//! ```text
//! u32 line | u32 column | text (to the end)
//! ```

use crate::error::Result;
use crate::wire::{put_u32, Reader};

/// Where and why a program failed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RuntimeExceptionMessage {
    /// Script line.
    pub line: u32,
    /// Script column.
    pub column: u32,
    /// The controller's text.
    pub text: String,
}

impl RuntimeExceptionMessage {
    pub(crate) fn decode(r: &mut Reader<'_>) -> Result<Self> {
        const W: &str = "RUNTIME_EXCEPTION";
        Ok(Self {
            line: r.u32(W)?,
            column: r.u32(W)?,
            text: r.str_rest(),
        })
    }

    pub(crate) fn encode(&self, o: &mut Vec<u8>) -> Result<()> {
        put_u32(o, self.line);
        put_u32(o, self.column);
        o.extend_from_slice(self.text.as_bytes());
        Ok(())
    }
}

//! Shared by `'S'` and `'P'`: empty requests and `u8 accepted` replies.

use super::header::{write_package, PackageType};
use crate::error::{Error, Result};
use crate::wire::Reader;

pub(crate) fn decode_empty(payload: &[u8], what: &'static str) -> Result<()> {
    Reader::new(payload).finish(what)
}

pub(crate) fn decode_accepted(payload: &[u8], what: &'static str) -> Result<bool> {
    let mut r = Reader::new(payload);
    let v = r.u8(what)?;
    r.finish(what)?;
    match v {
        0 | 1 => Ok(v == 1),
        v => Err(Error::BadValue {
            what,
            value: v as i64,
        }),
    }
}

pub(crate) fn encode_accepted(code: PackageType, accepted: bool, out: &mut Vec<u8>) -> Result<()> {
    write_package(out, code as u8, |o| {
        o.push(accepted as u8);
        Ok(())
    })
}

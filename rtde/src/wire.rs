//! Protocol-neutral byte helpers: a bounded big-endian reader and writer functions.
//!
//! The reader never reads past the slice it was given (a package or sub-package), so a
//! declared length can never make a parser run into the next package, and every short read is
//! a [`Error::Truncated`] naming the field.

use byteorder::{BigEndian, ByteOrder};

use crate::error::{Error, Result};

/// A cursor over exactly one package's (or sub-package's) bytes.
#[derive(Debug, Clone)]
pub(crate) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub(crate) fn new(buf: &'a [u8]) -> Self {
        Reader { buf, pos: 0 }
    }

    pub(crate) fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    pub(crate) fn bytes(&mut self, n: usize, what: &'static str) -> Result<&'a [u8]> {
        if self.remaining() < n {
            return Err(Error::Truncated {
                what,
                needed: n,
                available: self.remaining(),
            });
        }
        let out = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(out)
    }

    pub(crate) fn rest(&mut self) -> &'a [u8] {
        let out = &self.buf[self.pos..];
        self.pos = self.buf.len();
        out
    }

    pub(crate) fn u8(&mut self, what: &'static str) -> Result<u8> {
        Ok(self.bytes(1, what)?[0])
    }

    pub(crate) fn i8(&mut self, what: &'static str) -> Result<i8> {
        Ok(self.u8(what)? as i8)
    }

    pub(crate) fn bool(&mut self, what: &'static str) -> Result<bool> {
        Ok(self.u8(what)? != 0)
    }

    pub(crate) fn u16(&mut self, what: &'static str) -> Result<u16> {
        Ok(BigEndian::read_u16(self.bytes(2, what)?))
    }

    pub(crate) fn u32(&mut self, what: &'static str) -> Result<u32> {
        Ok(BigEndian::read_u32(self.bytes(4, what)?))
    }

    pub(crate) fn i32(&mut self, what: &'static str) -> Result<i32> {
        Ok(BigEndian::read_i32(self.bytes(4, what)?))
    }

    pub(crate) fn u64(&mut self, what: &'static str) -> Result<u64> {
        Ok(BigEndian::read_u64(self.bytes(8, what)?))
    }

    pub(crate) fn f32(&mut self, what: &'static str) -> Result<f32> {
        Ok(BigEndian::read_f32(self.bytes(4, what)?))
    }

    pub(crate) fn f64(&mut self, what: &'static str) -> Result<f64> {
        Ok(BigEndian::read_f64(self.bytes(8, what)?))
    }

    /// Text with a u8 length prefix.
    pub(crate) fn str_u8(&mut self, what: &'static str) -> Result<String> {
        let n = self.u8(what)? as usize;
        Ok(text(self.bytes(n, what)?))
    }

    /// Text to the end of the package.
    pub(crate) fn str_rest(&mut self) -> String {
        text(self.rest())
    }

    /// Strict end: anything left is an error.
    pub(crate) fn finish(&self, what: &'static str) -> Result<()> {
        match self.remaining() {
            0 => Ok(()),
            bytes => Err(Error::Leftover { what, bytes }),
        }
    }
}

/// Controller text is ASCII or Latin-1 in practice; never fail on it, keep what can be read.
pub(crate) fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

pub(crate) fn put_u16(out: &mut Vec<u8>, v: u16) {
    out.extend_from_slice(&v.to_be_bytes());
}

pub(crate) fn put_u32(out: &mut Vec<u8>, v: u32) {
    out.extend_from_slice(&v.to_be_bytes());
}

pub(crate) fn put_i32(out: &mut Vec<u8>, v: i32) {
    out.extend_from_slice(&v.to_be_bytes());
}

pub(crate) fn put_u64(out: &mut Vec<u8>, v: u64) {
    out.extend_from_slice(&v.to_be_bytes());
}

pub(crate) fn put_f32(out: &mut Vec<u8>, v: f32) {
    out.extend_from_slice(&v.to_be_bytes());
}

pub(crate) fn put_f64(out: &mut Vec<u8>, v: f64) {
    out.extend_from_slice(&v.to_be_bytes());
}

/// Text with a u8 length prefix; longer than 255 bytes is an error.
pub(crate) fn put_str_u8(out: &mut Vec<u8>, s: &str, what: &'static str) -> Result<()> {
    let len = s.len();
    let n = u8::try_from(len).map_err(|_| Error::TooLong {
        what,
        len,
        max: 255,
    })?;
    out.push(n);
    out.extend_from_slice(s.as_bytes());
    Ok(())
}

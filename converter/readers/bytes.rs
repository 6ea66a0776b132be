//! Bounds-checked reading of binary headers: every read names the offset it failed at.

use crate::ConvertError;
use std::path::Path;

pub struct ByteReader<'a> {
    pub bytes: &'a [u8],
    pub pos: usize,
    pub path: &'a Path,
}

impl<'a> ByteReader<'a> {
    pub fn new(bytes: &'a [u8], path: &'a Path) -> Self {
        ByteReader { bytes, pos: 0, path }
    }

    pub fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], ConvertError> {
        if self.bytes.len() - self.pos < n {
            return Err(ConvertError::Malformed {
                path: self.path.to_path_buf(),
                offset: self.pos as u64,
                expected: format!("{n} bytes of {what}"),
                found: format!("end of file after {} bytes", self.bytes.len() - self.pos),
            });
        }
        let s = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    pub fn i32_le(&mut self, what: &str) -> Result<i32, ConvertError> {
        Ok(i32::from_le_bytes(self.take(4, what)?.try_into().unwrap()))
    }
    pub fn f32_le(&mut self, what: &str) -> Result<f32, ConvertError> {
        Ok(f32::from_le_bytes(self.take(4, what)?.try_into().unwrap()))
    }
    pub fn i32_be(&mut self, what: &str) -> Result<i32, ConvertError> {
        Ok(i32::from_be_bytes(self.take(4, what)?.try_into().unwrap()))
    }
    pub fn f32_be(&mut self, what: &str) -> Result<f32, ConvertError> {
        Ok(f32::from_be_bytes(self.take(4, what)?.try_into().unwrap()))
    }

    pub fn malformed(&self, offset: usize, expected: impl Into<String>, found: impl Into<String>) -> ConvertError {
        ConvertError::Malformed {
            path: self.path.to_path_buf(),
            offset: offset as u64,
            expected: expected.into(),
            found: found.into(),
        }
    }
}

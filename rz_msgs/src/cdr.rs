//! A small CDR (XCDR1, little-endian) encoder and a bounds-checked decoder, as used by ROS 2.
//!
//! Alignment is relative to the start of the body, i.e. after the 4-byte encapsulation
//! header: every primitive is aligned to its own size (8 for 64-bit values). Strings are a
//! `u32` length counting the NUL terminator, the bytes, then NUL. Sequences are a `u32` count,
//! then the elements.

use crate::MsgError;

/// The encapsulation header for CDR little-endian with zero options.
pub const ENCAPSULATION_CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Appends CDR-encoded primitives to a buffer that starts with the encapsulation header.
#[derive(Debug)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::with_capacity(64)
    }
}

impl CdrWriter {
    /// A writer whose buffer already holds the encapsulation header.
    pub fn with_capacity(capacity: usize) -> Self {
        let mut buf = Vec::with_capacity(capacity + 4);
        buf.extend_from_slice(&ENCAPSULATION_CDR_LE);
        Self { buf }
    }

    fn align(&mut self, n: usize) {
        let body = self.buf.len() - 4;
        let pad = (n - body % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    /// Writes a `uint8`.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    /// Writes a `bool` as one byte.
    pub fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }
    /// Writes a `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes an `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes a `uint64`.
    pub fn u64(&mut self, v: u64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes a `float32`.
    pub fn f32(&mut self, v: f32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes a `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes a sequence length prefix. Lengths above `u32::MAX` cannot be represented in CDR;
    /// such a sequence is a programming error far outside any message this crate carries.
    fn len(&mut self, n: usize) {
        self.u32(u32::try_from(n).unwrap_or(u32::MAX));
    }
    /// Writes a `string`.
    pub fn string(&mut self, s: &str) {
        self.len(s.len() + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    /// Writes a `float64[]`.
    pub fn f64_seq(&mut self, v: &[f64]) {
        self.len(v.len());
        if !v.is_empty() {
            self.align(8);
        }
        for x in v {
            self.buf.extend_from_slice(&x.to_le_bytes());
        }
    }
    /// Writes a `float32[]`.
    pub fn f32_seq(&mut self, v: &[f32]) {
        self.len(v.len());
        for x in v {
            self.buf.extend_from_slice(&x.to_le_bytes());
        }
    }
    /// Writes an `int64[]`.
    pub fn i64_seq(&mut self, v: &[i64]) {
        self.len(v.len());
        if !v.is_empty() {
            self.align(8);
        }
        for x in v {
            self.buf.extend_from_slice(&x.to_le_bytes());
        }
    }
    /// The encoded bytes, encapsulation header included.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

/// Reads CDR primitives from a message body, checking every bound.
#[derive(Debug)]
pub struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header (CDR little-endian; options ignored) and returns a
    /// reader over the body.
    pub fn new(bytes: &'a [u8]) -> Result<Self, MsgError> {
        match bytes {
            [0x00, 0x01, _, _, body @ ..] => Ok(Self { body, pos: 0 }),
            _ => Err(MsgError::BadHeader {
                found: bytes.iter().take(4).copied().collect(),
            }),
        }
    }

    fn align(&mut self, n: usize) {
        self.pos += (n - self.pos % n) % n;
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], MsgError> {
        let available = self.body.len().saturating_sub(self.pos);
        if n > available {
            return Err(MsgError::Truncated {
                offset: self.pos,
                needed: n,
                available,
            });
        }
        let s = &self.body[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], MsgError> {
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N)?);
        Ok(out)
    }

    /// Reads a `uint8`.
    pub fn u8(&mut self) -> Result<u8, MsgError> {
        Ok(self.array::<1>()?[0])
    }
    /// Reads a `bool`, rejecting bytes other than 0 and 1.
    pub fn bool(&mut self, field: &'static str) -> Result<bool, MsgError> {
        let offset = self.pos;
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            value => Err(MsgError::BadBool {
                field,
                value,
                offset,
            }),
        }
    }
    /// Reads a `uint32`.
    pub fn u32(&mut self) -> Result<u32, MsgError> {
        self.align(4);
        Ok(u32::from_le_bytes(self.array()?))
    }
    /// Reads an `int32`.
    pub fn i32(&mut self) -> Result<i32, MsgError> {
        self.align(4);
        Ok(i32::from_le_bytes(self.array()?))
    }
    /// Reads a `uint64`.
    pub fn u64(&mut self) -> Result<u64, MsgError> {
        self.align(8);
        Ok(u64::from_le_bytes(self.array()?))
    }
    /// Reads a `float32`.
    pub fn f32(&mut self) -> Result<f32, MsgError> {
        self.align(4);
        Ok(f32::from_le_bytes(self.array()?))
    }
    /// Reads a `float64`.
    pub fn f64(&mut self) -> Result<f64, MsgError> {
        self.align(8);
        Ok(f64::from_le_bytes(self.array()?))
    }

    /// Reads a length prefix and checks that `len * elem` bytes can follow (after aligning to
    /// `elem_align`), so a corrupt prefix never triggers a huge allocation.
    fn seq_len(
        &mut self,
        field: &'static str,
        elem: usize,
        elem_align: usize,
    ) -> Result<usize, MsgError> {
        let offset = self.pos.next_multiple_of(4);
        let length = self.u32()?;
        let mut start = self.pos;
        if length > 0 {
            start = start.next_multiple_of(elem_align);
        }
        let available = self.body.len().saturating_sub(start);
        let n = length as usize;
        if n.checked_mul(elem).is_none_or(|bytes| bytes > available) {
            return Err(MsgError::AbsurdLength {
                field,
                length,
                offset,
                available,
            });
        }
        Ok(n)
    }

    /// Reads a `string`.
    pub fn string(&mut self, field: &'static str) -> Result<String, MsgError> {
        let offset = self.pos.next_multiple_of(4);
        let n = self.seq_len(field, 1, 1)?;
        if n == 0 {
            // Some writers encode an empty string as length 0 without a terminator.
            return Ok(String::new());
        }
        let bytes = self.take(n)?;
        match bytes.split_last() {
            Some((0, text)) => std::str::from_utf8(text)
                .map(str::to_owned)
                .map_err(|_| MsgError::BadString { field, offset }),
            _ => Err(MsgError::BadString { field, offset }),
        }
    }
    /// Reads a `float64[]`.
    pub fn f64_seq(&mut self, field: &'static str) -> Result<Vec<f64>, MsgError> {
        let n = self.seq_len(field, 8, 8)?;
        if n > 0 {
            self.align(8);
        }
        (0..n).map(|_| self.f64()).collect()
    }
    /// Reads a `float32[]`.
    pub fn f32_seq(&mut self, field: &'static str) -> Result<Vec<f32>, MsgError> {
        let n = self.seq_len(field, 4, 4)?;
        (0..n).map(|_| self.f32()).collect()
    }
    /// Reads an `int64[]`.
    pub fn i64_seq(&mut self, field: &'static str) -> Result<Vec<i64>, MsgError> {
        let n = self.seq_len(field, 8, 8)?;
        if n > 0 {
            self.align(8);
        }
        (0..n)
            .map(|_| {
                self.align(8);
                Ok(i64::from_le_bytes(self.array()?))
            })
            .collect()
    }

    /// Accepts at most 3 bytes of trailing alignment padding after the last field.
    pub fn finish(self) -> Result<(), MsgError> {
        let extra = self.body.len().saturating_sub(self.pos);
        if extra > 3 {
            return Err(MsgError::TrailingBytes {
                extra,
                body_len: self.body.len(),
            });
        }
        Ok(())
    }
}

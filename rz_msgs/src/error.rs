//! The crate's error type: every variant carries the offsets and sizes involved.

use thiserror::Error;

/// Why CDR bytes could not be decoded into a message.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum MsgError {
    /// The buffer ended before a field could be read.
    #[error("CDR data truncated: needed {needed} bytes at offset {offset}, only {available} left")]
    Truncated {
        /// Offset in the body (after the encapsulation header) where the read started.
        offset: usize,
        /// Bytes the field needed.
        needed: usize,
        /// Bytes that were left.
        available: usize,
    },
    /// The 4-byte encapsulation header is missing or not CDR little-endian.
    #[error("bad CDR encapsulation header {found:02x?} (expected 00 01 xx xx, CDR little-endian)")]
    BadHeader {
        /// The header bytes found (fewer than 4 when the buffer is shorter).
        found: Vec<u8>,
    },
    /// A sequence or string length prefix is larger than the rest of the buffer allows.
    #[error("absurd length {length} for `{field}` at offset {offset}: only {available} bytes left")]
    AbsurdLength {
        /// The field being decoded.
        field: &'static str,
        /// The decoded length prefix.
        length: u32,
        /// Offset of the length prefix in the body.
        offset: usize,
        /// Bytes left in the buffer after the prefix.
        available: usize,
    },
    /// A string is not NUL-terminated or is not UTF-8.
    #[error("invalid string for `{field}` at offset {offset}")]
    BadString {
        /// The field being decoded.
        field: &'static str,
        /// Offset of the string's length prefix in the body.
        offset: usize,
    },
    /// A bool byte was neither 0 nor 1.
    #[error("invalid bool {value} for `{field}` at offset {offset}")]
    BadBool {
        /// The field being decoded.
        field: &'static str,
        /// The byte found.
        value: u8,
        /// Offset of the byte in the body.
        offset: usize,
    },
    /// More bytes follow the message than the at most 3 bytes of alignment padding.
    #[error("{extra} unexpected trailing bytes after the message (body length {body_len})")]
    TrailingBytes {
        /// Bytes left after the last field.
        extra: usize,
        /// Length of the body.
        body_len: usize,
    },
    /// A message struct asked the decoder for something CDR cannot carry (a programming
    /// error in this crate's types, never caused by the bytes).
    #[error("message layout: {0}")]
    Layout(String),
    /// [`crate::AnyMessage::from_cdr`] was given a type name this crate does not know.
    #[error("unknown message type `{0}`")]
    UnknownType(String),
}

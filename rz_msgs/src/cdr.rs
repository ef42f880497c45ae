//! CDR (XCDR1, little-endian) as ROS 2 puts it on the wire, derived from the message structs
//! through serde: one layout for the bag files and for ros2-client's DDS traffic.
//!
//! - **Encoding** is `cdr-encoding`'s serde serializer, the very codec ros2-client (RustDDS)
//!   publishes with; [`encode`] only puts the encapsulation header in front.
//! - **Decoding** is [`decode`]: a serde deserializer over the bounds-checked [`CdrReader`].
//!   `cdr-encoding`'s own deserializer is not used for untrusted bytes because it accepts a
//!   string whose last byte is not NUL (it logs a warning and keeps the bytes) and names
//!   neither field nor offset in its errors; this one rejects every malformed input with a
//!   [`MsgError`] that does (`tests/fuzz_cdr.rs`, `tests/serde_cdr.rs`).
//!
//! Alignment is relative to the start of the body, i.e. after the 4-byte encapsulation
//! header: every primitive is aligned to its own size (8 for 64-bit values). Strings are a
//! `u32` length counting the NUL terminator, the bytes, then NUL. Sequences are a `u32` count,
//! then the elements. Structs are their fields in order, with nothing between them.

use byteorder::LittleEndian;
use serde::de::{self, DeserializeOwned, DeserializeSeed, SeqAccess, Visitor};
use serde::{Deserializer, Serialize};

use crate::MsgError;

/// The encapsulation header for CDR little-endian with zero options.
pub const ENCAPSULATION_CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// `msg` as CDR little-endian bytes, encapsulation header `00 01 00 00` first.
///
/// Every message of this crate is primitives, strings and sequences of known length, which
/// `cdr-encoding` always serialises; the one way it could fail, a sequence of 2^32 elements or
/// more, is far outside what the struct types carry, so it is a panic naming the type.
pub fn encode<M: Serialize>(msg: &M) -> Vec<u8> {
    // 1 KiB holds a Hopper-sized step's largest message (SearchInfo, K = 20: 644 bytes) without
    // growing; from 256 bytes, growing made SearchInfo's encoding ~1.4x slower (BENCHMARKS.md).
    let mut buf = Vec::with_capacity(1024);
    buf.extend_from_slice(&ENCAPSULATION_CDR_LE);
    // The serializer counts alignment from its own first byte: the body's start.
    if let Err(e) = cdr_encoding::to_writer::<M, LittleEndian, _>(&mut buf, msg) {
        panic!("{} cannot be CDR-encoded: {e}", std::any::type_name::<M>());
    }
    buf
}

/// Decodes CDR bytes (encapsulation header first) into `M`; any malformed input, including
/// more than 3 bytes of padding after the last field, is an error.
pub fn decode<M: DeserializeOwned>(bytes: &[u8]) -> Result<M, MsgError> {
    let mut de = Decoder {
        r: CdrReader::new(bytes)?,
        field: "",
    };
    let msg = M::deserialize(&mut de)?;
    de.r.finish()?;
    Ok(msg)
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
        self.pos = self.pos.next_multiple_of(n);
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

    /// The next `N` bytes after aligning to `N`: one primitive of that size.
    fn primitive<const N: usize>(&mut self) -> Result<[u8; N], MsgError> {
        self.align(N);
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N)?);
        Ok(out)
    }

    /// Reads a `bool`, rejecting bytes other than 0 and 1.
    pub fn bool(&mut self, field: &'static str) -> Result<bool, MsgError> {
        let offset = self.pos;
        match self.primitive::<1>()?[0] {
            0 => Ok(false),
            1 => Ok(true),
            value => Err(MsgError::BadBool {
                field,
                value,
                offset,
            }),
        }
    }

    /// Reads a string or sequence length prefix and checks that as many bytes follow (every
    /// element takes at least one), so a corrupt prefix never triggers a huge allocation.
    pub fn seq_len(&mut self, field: &'static str) -> Result<usize, MsgError> {
        let offset = self.pos.next_multiple_of(4);
        let length = u32::from_le_bytes(self.primitive()?);
        let available = self.body.len().saturating_sub(self.pos);
        let n = length as usize;
        if n > available {
            return Err(MsgError::AbsurdLength {
                field,
                length,
                offset,
                available,
            });
        }
        Ok(n)
    }

    /// Reads a `string`: NUL-terminated UTF-8 (an empty string may come as length 0).
    pub fn string(&mut self, field: &'static str) -> Result<String, MsgError> {
        let offset = self.pos.next_multiple_of(4);
        let n = self.seq_len(field)?;
        if n == 0 {
            // Some writers encode an empty string as length 0 without a terminator.
            return Ok(String::new());
        }
        match self.take(n)?.split_last() {
            Some((0, text)) => std::str::from_utf8(text)
                .map(str::to_owned)
                .map_err(|_| MsgError::BadString { field, offset }),
            _ => Err(MsgError::BadString { field, offset }),
        }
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

/// The serde deserializer behind [`decode`]: the struct's field being read names the errors.
struct Decoder<'a> {
    r: CdrReader<'a>,
    field: &'static str,
}

macro_rules! primitive {
    ($($method:ident => $ty:ty, $visit:ident;)*) => {
        $(
            fn $method<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, MsgError> {
                visitor.$visit(<$ty>::from_le_bytes(self.r.primitive()?))
            }
        )*
    };
}

impl<'de> Deserializer<'de> for &mut Decoder<'_> {
    type Error = MsgError;

    primitive! {
        deserialize_u8 => u8, visit_u8;
        deserialize_u16 => u16, visit_u16;
        deserialize_u32 => u32, visit_u32;
        deserialize_u64 => u64, visit_u64;
        deserialize_i8 => i8, visit_i8;
        deserialize_i16 => i16, visit_i16;
        deserialize_i32 => i32, visit_i32;
        deserialize_i64 => i64, visit_i64;
        deserialize_f32 => f32, visit_f32;
        deserialize_f64 => f64, visit_f64;
    }

    fn deserialize_bool<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, MsgError> {
        visitor.visit_bool(self.r.bool(self.field)?)
    }

    fn deserialize_str<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, MsgError> {
        visitor.visit_string(self.r.string(self.field)?)
    }

    fn deserialize_string<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, MsgError> {
        self.deserialize_str(visitor)
    }

    fn deserialize_seq<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, MsgError> {
        let left = self.r.seq_len(self.field)?;
        visitor.visit_seq(Elements {
            de: self,
            fields: None,
            next: 0,
            left,
        })
    }

    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, MsgError> {
        let outer = self.field;
        let value = visitor.visit_seq(Elements {
            de: &mut *self,
            fields: Some(fields),
            next: 0,
            left: fields.len(),
        })?;
        self.field = outer;
        Ok(value)
    }

    /// CDR is not self-describing: what a message type asks for must be named.
    fn deserialize_any<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, MsgError> {
        Err(MsgError::Layout(format!(
            "field `{}` needs a type CDR cannot describe by itself",
            self.field
        )))
    }

    serde::forward_to_deserialize_any! {
        i128 u128 char bytes byte_buf option unit unit_struct newtype_struct tuple
        tuple_struct map enum identifier ignored_any
    }
}

/// A sequence's elements or a struct's fields, in order; a struct's field names the errors.
struct Elements<'a, 'b> {
    de: &'a mut Decoder<'b>,
    fields: Option<&'static [&'static str]>,
    next: usize,
    left: usize,
}

impl<'de> SeqAccess<'de> for Elements<'_, '_> {
    type Error = MsgError;

    fn next_element_seed<T: DeserializeSeed<'de>>(
        &mut self,
        seed: T,
    ) -> Result<Option<T::Value>, MsgError> {
        if self.left == 0 {
            return Ok(None);
        }
        if let Some(name) = self.fields.and_then(|f| f.get(self.next)) {
            self.de.field = name;
        }
        self.next += 1;
        self.left -= 1;
        seed.deserialize(&mut *self.de).map(Some)
    }

    fn size_hint(&self) -> Option<usize> {
        Some(self.left)
    }
}

impl de::Error for MsgError {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        Self::Layout(msg.to_string())
    }
}

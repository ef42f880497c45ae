//! Length checks of MCAP records before the `mcap` crate parses them.
//!
//! `mcap` (0.26, through binrw) reserves the full declared length of every string, byte array
//! and map inside a record before reading it, whatever the record's own length: a 22-byte file
//! whose Header record declares a 1.7 GB profile string made the recovery scan allocate
//! 1.7 GB (found by `fuzz/fuzz_targets/mcap_read.rs`; regression test
//! `tests/fuzz_bags.rs::regression_header_string_length_past_the_record`). Every record this
//! crate hands to `mcap` goes through [`check_record`] first, which walks the record's layout
//! (MCAP spec, all opcodes `mcap` parses) and refuses any length prefix that runs past the
//! record, so what `mcap` allocates is bounded by the record's size.

use mcap::records::op;

/// A cursor over one record body that refuses prefixes longer than what is left.
struct Fields<'a> {
    body: &'a [u8],
    pos: usize,
}

impl Fields<'_> {
    fn left(&self) -> usize {
        self.body.len() - self.pos
    }

    fn skip(&mut self, n: usize, what: &str) -> Result<(), String> {
        if n > self.left() {
            return Err(format!(
                "{what} needs {n} bytes at {}, record has {} left",
                self.pos,
                self.left()
            ));
        }
        self.pos += n;
        Ok(())
    }

    fn u32(&mut self, what: &str) -> Result<usize, String> {
        let at = self.pos;
        self.skip(4, what)?;
        let b: [u8; 4] = self.body[at..at + 4]
            .try_into()
            .map_err(|_| what.to_owned())?;
        Ok(u32::from_le_bytes(b) as usize)
    }

    fn u64(&mut self, what: &str) -> Result<u64, String> {
        let at = self.pos;
        self.skip(8, what)?;
        let b: [u8; 8] = self.body[at..at + 8]
            .try_into()
            .map_err(|_| what.to_owned())?;
        Ok(u64::from_le_bytes(b))
    }

    /// A `u32`-prefixed string or byte array.
    fn prefixed32(&mut self, what: &str) -> Result<(), String> {
        let n = self.u32(what)?;
        self.skip(n, what)
    }

    /// A `u64`-prefixed byte array.
    fn prefixed64(&mut self, what: &str) -> Result<(), String> {
        let n = self.u64(what)?;
        let n = usize::try_from(n).map_err(|_| format!("{what}: length {n} overflows"))?;
        self.skip(n, what)
    }

    /// A `u32` byte length, then entries inside it: `entry` checks one entry on a cursor over
    /// the map's bytes.
    fn map(
        &mut self,
        what: &str,
        entry: impl Fn(&mut Fields<'_>) -> Result<(), String>,
    ) -> Result<(), String> {
        let n = self.u32(what)?;
        let start = self.pos;
        self.skip(n, what)?;
        let mut inner = Fields {
            body: &self.body[start..start + n],
            pos: 0,
        };
        while inner.left() > 0 {
            entry(&mut inner)?;
        }
        Ok(())
    }

    fn string_map(&mut self, what: &str) -> Result<(), String> {
        self.map(what, |m| {
            m.prefixed32(what)?;
            m.prefixed32(what)
        })
    }

    /// A map or array of fixed-size entries.
    fn fixed_entries(&mut self, what: &str, size: usize) -> Result<(), String> {
        self.map(what, |m| m.skip(size, what))
    }
}

/// Checks that every length prefix of the record `op` with body `body` fits in the body.
pub(crate) fn check_record(opcode: u8, body: &[u8]) -> Result<(), String> {
    let mut f = Fields { body, pos: 0 };
    match opcode {
        op::HEADER => {
            f.prefixed32("header profile")?;
            f.prefixed32("header library")
        }
        op::FOOTER => f.skip(20, "footer"),
        op::SCHEMA => {
            f.skip(2, "schema id")?;
            f.prefixed32("schema name")?;
            f.prefixed32("schema encoding")?;
            f.prefixed32("schema data")
        }
        op::CHANNEL => {
            f.skip(4, "channel ids")?;
            f.prefixed32("channel topic")?;
            f.prefixed32("channel message encoding")?;
            f.string_map("channel metadata")
        }
        op::MESSAGE => f.skip(22, "message header"),
        op::CHUNK => {
            f.skip(28, "chunk header")?;
            f.prefixed32("chunk compression")?;
            f.prefixed64("chunk records")
        }
        op::MESSAGE_INDEX => {
            f.skip(2, "message index channel")?;
            f.fixed_entries("message index entries", 16)
        }
        op::CHUNK_INDEX => {
            f.skip(32, "chunk index header")?;
            f.fixed_entries("chunk index message index offsets", 10)?;
            f.skip(8, "chunk index message index length")?;
            f.prefixed32("chunk index compression")?;
            f.skip(16, "chunk index sizes")
        }
        op::ATTACHMENT => {
            f.skip(16, "attachment times")?;
            f.prefixed32("attachment name")?;
            f.prefixed32("attachment media type")?;
            f.prefixed64("attachment data")?;
            f.skip(4, "attachment crc")
        }
        op::ATTACHMENT_INDEX => {
            f.skip(40, "attachment index header")?;
            f.prefixed32("attachment index name")?;
            f.prefixed32("attachment index media type")
        }
        op::STATISTICS => {
            f.skip(42, "statistics counts")?;
            f.fixed_entries("statistics channel message counts", 10)
        }
        op::METADATA => {
            f.prefixed32("metadata name")?;
            f.string_map("metadata map")
        }
        op::METADATA_INDEX => {
            f.skip(16, "metadata index offset and length")?;
            f.prefixed32("metadata index name")
        }
        op::SUMMARY_OFFSET => f.skip(17, "summary offset"),
        op::DATA_END => f.skip(4, "data end crc"),
        // Unknown opcodes are kept as raw bytes by `mcap`.
        _ => Ok(()),
    }
}

/// One top-level record: opcode, body and the offset of its opcode byte.
pub(crate) struct RawRecord<'a> {
    pub(crate) opcode: u8,
    pub(crate) body: &'a [u8],
    pub(crate) at: usize,
}

impl RawRecord<'_> {
    /// Offset just past the record.
    pub(crate) fn end(&self) -> usize {
        self.at + 9 + self.body.len()
    }
}

/// The record starting at `pos` in `bytes[..to]`, with its lengths checked
/// ([`check_record`]); `Ok(None)` when `pos` is `to`.
pub(crate) fn record_at(
    bytes: &[u8],
    pos: usize,
    to: usize,
) -> Result<Option<RawRecord<'_>>, String> {
    let to = to.min(bytes.len());
    if pos >= to {
        return Ok(None);
    }
    let Some(head) = bytes.get(pos..to).and_then(|b| b.get(..9)) else {
        return Err(format!("record header cut at {pos} (range ends at {to})"));
    };
    let opcode = head[0];
    let mut len = [0u8; 8];
    len.copy_from_slice(&head[1..9]);
    let len = u64::from_le_bytes(len);
    let Some(body) = usize::try_from(len)
        .ok()
        .and_then(|n| (pos + 9).checked_add(n))
        .filter(|&end| end <= to)
        .map(|end| &bytes[pos + 9..end])
    else {
        return Err(format!(
            "record of {len} bytes at {pos} (opcode {opcode:#04x}) runs past {to}"
        ));
    };
    check_record(opcode, body)
        .map_err(|e| format!("record at {pos} (opcode {opcode:#04x}): {e}"))?;
    Ok(Some(RawRecord {
        opcode,
        body,
        at: pos,
    }))
}

/// Walks the top-level records of `bytes[from..to]` with [`record_at`]; the first problem, if
/// any.
pub(crate) fn check_records(bytes: &[u8], from: usize, to: usize) -> Result<(), String> {
    let mut pos = from;
    while let Some(r) = record_at(bytes, pos, to)? {
        pos = r.end();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn string_longer_than_the_record_is_refused() {
        // Metadata: name of 3 bytes, then a map claiming 1 GB.
        let mut body = vec![3, 0, 0, 0, b'a', b'b', b'c'];
        body.extend_from_slice(&(1u32 << 30).to_le_bytes());
        assert!(check_record(op::METADATA, &body).is_err());
        // A correct one passes.
        let mut ok = vec![3, 0, 0, 0, b'a', b'b', b'c'];
        ok.extend_from_slice(&10u32.to_le_bytes());
        ok.extend_from_slice(&[1, 0, 0, 0, b'k', 1, 0, 0, 0, b'v']);
        assert!(check_record(op::METADATA, &ok).is_ok());
        // A map entry whose string runs past the map (but not past the record).
        let mut inner = vec![3, 0, 0, 0, b'a', b'b', b'c'];
        inner.extend_from_slice(&5u32.to_le_bytes());
        inner.extend_from_slice(&[9, 0, 0, 0, b'k', 0, 0, 0, 0, 0, 0, 0, 0, 0]);
        assert!(check_record(op::METADATA, &inner).is_err());
    }

    #[test]
    fn walk_finds_the_first_bad_record() {
        // A DataEnd record, then a record claiming more bytes than there are.
        let mut bytes = vec![op::DATA_END, 4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0];
        assert!(check_records(&bytes, 0, bytes.len()).is_ok());
        bytes.extend_from_slice(&[op::METADATA, 255, 255, 255, 255, 0, 0, 0, 0]);
        let err = check_records(&bytes, 0, bytes.len()).expect_err("cut record");
        assert!(err.contains("at 13"), "{err}");
        // A header cut short.
        assert!(record_at(&bytes, 13, 17).is_err());
        assert!(record_at(&bytes, 13, 13).expect("end").is_none());
    }
}

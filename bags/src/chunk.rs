//! Bounded decoding of one chunk: decompress into a buffer of exactly the declared size
//! (refusing absurd sizes), check the CRC, then split the records with bounds checks. Used
//! instead of streaming decompression so a damaged chunk costs at most one bounded pass.

use mcap::records::{ChunkHeader, Record};

use crate::BagError;

/// Chunks declaring more uncompressed bytes than this are rejected as damaged.
pub(crate) const MAX_CHUNK_BYTES: u64 = 512 << 20;

/// The decompressed, CRC-checked records of a chunk, owned.
pub(crate) fn chunk_records(
    offset: u64,
    header: &ChunkHeader,
    data: &[u8],
) -> Result<Vec<Record<'static>>, BagError> {
    let bad = |reason: String| BagError::BadChunk { offset, reason };
    if header.uncompressed_size > MAX_CHUNK_BYTES {
        return Err(bad(format!(
            "declared uncompressed size {} exceeds {MAX_CHUNK_BYTES}",
            header.uncompressed_size
        )));
    }
    let size = header.uncompressed_size as usize;
    let plain: Vec<u8> = match header.compression.as_str() {
        "" => data.to_vec(),
        "zstd" => zstd::bulk::decompress(data, size)
            .map_err(|e| bad(format!("zstd: {e} (declared size {size})")))?,
        other => return Err(bad(format!("unsupported compression `{other}`"))),
    };
    if plain.len() != size {
        return Err(bad(format!(
            "uncompressed {} bytes, header says {size}",
            plain.len()
        )));
    }
    if header.uncompressed_crc != 0 {
        let crc = crc32fast::hash(&plain);
        if crc != header.uncompressed_crc {
            return Err(bad(format!(
                "CRC {crc:08x} != {:08x} in the header",
                header.uncompressed_crc
            )));
        }
    }
    let mut records = Vec::new();
    let mut rest = plain.as_slice();
    let mut at = 0usize;
    while !rest.is_empty() {
        let Some((&op, tail)) = rest.split_first() else {
            break;
        };
        let Some((len, tail)) = tail.split_first_chunk::<8>() else {
            return Err(bad(format!("record header cut at {at} of {size}")));
        };
        let len = u64::from_le_bytes(*len);
        let Some(body) = usize::try_from(len).ok().and_then(|n| tail.get(..n)) else {
            return Err(bad(format!(
                "record of {len} bytes at {at} overruns the chunk ({size})"
            )));
        };
        let record = mcap::parse_record(op, body)
            .map_err(|e| bad(format!("record at {at} (opcode {op:#04x}): {e}")))?;
        records.push(record.into_owned());
        rest = &tail[body.len()..];
        at += 9 + body.len();
    }
    Ok(records)
}

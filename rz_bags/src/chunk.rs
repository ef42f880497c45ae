//! Bounded decoding of one chunk: decompress into a buffer of exactly the declared size
//! (refusing absurd sizes), check the CRC, then split the records with bounds checks (the
//! records' own length prefixes included, [`crate::guard`]). Used
//! instead of streaming decompression so a damaged chunk costs at most one bounded pass.

use mcap::records::{ChunkHeader, Record};

use crate::BagError;
use crate::guard;

/// Chunks declaring more uncompressed bytes than this are rejected as damaged.
pub(crate) const MAX_CHUNK_BYTES: u64 = 512 << 20;

/// The most bytes one byte of zstd data can decompress to: every block (at most 128 KiB of
/// output) takes at least 4 bytes (an RLE block: 3-byte header and the byte), so no frame
/// exceeds 32768:1.
pub(crate) const MAX_ZSTD_RATIO: usize = 1 << 15;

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
        // zstd::bulk reserves the declared size up front: refuse sizes no zstd stream of this
        // many bytes can produce, so a tiny damaged chunk cannot claim 512 MiB.
        "zstd" if size > data.len().saturating_mul(MAX_ZSTD_RATIO) => {
            return Err(bad(format!(
                "declared uncompressed size {size} is more than {MAX_ZSTD_RATIO} times the {} \
                 compressed bytes",
                data.len()
            )));
        }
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
    let mut pos = 0;
    loop {
        let raw = guard::record_at(&plain, pos, plain.len())
            .map_err(|e| bad(format!("{e} (chunk of {size} bytes)")))?;
        let Some(raw) = raw else { break };
        let record = mcap::parse_record(raw.opcode, raw.body).map_err(|e| {
            bad(format!(
                "record at {} (opcode {:#04x}): {e}",
                raw.at, raw.opcode
            ))
        })?;
        records.push(record.into_owned());
        pos = raw.end();
    }
    Ok(records)
}

//! Seeded corruption loop: truncations at many offsets, flipped bits and a bad chunk CRC
//! give errors or recovered prefixes, never panics or hangs; a truncated bag yields exactly
//! the messages of its complete chunks.

mod common;

use std::time::{Duration, Instant};

use rand::RngExt;
use rz_bags::{BagReader, Compression};

struct Fixture {
    bytes: Vec<u8>,
    rec: Vec<(u64, &'static str, rz_msgs::AnyMessage)>,
    /// (end offset of the chunk record, messages in the chunk), in file order.
    chunks: Vec<(u64, usize)>,
}

fn fixture(seed: u64, compression: Compression) -> Fixture {
    let mut rng = common::rng(seed);
    let rec = common::random_recording(&mut rng, 3, 25);
    let bytes = common::write_bag(&rec, compression, 2048);
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("has summary");
    let mut idx = summary.chunk_indexes.clone();
    idx.sort_by_key(|c| c.chunk_start_offset);
    let chunks = idx
        .iter()
        .map(|c| {
            let n = summary.stream_chunk(&bytes, c).expect("chunk").count();
            (c.chunk_start_offset + c.chunk_length, n)
        })
        .collect();
    Fixture { bytes, rec, chunks }
}

/// Reads everything a reader offers; returns the decoded messages or the first error.
fn read_all(bytes: Vec<u8>) -> Result<Vec<rz_msgs::AnyMessage>, rz_bags::BagError> {
    let bag = BagReader::from_bytes(bytes);
    let _ = bag.topics();
    let _ = bag.time_range();
    let _ = bag.episodes();
    bag.messages(&[])?.iter().map(|m| m.decode()).collect()
}

fn assert_prefix(decoded: &[rz_msgs::AnyMessage], f: &Fixture, what: &str) {
    assert!(
        decoded.len() <= f.rec.len(),
        "{what}: more messages than written"
    );
    for (i, (d, (_, _, m))) in decoded.iter().zip(&f.rec).enumerate() {
        assert_eq!(d, m, "{what}: message {i} differs");
    }
}

#[test]
fn truncated_bags_yield_every_complete_chunk() {
    for (seed, compression) in [(1, Compression::Zstd), (2, Compression::None)] {
        let f = fixture(seed, compression);
        assert!(f.chunks.len() > 5, "the fixture needs several chunks");
        let len = f.bytes.len();
        let mut cuts: Vec<usize> = (0..len).step_by(61).collect();
        for &(end, _) in &f.chunks {
            let end = end as usize;
            cuts.extend([end.saturating_sub(1), end, end + 1]);
        }
        cuts.extend([len - 1, len - 8, len - 9]);
        for cut in cuts.into_iter().filter(|&c| c < len) {
            let t0 = Instant::now();
            let bag = BagReader::from_bytes(f.bytes[..cut].to_vec());
            let recovery = bag
                .recovery()
                .unwrap_or_else(|| panic!("cut {cut}: no recovery"));
            let expected: usize = f
                .chunks
                .iter()
                .filter(|(end, _)| *end as usize <= cut)
                .map(|(_, n)| n)
                .sum();
            let msgs = bag.messages(&[]).expect("recovered messages");
            assert_eq!(
                msgs.len(),
                expected,
                "cut {cut} of {len}: recovered {} of {expected} ({recovery:?})",
                msgs.len()
            );
            let decoded: Vec<_> = msgs.iter().map(|m| m.decode().expect("decodes")).collect();
            assert_prefix(&decoded, &f, &format!("cut {cut}"));
            let eps = bag.episodes().expect("episodes of a cut bag");
            assert!(eps.len() <= 3);
            assert!(
                t0.elapsed() < Duration::from_secs(2),
                "cut {cut} took {:?}",
                t0.elapsed()
            );
        }
    }
}

#[test]
fn flipped_bits_never_panic_or_hang() {
    for (seed, compression) in [(3, Compression::Zstd), (4, Compression::None)] {
        let f = fixture(seed, compression);
        let mut rng = common::rng(seed + 100);
        let (mut errors, mut fine) = (0, 0);
        for _ in 0..1500 {
            let mut b = f.bytes.clone();
            for _ in 0..rng.random_range(1..4) {
                let i = rng.random_range(0..b.len());
                b[i] ^= 1 << rng.random_range(0..8);
            }
            let t0 = Instant::now();
            match read_all(b) {
                Ok(decoded) => {
                    fine += 1;
                    assert_prefix(&decoded, &f, "flipped");
                }
                Err(_) => errors += 1,
            }
            assert!(
                t0.elapsed() < Duration::from_secs(2),
                "flip took {:?}",
                t0.elapsed()
            );
        }
        assert!(errors > 0 && fine > 0, "errors {errors}, fine {fine}");
    }
}

#[test]
fn bad_chunk_crc_is_an_error() {
    let f = fixture(5, Compression::Zstd);
    let summary = mcap::Summary::read(&f.bytes)
        .expect("summary")
        .expect("has summary");
    let first = summary
        .chunk_indexes
        .iter()
        .min_by_key(|c| c.chunk_start_offset)
        .expect("a chunk");
    // Chunk record: opcode (1), length (8), start (8), end (8), uncompressed size (8), CRC (4).
    let crc_at = first.chunk_start_offset as usize + 9 + 24;
    let mut b = f.bytes.clone();
    b[crc_at] ^= 0xff;
    let err = BagReader::from_bytes(b.clone()).messages(&[]);
    assert!(err.is_err(), "indexed read of a bad CRC succeeded");

    // Without the footer the recovery scan stops at the bad chunk: nothing before it.
    let cut = b.len() - 20;
    let bag = BagReader::from_bytes(b[..cut].to_vec());
    let recovery = bag.recovery().expect("recovered").clone();
    assert_eq!(recovery.complete_chunks, 0);
    assert!(recovery.stopped_by.is_some());
    assert!(bag.messages(&[]).expect("recovered").is_empty());
}

#[test]
fn garbage_is_not_a_bag() {
    let mut rng = common::rng(9);
    for n in [0usize, 1, 7, 8, 100, 5000] {
        let b: Vec<u8> = (0..n).map(|_| rng.random()).collect();
        let bag = BagReader::from_bytes(b);
        assert!(bag.recovery().is_some());
        assert!(bag.messages(&[]).expect("empty").is_empty());
    }
}

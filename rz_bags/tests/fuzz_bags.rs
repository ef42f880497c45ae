//! Property-based fuzzing of the MCAP reader and its recovery scan (issue 31, "Fuzzing"), run
//! by plain `cargo test`: arbitrary bytes and mutated small valid bags (written with the
//! crate's own writer, zstd and uncompressed; truncated, bit-flipped, with 8-byte words such
//! as record lengths and chunk sizes overwritten by huge values, spliced, zeroed) are written
//! to a file, opened with [`BagReader::open`] and read every way the reader offers: values or
//! [`rz_bags::BagError`]s, never a panic. The committed libFuzzer corpus
//! (`fuzz/corpus/mcap_read/`) replays with the checks of `fuzz/fuzz_targets/mcap_read.rs`.
//!
//! Cases per property: `RZ_FUZZ_CASES` (default 2,000; `tests/ci.d/17-fuzz.sh` runs more).

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

use proptest::prelude::*;
use proptest::test_runner::Config;
use rz_bags::{BagReader, Compression};

fn cases() -> u32 {
    std::env::var("RZ_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2_000)
}

fn config() -> Config {
    Config {
        cases: cases(),
        failure_persistence: None,
        ..Config::default()
    }
}

/// Small valid bags: every topic (zstd, several chunks), every topic (uncompressed, several
/// chunks), every topic (zstd, one chunk), and two-topic bags of under 12 KiB (zstd and
/// uncompressed, several chunks) for the coverage-guided target's seeds.
fn fixtures() -> &'static [Vec<u8>] {
    static BAGS: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    BAGS.get_or_init(|| {
        let mut out: Vec<Vec<u8>> = [
            (11, Compression::Zstd, 512),
            (12, Compression::None, 512),
            (13, Compression::Zstd, 1 << 20),
        ]
        .into_iter()
        .map(|(seed, compression, chunk)| {
            let mut rng = common::rng(seed);
            let rec = common::random_recording(&mut rng, 2, 3);
            common::write_bag(&rec, compression, chunk)
        })
        .collect();
        for (seed, compression) in [(14, Compression::Zstd), (15, Compression::None)] {
            let mut rng = common::rng(seed);
            let rec: Vec<_> = common::random_recording(&mut rng, 2, 2)
                .into_iter()
                .filter(|(_, topic, _)| {
                    [rz_bags::topics::OBSERVATION, rz_bags::topics::STEP_FEEDBACK].contains(topic)
                })
                .collect();
            out.push(common::write_bag(&rec, compression, 256));
        }
        out
    })
}

/// A temp file that removes itself.
struct TempBag(PathBuf);

impl TempBag {
    fn new(bytes: &[u8]) -> Self {
        static N: AtomicU64 = AtomicU64::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let path =
            std::env::temp_dir().join(format!("rz_fuzz_bags_{}_{n}.mcap", std::process::id()));
        std::fs::write(&path, bytes).expect("write temp bag");
        Self(path)
    }
}

impl Drop for TempBag {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Everything the reader offers, the same calls as `fuzz/fuzz_targets/mcap_read.rs`.
fn read_everything(bag: &BagReader) -> Result<(), TestCaseError> {
    let _ = bag.recovery();
    let topics = bag.topics();
    let _ = bag.time_range();
    let (salvaged, errors) = bag.messages_between_salvaged(&[], 0, u64::MAX);
    for m in &salvaged {
        let _ = m.decode();
    }
    for e in &errors {
        prop_assert!(!e.to_string().is_empty());
    }
    match bag.messages(&[]) {
        Ok(all) => {
            prop_assert!(all.len() <= salvaged.len());
            for m in &all {
                let _ = m.decode_as::<rz_msgs::Observation>();
            }
        }
        Err(e) => prop_assert!(!e.to_string().is_empty()),
    }
    if let Some(t) = topics.first() {
        let _ = bag.messages(&[t.topic.as_str()]);
    }
    match bag.episodes() {
        Ok(episodes) => {
            for e in episodes.iter().take(8) {
                let _ = bag.episode_messages(e, &[]);
                let _ = e.duration_s();
            }
        }
        Err(e) => prop_assert!(!e.to_string().is_empty()),
    }
    Ok(())
}

/// Writes `bytes` to a file, opens it and reads everything.
fn check_file(bytes: &[u8]) -> Result<(), TestCaseError> {
    let file = TempBag::new(bytes);
    let bag = BagReader::open(&file.0).map_err(|e| TestCaseError::fail(format!("open: {e}")))?;
    prop_assert_eq!(bag.file_size(), bytes.len() as u64);
    read_everything(&bag)
}

/// How a valid bag is damaged.
#[derive(Debug, Clone)]
enum Mutation {
    Truncate {
        len: usize,
    },
    Flip {
        at: usize,
        bit: u8,
    },
    /// Overwrite the 8 bytes at `at` (any offset: record lengths, chunk sizes and offsets
    /// are unaligned u64s) with `value`.
    Word {
        at: usize,
        value: u64,
    },
    /// Overwrite the 4 bytes at `at` (string, map and array length prefixes) with `value`.
    Word32 {
        at: usize,
        value: u32,
    },
    /// Zero `n` bytes from `at`.
    Zero {
        at: usize,
        n: usize,
    },
    /// Copy `n` bytes from `from` over `to` (a record where another was).
    Splice {
        from: usize,
        to: usize,
        n: usize,
    },
    /// Delete `n` bytes from `at`.
    Delete {
        at: usize,
        n: usize,
    },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let huge = prop_oneof![
        Just(u64::MAX),
        Just(u64::MAX - 8),
        Just(1u64 << 63),
        Just(1u64 << 32),
        Just(u64::from(u32::MAX)),
        Just(512u64 << 20),
        Just((512u64 << 20) + 1),
        Just(0),
        0u64..64,
        any::<u64>(),
    ];
    let huge32 = prop_oneof![
        Just(u32::MAX),
        Just(1u32 << 31),
        Just(0x6531_0400),
        Just(1u32 << 20),
        0u32..64,
        any::<u32>(),
    ];
    prop_oneof![
        any::<usize>().prop_map(|len| Mutation::Truncate { len }),
        (any::<usize>(), 0u8..8).prop_map(|(at, bit)| Mutation::Flip { at, bit }),
        (any::<usize>(), huge).prop_map(|(at, value)| Mutation::Word { at, value }),
        (any::<usize>(), huge32).prop_map(|(at, value)| Mutation::Word32 { at, value }),
        (any::<usize>(), 1usize..64).prop_map(|(at, n)| Mutation::Zero { at, n }),
        (any::<usize>(), any::<usize>(), 1usize..128).prop_map(|(from, to, n)| Mutation::Splice {
            from,
            to,
            n
        }),
        (any::<usize>(), 1usize..32).prop_map(|(at, n)| Mutation::Delete { at, n }),
    ]
}

fn apply(b: &mut Vec<u8>, m: &Mutation) {
    let len = b.len();
    if len == 0 {
        return;
    }
    match *m {
        Mutation::Truncate { len: n } => b.truncate(n % (len + 1)),
        Mutation::Flip { at, bit } => b[at % len] ^= 1 << bit,
        Mutation::Word { at, value } if len >= 8 => {
            let at = at % (len - 7);
            b[at..at + 8].copy_from_slice(&value.to_le_bytes());
        }
        Mutation::Word32 { at, value } if len >= 4 => {
            let at = at % (len - 3);
            b[at..at + 4].copy_from_slice(&value.to_le_bytes());
        }
        Mutation::Zero { at, n } => {
            let at = at % len;
            b[at..(at + n).min(len)].fill(0);
        }
        Mutation::Splice { from, to, n } => {
            let (from, to) = (from % len, to % len);
            let n = n.min(len - from).min(len - to);
            b.copy_within(from..from + n, to);
        }
        Mutation::Delete { at, n } => {
            let at = at % len;
            b.drain(at..(at + n).min(len));
        }
        Mutation::Word { .. } | Mutation::Word32 { .. } => {}
    }
}

/// MCAP's magic, so arbitrary bytes get past the first check some of the time.
const MAGIC: &[u8] = b"\x89MCAP0\r\n";

proptest! {
    #![proptest_config(config())]

    #[test]
    fn arbitrary_bytes_open_and_read_cleanly(
        magic in any::<bool>(),
        body in prop::collection::vec(any::<u8>(), 0..600),
    ) {
        let mut bytes = Vec::new();
        if magic {
            bytes.extend_from_slice(MAGIC);
        }
        bytes.extend_from_slice(&body);
        if magic && body.len() % 2 == 0 {
            bytes.extend_from_slice(MAGIC);
        }
        check_file(&bytes)?;
    }

    #[test]
    fn mutated_bags_open_and_read_cleanly(
        which in 0usize..5,
        mutations in prop::collection::vec(mutation(), 1..4),
    ) {
        let mut bytes = fixtures()[which].clone();
        for m in &mutations {
            apply(&mut bytes, m);
        }
        check_file(&bytes)?;
    }

    /// In memory (no file), many more mutations per case.
    #[test]
    fn heavily_mutated_bags_read_cleanly(
        which in 0usize..5,
        mutations in prop::collection::vec(mutation(), 4..24),
    ) {
        let mut bytes = fixtures()[which].clone();
        for m in &mutations {
            apply(&mut bytes, m);
        }
        read_everything(&BagReader::from_bytes(bytes))?;
    }
}

/// The fixtures are what the mutations start from: valid, indexed, several chunks, episodes.
#[test]
fn fixtures_are_valid_multi_chunk_bags() {
    for (i, bytes) in fixtures().iter().enumerate() {
        let bag = BagReader::from_bytes(bytes.clone());
        assert!(bag.recovery().is_none(), "fixture {i} needed recovery");
        assert_eq!(bag.episodes().expect("episodes").len(), 2, "fixture {i}");
        let msgs = bag.messages(&[]).expect("messages");
        assert!(msgs.len() >= 8, "fixture {i}: {} messages", msgs.len());
        assert!(msgs.iter().all(|m| m.decode().is_ok()));
        let max = if i < 3 { 32 << 10 } else { 12 << 10 };
        assert!(bytes.len() < max, "fixture {i} is {} bytes", bytes.len());
    }
}

fn corpus_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus/mcap_read")
}

fn replay(dir: &Path) -> usize {
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let path = entry.expect("dir entry").path();
        let bag = BagReader::open(&path).expect("corpus file opens");
        if let Err(e) = read_everything(&bag) {
            panic!("{}: {e}", path.display());
        }
        n += 1;
    }
    n
}

/// The committed coverage-guided corpus replays with the target's checks.
#[test]
fn committed_fuzz_corpus_replays() {
    let dir = corpus_dir();
    let n = replay(&dir);
    assert!(n >= 10, "only {n} corpus files in {}", dir.display());
}

/// Found by the libFuzzer target `mcap_read` (out-of-memory, minimised to these 22 bytes): a
/// 5-byte Header record whose profile string declares 0x6531_0400 bytes made `mcap` reserve
/// 1.7 GB in the recovery scan. Length prefixes are now checked against their record before
/// `mcap` parses it (`rz_bags/src/guard.rs`).
#[test]
fn regression_header_string_length_past_the_record() {
    let bytes = b"\x89MCAP0\r\n\x01\x05\0\0\0\0\0\0\0\x00\x04\x31\x65\x39";
    assert_eq!(bytes.len(), 22);
    let bag = BagReader::from_bytes(bytes.to_vec());
    let why = bag
        .recovery()
        .and_then(|r| r.stopped_by.clone())
        .expect("recovered, and stopped");
    assert!(why.contains("header profile"), "{why}");
    assert!(bag.messages(&[]).expect("empty").is_empty());
}

/// The same lengths in a finished bag's summary and inside its chunks: every u32 word of a
/// valid bag set to 0x6531_0400 or 2^32 - 1 reads (as a value or an error) without `mcap`
/// reserving what the word declares (the fuzz target runs under a 256 MB malloc limit; here
/// the checks must pass without panics; how long they take is not asserted, it varies with the
/// machine's load, and a reservation of gigabytes would fail the allocation instead).
#[test]
fn huge_u32_words_anywhere_in_a_bag_read_cleanly() {
    let clean = &fixtures()[4];
    for value in [0x6531_0400u32, u32::MAX] {
        for at in 0..clean.len() - 3 {
            let mut b = clean.clone();
            b[at..at + 4].copy_from_slice(&value.to_le_bytes());
            if let Err(e) = read_everything(&BagReader::from_bytes(b)) {
                panic!("word at {at}: {e}");
            }
        }
    }
}

/// A zstd chunk that declares far more uncompressed bytes than its compressed size can hold
/// (zstd tops out at 32768:1) is refused before `zstd::bulk` reserves the declared size.
#[test]
fn zstd_chunk_declaring_an_impossible_size_is_refused() {
    let clean = &fixtures()[3];
    let summary = mcap::Summary::read(clean)
        .expect("summary")
        .expect("has one");
    let chunk = summary
        .chunk_indexes
        .iter()
        .min_by_key(|c| c.chunk_start_offset)
        .expect("a chunk");
    assert_eq!(chunk.compression, "zstd");
    // Chunk record: opcode (1), length (8), start (8), end (8), uncompressed size (8), CRC (4).
    let at = usize::try_from(chunk.chunk_start_offset).expect("offset") + 9 + 16;
    let mut b = clean.clone();
    let size = 500u64 << 20;
    b[at..at + 8].copy_from_slice(&size.to_le_bytes());
    // The summary (CRC checked) is intact: the chunk index is used.
    let bag = BagReader::from_bytes(b);
    assert!(bag.recovery().is_none());
    let err = bag.messages(&[]).expect_err("damaged chunk");
    assert!(err.to_string().contains("times the"), "{err}");
}

/// A missing file is an I/O error naming the path, not a panic.
#[test]
fn missing_file_is_an_io_error() {
    let path = std::env::temp_dir().join("rz_fuzz_bags_does_not_exist.mcap");
    match BagReader::open(&path) {
        Err(rz_bags::BagError::Io { path: p, .. }) => assert!(p.contains("does_not_exist")),
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("opened a missing file"),
    }
}

/// Writes the two-topic fixtures (and a truncated copy of each) into `fuzz/corpus/mcap_read/` as the
/// fuzz target's seeds. Run by hand before a long fuzzing run:
/// `cargo test -p rz_bags --test fuzz_bags -- --ignored write_seed_corpus`.
#[test]
#[ignore = "writes files into fuzz/corpus; run by hand"]
fn write_seed_corpus() {
    let dir = corpus_dir();
    std::fs::create_dir_all(&dir).expect("corpus dir");
    // The two-topic fixtures only: libFuzzer mutates small inputs faster.
    for (i, bytes) in fixtures().iter().enumerate().skip(3) {
        std::fs::write(dir.join(format!("seed-{i}.mcap")), bytes).expect("write");
        std::fs::write(
            dir.join(format!("seed-{i}-cut.mcap")),
            &bytes[..bytes.len() * 2 / 3],
        )
        .expect("write");
    }
}

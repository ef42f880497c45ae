//! Round-trip property test: seeded random recordings written and read back equal, field for
//! field, with topics, log times and episodes; episode iteration by the metadata index.

mod common;

use rz_bags::{BagReader, Compression};

#[test]
fn random_recordings_read_back_equal() {
    for seed in 0..12u64 {
        let mut rng = common::rng(seed);
        let episodes = 1 + seed % 4;
        let rec = common::random_recording(&mut rng, episodes, 5 + (seed as u32 * 7) % 60);
        let compression = if seed % 2 == 0 {
            Compression::Zstd
        } else {
            Compression::None
        };
        let bytes = common::write_bag(&rec, compression, 512 + seed * 997);
        let bag = BagReader::from_bytes(bytes);
        assert!(
            bag.recovery().is_none(),
            "seed {seed}: a finished bag reads by its summary"
        );
        let read = bag.messages(&[]).expect("messages");
        assert_eq!(read.len(), rec.len(), "seed {seed}");
        for (i, (raw, (t, topic, m))) in read.iter().zip(&rec).enumerate() {
            assert_eq!(raw.topic, *topic, "seed {seed} #{i}");
            assert_eq!(raw.log_time, *t, "seed {seed} #{i}");
            assert_eq!(raw.type_name, m.type_name(), "seed {seed} #{i}");
            assert_eq!(&raw.decode().expect("decodes"), m, "seed {seed} #{i}");
        }
        let total: u64 = bag.topics().iter().map(|t| t.message_count).sum();
        assert_eq!(total, rec.len() as u64);

        let eps = bag.episodes().expect("episodes");
        assert_eq!(eps.len() as u64, episodes, "seed {seed}");
        for (n, e) in eps.iter().enumerate() {
            assert_eq!(e.episode, n as u64);
            assert!(e.complete && e.truncated);
            let expected: Vec<_> = rec
                .iter()
                .filter(|(_, _, m)| m.episode() == Some(e.episode))
                .collect();
            assert_eq!(e.messages, expected.len() as u64);
            let msgs = bag
                .episode_messages(e, &["/rz/step_feedback"])
                .expect("episode messages");
            assert_eq!(msgs.len() as u64, e.steps);
            assert!(
                msgs.iter()
                    .all(|m| m.decode().ok().and_then(|d| d.episode()) == Some(e.episode))
            );
        }
    }
}

#[test]
fn empty_bag_is_readable() {
    let bytes = common::write_bag(&[], Compression::Zstd, 1024);
    let bag = BagReader::from_bytes(bytes);
    assert!(bag.recovery().is_none());
    assert!(bag.messages(&[]).expect("messages").is_empty());
    assert!(bag.episodes().expect("episodes").is_empty());
    assert_eq!(bag.time_range(), None);
}

//! The background [`Recorder`]: drop finishes the file, a full queue counts drops, and a file
//! copied while recording (what SIGKILL leaves behind) is readable up to the last flush.

mod common;

use std::time::Duration;

use rz_bags::{BagReader, Recorder, RecorderOptions};

fn temp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("rz_bags-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
}

#[test]
fn drop_finishes_the_bag() {
    let path = temp("drop.mcap");
    let rec = common::random_recording(&mut common::rng(1), 2, 30);
    {
        let r = Recorder::create(&path, RecorderOptions::default()).expect("recorder");
        for (t, topic, m) in &rec {
            assert!(r.record_at(topic, m.clone(), *t));
        }
    }
    let bag = BagReader::open(&path).expect("open");
    assert!(
        bag.recovery().is_none(),
        "dropping the recorder writes the summary"
    );
    assert_eq!(bag.messages(&[]).expect("messages").len(), rec.len());
    assert_eq!(bag.episodes().expect("episodes").len(), 2);
}

#[test]
fn full_queue_counts_drops_and_never_blocks() {
    let path = temp("full.mcap");
    let options = RecorderOptions {
        queue_capacity: 4,
        ..RecorderOptions::default()
    };
    let r = Recorder::create(&path, options).expect("recorder");
    let rec = common::random_recording(&mut common::rng(2), 4, 200);
    let accepted = rec
        .iter()
        .filter(|(t, topic, m)| r.record_at(topic, m.clone(), *t))
        .count() as u64;
    let stats = r.finish().expect("finish");
    assert_eq!(stats.bag.messages, accepted);
    assert_eq!(stats.bag.messages + stats.dropped, rec.len() as u64);
    let bag = BagReader::open(&path).expect("open");
    assert_eq!(bag.messages(&[]).expect("messages").len() as u64, accepted);
}

#[test]
fn a_killed_recording_is_readable_up_to_the_last_flush() {
    let path = temp("killed.mcap");
    let options = RecorderOptions {
        flush_interval: Duration::from_millis(20),
        ..RecorderOptions::default()
    };
    let r = Recorder::create(&path, options).expect("recorder");
    let rec = common::random_recording(&mut common::rng(3), 2, 50);
    for (t, topic, m) in &rec {
        assert!(r.record_at(topic, m.clone(), *t));
    }
    // Keep the recorder alive past a flush, with a message arriving after it (the flush
    // happens when the writer wakes), then copy the file as SIGKILL would leave it.
    std::thread::sleep(Duration::from_millis(150));
    let (t, topic, m) = &rec[0];
    assert!(r.record_at(topic, m.clone(), *t + 1));
    std::thread::sleep(Duration::from_millis(150));
    let snapshot = std::fs::read(&path).expect("read snapshot");
    drop(r);
    let bag = BagReader::from_bytes(snapshot);
    assert!(bag.recovery().is_some(), "the snapshot has no summary yet");
    let msgs = bag.messages(&[]).expect("recovered");
    assert!(
        msgs.len() >= rec.len(),
        "recovered {} of {}",
        msgs.len(),
        rec.len()
    );
    for (raw, (_, topic, m)) in msgs.iter().zip(&rec) {
        assert_eq!(raw.topic, *topic);
        assert_eq!(&raw.decode().expect("decodes"), m);
    }
    assert_eq!(bag.episodes().expect("episodes").len(), 2);
}

#[test]
fn bad_path_fails_at_create() {
    assert!(Recorder::create("/nonexistent-dir/x.mcap", RecorderOptions::default()).is_err());
}

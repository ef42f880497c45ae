//! Bag plans: selection by topic and episode, log-time order, foreign topics, and damaged
//! bags (truncated: every complete chunk; a bad chunk in an indexed bag: every other chunk)
//! with the damage reported.

mod common;

use std::collections::BTreeMap;
use std::io::Cursor;

use rz_bags::plan::{BagPlan, Selection};
use rz_bags::{BagError, BagReader, Compression, topics};
use rz_msgs::{AnyMessage, Observation, RosMessage};

type Rec = Vec<(u64, &'static str, AnyMessage)>;

fn fixture(seed: u64) -> (Rec, Vec<u8>) {
    let mut rng = common::rng(seed);
    let rec = common::random_recording(&mut rng, 3, 25);
    let bytes = common::write_bag(&rec, Compression::Zstd, 2048);
    (rec, bytes)
}

fn plan(bytes: &[u8], topics: &[&str], episodes: &[u64]) -> Result<BagPlan, BagError> {
    let sel = Selection {
        topics: topics.iter().map(|s| s.to_string()).collect(),
        episodes: episodes.to_vec(),
    };
    BagPlan::load(&BagReader::from_bytes(bytes.to_vec()), &sel)
}

fn flat(p: &BagPlan) -> Rec {
    p.messages
        .iter()
        .map(|m| {
            let topic = [
                topics::OBSERVATION_CLEAN,
                topics::OBSERVATION,
                topics::PERTURBATION,
                topics::ACTION,
                topics::SEARCH_INFO,
                topics::STEP_FEEDBACK,
                topics::DIAGNOSTICS,
            ]
            .into_iter()
            .find(|t| *t == m.topic)
            .expect("a known topic");
            (m.log_time, topic, m.message.clone())
        })
        .collect()
}

#[test]
fn whole_bag_in_log_time_order() {
    let (rec, bytes) = fixture(1);
    let p = plan(&bytes, &[], &[]).expect("plan");
    assert_eq!(flat(&p), rec);
    assert!(p.damage.is_empty() && p.recovery.is_none() && p.skipped_topics.is_empty());
    let counted: u64 = p.topics.iter().map(|t| t.message_count).sum();
    assert_eq!(counted as usize, rec.len());
    assert_eq!(p.log_times().len(), rec.len());
    assert!(p.span_s() > 0.0);
}

#[test]
fn selects_topics_and_episodes() {
    let (rec, bytes) = fixture(2);
    let p = plan(&bytes, &["/rz/action", "rz/step_feedback"], &[]).expect("plan");
    let want: Rec = rec
        .iter()
        .filter(|(_, t, _)| *t == topics::ACTION || *t == topics::STEP_FEEDBACK)
        .cloned()
        .collect();
    assert_eq!(flat(&p), want);
    assert_eq!(p.topics.len(), 2);

    let p = plan(&bytes, &[], &[1]).expect("plan");
    let (start, end) = {
        let e1: Vec<u64> = rec
            .iter()
            .filter(|(_, _, m)| m.episode() == Some(1))
            .map(|(t, _, _)| *t)
            .collect();
        (e1[0], e1[e1.len() - 1])
    };
    let want: Rec = rec
        .iter()
        .filter(|(t, _, m)| match m.episode() {
            Some(e) => e == 1,
            None => (start..=end).contains(t),
        })
        .cloned()
        .collect();
    assert_eq!(flat(&p), want);

    let both = plan(&bytes, &["/rz/observation"], &[0, 2]).expect("plan");
    assert!(
        both.messages
            .iter()
            .all(|m| m.topic == "/rz/observation" && matches!(m.message.episode(), Some(0 | 2)))
    );
    assert_eq!(both.messages.len(), 50);
}

#[test]
fn unknown_topics_and_episodes_are_errors() {
    let (_, bytes) = fixture(3);
    let e = plan(&bytes, &["/rz/nope"], &[]).expect_err("unknown topic");
    let text = e.to_string();
    assert!(
        text.contains("/rz/nope") && text.contains("/rz/action"),
        "{text}"
    );
    let e = plan(&bytes, &[], &[7]).expect_err("unknown episode");
    assert!(e.to_string().contains("episode 7"), "{e}");
}

#[test]
fn truncated_bag_plans_every_complete_chunk() {
    let (rec, bytes) = fixture(4);
    let cut = &bytes[..bytes.len() / 2];
    let p = plan(cut, &[], &[]).expect("plan of a cut bag");
    assert!(p.recovery.is_some());
    assert!(!p.messages.is_empty() && p.messages.len() < rec.len());
    assert_eq!(flat(&p), rec[..p.messages.len()].to_vec());
    assert_eq!(p.damage.len(), 1, "{:?}", p.damage);
    assert!(p.damage[0].contains("recovered"), "{:?}", p.damage);
    // Not a bag at all: nothing to republish, and the damage says why.
    let p = plan(b"definitely not an mcap file", &[], &[]).expect("plan");
    assert!(p.messages.is_empty() && !p.damage.is_empty());
}

#[test]
fn bad_chunk_in_an_indexed_bag_is_skipped_and_reported() {
    let (rec, mut bytes) = fixture(5);
    let summary = mcap::Summary::read(&bytes).expect("summary").expect("some");
    let mut idx = summary.chunk_indexes.clone();
    idx.sort_by_key(|c| c.chunk_start_offset);
    assert!(idx.len() > 3);
    let bad = &idx[1];
    let in_bad = summary.stream_chunk(&bytes, bad).expect("chunk").count();
    // Chunk record: opcode (1), length (8), start (8), end (8), uncompressed size (8), CRC (4).
    bytes[bad.chunk_start_offset as usize + 9 + 24] ^= 0xff;
    let p = plan(&bytes, &[], &[]).expect("plan");
    assert!(p.recovery.is_none());
    assert_eq!(p.messages.len(), rec.len() - in_bad);
    assert_eq!(p.damage.len(), 1, "{:?}", p.damage);
    assert!(p.damage[0].contains("CRC"), "{:?}", p.damage);
}

/// A bag with a `std_msgs/msg/String` topic `/chatter`, and with `ours` an Observation on `/obs`.
fn foreign_bag(ours: Option<&Observation>) -> Vec<u8> {
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(Cursor::new(Vec::new()))
        .expect("writer");
    let mut records = Vec::new();
    if let Some(obs) = ours {
        let schema = w
            .add_schema(
                &Observation::type_name(),
                "ros2msg",
                Observation::schema_text().as_bytes(),
            )
            .expect("schema");
        let ch = w
            .add_channel(schema, "/obs", "cdr", &BTreeMap::new())
            .expect("channel");
        records.push((ch, obs.to_cdr()));
    }
    let foreign = w
        .add_schema("std_msgs/msg/String", "ros2msg", b"string data")
        .expect("schema");
    let ch = w
        .add_channel(foreign, "/chatter", "cdr", &BTreeMap::new())
        .expect("channel");
    records.push((ch, vec![0, 1, 0, 0, 1, 0, 0, 0, 0]));
    for (i, (ch, data)) in records.into_iter().enumerate() {
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: i as u32,
            log_time: 10 + i as u64,
            publish_time: 10 + i as u64,
        };
        w.write_to_known_channel(&header, &data).expect("write");
    }
    w.finish().expect("finish");
    w.into_inner().into_inner()
}

#[test]
fn foreign_topics_are_skipped_unless_asked_for() {
    let obs = Observation {
        episode: 4,
        data: vec![1.0, 2.0],
        ..Observation::default()
    };
    let bytes = foreign_bag(Some(&obs));
    let p = plan(&bytes, &[], &[]).expect("plan");
    assert_eq!(p.messages.len(), 1);
    assert_eq!(p.messages[0].message, AnyMessage::from(obs));
    assert_eq!(p.skipped_topics.len(), 1);
    assert_eq!(p.skipped_topics[0].topic, "/chatter");
    assert!(p.damage.is_empty(), "{:?}", p.damage);
    let e = plan(&bytes, &["/chatter"], &[]).expect_err("foreign topic by name");
    assert!(e.to_string().contains("std_msgs/msg/String"), "{e}");
    // Only foreign topics: nothing to republish, and nothing is damaged.
    let p = plan(&foreign_bag(None), &[], &[]).expect("plan");
    assert!(
        p.messages.is_empty() && p.topics.is_empty(),
        "{:?}",
        p.messages
    );
    assert!(p.damage.is_empty(), "{:?}", p.damage);
}

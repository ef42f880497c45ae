//! Issue 31: a bag cut after its last complete chunk but before the final episode's
//! `rz_episode` metadata record keeps every message of that episode; the reader must list it,
//! rebuilt from its messages.

mod common;

use std::collections::BTreeSet;
use std::process::Command;

use rz_bags::{BagReader, Compression, EPISODE_METADATA_NAME, EpisodeInfo};
use rz_msgs::AnyMessage;

/// `e` as its record would have said (without the `recovered` mark).
fn unmarked(e: &EpisodeInfo) -> EpisodeInfo {
    EpisodeInfo {
        recovered: false,
        ..e.clone()
    }
}

/// A finished bag of `episodes` complete episodes and the (offset, length) of its episode
/// records in file order.
fn bag_with_records(seed: u64, episodes: u64) -> (Vec<u8>, Vec<(u64, u64)>) {
    let mut rng = common::rng(seed);
    let rec = common::random_recording(&mut rng, episodes, 20);
    let bytes = common::write_bag(&rec, Compression::Zstd, 4096);
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("has summary");
    let mut offsets: Vec<(u64, u64)> = summary
        .metadata_indexes
        .iter()
        .filter(|i| i.name == EPISODE_METADATA_NAME)
        .map(|i| (i.offset, i.length))
        .collect();
    offsets.sort_unstable();
    assert_eq!(offsets.len() as u64, episodes, "one record per episode");
    (bytes, offsets)
}

#[test]
fn a_cut_before_the_last_episode_record_keeps_that_episode() {
    let n = 3;
    let (bytes, records) = bag_with_records(31, n);
    let intact = BagReader::from_bytes(bytes.clone());
    let all = intact.messages(&[]).expect("intact messages");
    // Cut exactly where the final episode's record starts: the writer closed the chunk holding
    // the episode's last message before writing the record, so every message survives.
    let cut = usize::try_from(records.last().expect("a record").0).expect("offset");
    let bag = BagReader::from_bytes(bytes[..cut].to_vec());
    assert!(bag.recovery().is_some(), "a cut bag is read by recovery");
    let msgs = bag.messages(&[]).expect("recovered messages");
    assert_eq!(msgs.len(), all.len(), "every message survives the cut");
    let eps = bag.episodes().expect("episodes");
    let ids: Vec<u64> = eps.iter().map(|e| e.episode).collect();
    assert_eq!(ids, (0..n).collect::<Vec<_>>(), "all {n} episodes listed");
}

#[test]
fn a_rebuilt_episode_is_marked_and_equals_its_lost_record() {
    let (bytes, records) = bag_with_records(32, 3);
    let intact = BagReader::from_bytes(bytes.clone());
    let written = intact.episodes().expect("intact episodes");
    let cut = usize::try_from(records[2].0).expect("offset");
    let bag = BagReader::from_bytes(bytes[..cut].to_vec());
    let recovery = bag.recovery().expect("recovered").clone();
    assert_eq!(
        (recovery.recovered_episodes, recovery.unfinished_episodes),
        (1, 0),
        "{recovery:?}"
    );
    let eps = bag.episodes().expect("episodes");
    let marks: Vec<bool> = eps.iter().map(|e| e.recovered).collect();
    assert_eq!(marks, [false, false, true]);
    let rebuilt: Vec<EpisodeInfo> = eps.iter().map(unmarked).collect();
    assert_eq!(
        rebuilt, written,
        "rebuilt fields equal the records the writer wrote"
    );
    assert!(eps[2].complete && eps[2].truncated && eps[2].steps == 20);
    assert_eq!(
        bag.episode_messages(&eps[2], &[])
            .expect("recovered episode"),
        intact
            .episode_messages(&written[2], &[])
            .expect("intact episode"),
    );
}

/// Decoded messages, with their log times.
fn decoded(bag: &BagReader) -> Vec<(u64, AnyMessage)> {
    let msgs = bag.messages(&[]).expect("messages");
    msgs.iter()
        .map(|m| (m.log_time, m.decode().expect("decodes")))
        .collect()
}

/// Whether `msgs` hold the terminal StepFeedback of `e`.
fn has_end(msgs: &[(u64, AnyMessage)], e: &EpisodeInfo) -> bool {
    msgs.iter().any(|(t, m)| {
        matches!(m, AnyMessage::StepFeedback(f)
            if f.episode == e.episode && *t == e.end_ns && (f.terminated || f.truncated))
    })
}

#[test]
fn every_cut_lists_exactly_the_episodes_whose_end_survived() {
    let (bytes, records) = bag_with_records(33, 3);
    let written = BagReader::from_bytes(bytes.clone())
        .episodes()
        .expect("intact episodes");
    let mut cuts: Vec<usize> = (0..bytes.len()).step_by(97).collect();
    for &(offset, length) in &records {
        let (o, l) = (offset as usize, length as usize);
        cuts.extend([o - 1, o, o + 1, o + l - 1, o + l, o + l + 1]);
    }
    for cut in cuts.into_iter().filter(|&c| c < bytes.len()) {
        let bag = BagReader::from_bytes(bytes[..cut].to_vec());
        let recovery = bag.recovery().expect("a cut bag is recovered").clone();
        let msgs = decoded(&bag);
        let expected: Vec<&EpisodeInfo> = written.iter().filter(|e| has_end(&msgs, e)).collect();
        let eps = bag.episodes().expect("episodes");
        let what = format!("cut {cut} of {}: {recovery:?}", bytes.len());
        assert_eq!(eps.len(), expected.len(), "{what}");
        for (got, want) in eps.iter().zip(&expected) {
            assert_eq!(unmarked(got), **want, "{what}");
            let i = usize::try_from(want.episode).expect("small");
            let (offset, length) = records[i];
            let record_kept = (offset + length) as usize <= cut;
            assert_eq!(
                got.recovered, !record_kept,
                "{what}: episode {}",
                want.episode
            );
        }
        let rebuilt = eps.iter().filter(|e| e.recovered).count() as u64;
        assert_eq!(recovery.recovered_episodes, rebuilt, "{what}");
        let listed: BTreeSet<u64> = eps.iter().map(|e| e.episode).collect();
        let cut_ids: BTreeSet<u64> = msgs
            .iter()
            .filter_map(|(_, m)| m.episode())
            .filter(|e| !listed.contains(e))
            .collect();
        assert_eq!(recovery.unfinished_episodes, cut_ids.len() as u64, "{what}");
        assert!(
            eps.iter().all(|e| e.complete),
            "{what}: a cut episode is never listed"
        );
    }
}

#[test]
fn intact_bags_list_no_recovered_episode() {
    let (bytes, _) = bag_with_records(34, 3);
    let bag = BagReader::from_bytes(bytes);
    assert!(bag.recovery().is_none());
    let eps = bag.episodes().expect("episodes");
    assert_eq!(eps.len(), 3);
    assert!(eps.iter().all(|e| !e.recovered));
    let json = serde_json::to_value(&eps[0]).expect("json");
    assert!(
        json.get("recovered").is_none(),
        "the JSON form of an intact bag's episode is unchanged: {json}"
    );
}

#[test]
fn info_shows_the_recovered_episode() {
    let (bytes, records) = bag_with_records(35, 3);
    let dir = std::env::temp_dir().join(format!("rz_bags-episode-recovery-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("cut.mcap");
    std::fs::write(&path, &bytes[..records[2].0 as usize]).expect("write the cut bag");
    let run = |json: bool| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_rz_bags"));
        cmd.arg("info").arg(&path);
        if json {
            cmd.arg("--json");
        }
        let out = cmd.output().expect("run rz_bags info");
        assert!(out.status.success(), "{out:?}");
        String::from_utf8(out.stdout).expect("utf-8")
    };
    let text = run(false);
    assert!(text.contains("episodes:  3"), "{text}");
    assert!(
        text.contains("episodes: 1 rebuilt from their messages"),
        "{text}"
    );
    assert_eq!(text.matches("[recovered]").count(), 1, "{text}");
    let v: serde_json::Value = serde_json::from_str(&run(true)).expect("json");
    assert_eq!(v["recovery"]["recovered_episodes"], 1, "{v}");
    assert_eq!(v["recovery"]["unfinished_episodes"], 0, "{v}");
    let marks: Vec<bool> = v["episodes"]
        .as_array()
        .expect("episodes")
        .iter()
        .map(|e| e["recovered"].as_bool().unwrap_or(false))
        .collect();
    assert_eq!(marks, [false, false, true], "{v}");
    let _ = std::fs::remove_dir_all(&dir);
}

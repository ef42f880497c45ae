//! MCAP reader: arbitrary bytes as a bag file. Opening never fails (a non-MCAP file is an
//! empty recovered bag); listing topics, time range and episodes, reading all messages (strict
//! and salvaged), each episode's messages and decoding every payload give values or
//! `BagError`s, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rz_bags::BagReader;

fuzz_target!(|data: &[u8]| {
    let bag = BagReader::from_bytes(data.to_vec());
    let _ = bag.recovery();
    let _ = bag.topics();
    let _ = bag.time_range();
    let (salvaged, errors) = bag.messages_between_salvaged(&[], 0, u64::MAX);
    for m in &salvaged {
        let _ = m.decode();
    }
    for e in &errors {
        let _ = e.to_string();
    }
    if let Ok(all) = bag.messages(&[]) {
        assert!(all.len() <= salvaged.len());
        for m in &all {
            let _ = m.decode_as::<rz_msgs::Observation>();
        }
    }
    if let Ok(episodes) = bag.episodes() {
        for e in episodes.iter().take(8) {
            let _ = bag.episode_messages(e, &[]);
            let _ = e.duration_s();
        }
    }
});

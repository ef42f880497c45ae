//! A real SIGKILL: `rz_bags record-synthetic` is killed mid-recording; the bag reads back by
//! recovery, every complete chunk's messages intact and the finished episodes listed.

use std::process::Command;
use std::time::{Duration, Instant};

use rz_bags::BagReader;

#[test]
fn a_bag_cut_by_sigkill_is_readable() {
    let dir = std::env::temp_dir().join(format!("rz_bags-sigkill-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("killed.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_rz_bags"))
        .args([
            "record-synthetic",
            "--episodes",
            "100",
            "--steps",
            "100",
            "--rate",
            "2000",
        ])
        .args(["--flush-ms", "50"])
        .arg(&path)
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawn rz_bags");
    // Let it record a few episodes (100 steps at 2000/s: 50 ms each), then SIGKILL it.
    let t0 = Instant::now();
    std::thread::sleep(Duration::from_millis(600));
    child.kill().expect("SIGKILL");
    let _ = child.wait();
    assert!(t0.elapsed() < Duration::from_secs(30));
    let bag = BagReader::open(&path).expect("open");
    let recovery = bag.recovery().expect("a killed bag has no summary").clone();
    let msgs = bag.messages(&[]).expect("recovered messages");
    assert!(recovery.complete_chunks > 0, "{recovery:?}");
    assert!(!msgs.is_empty());
    for m in &msgs {
        m.decode().expect("every recovered message decodes");
    }
    let eps = bag.episodes().expect("episodes");
    assert!(
        !eps.is_empty(),
        "finished episodes are listed ({} messages)",
        msgs.len()
    );
    assert!(eps.iter().all(|e| e.complete && e.steps == 100));
    let _ = std::fs::remove_dir_all(&dir);
}

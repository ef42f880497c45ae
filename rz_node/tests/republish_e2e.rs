//! `rz_republish` end to end: a synthetic bag is republished by the binary (a child process)
//! and received in this process by ros2-client subscribers; every message must arrive equal
//! field for field, in order, on the (remapped) topics, no faster than the rate allows.
//! Also: episode/topic selection at `rate max`, a truncated bag (exit 3 after republishing
//! every complete chunk), and argument errors.
//!
//! The DDS tests are `#[ignore]`d (they need loopback multicast and a few seconds each) and
//! run by `tests/ci.d/45-republish.sh`:
//! `cargo test -p rz_node --test republish_e2e -- --ignored`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use futures::StreamExt;
use futures::future::LocalBoxFuture;
use rz_bags::plan::{BagPlan, Selection};
use rz_bags::{BagReader, BagWriter, WriterOptions, bench, topics};
use rz_msgs::{
    Action, AgentDiagnostics, AnyMessage, Header, Observation, PerturbationInfo, SearchInfo,
    StepFeedback, Time,
};
use rz_node::names::TopicName;
use rz_node::ros::{RosNode, qos};
use serde::de::DeserializeOwned;

const BIN: &str = env!("CARGO_BIN_EXE_rz_republish");
const T0: u64 = 1_800_000_000_000_000_000;

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rz-republish-e2e-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
}

/// A domain per test, unique to this process (ROS_DOMAIN_ID if the CI sets a base).
fn domain(offset: u16) -> u16 {
    let base = std::env::var("RZ_TEST_DOMAIN_ID")
        .ok()
        .and_then(|s| s.parse::<u16>().ok())
        .unwrap_or(100 + (std::process::id() % 60) as u16 * 2);
    (base + offset) % 230
}

/// `episodes` synthetic Hopper episodes of `steps` steps at `hz` steps/s, plus one
/// AgentDiagnostics per episode, as (log time, topic, message) in write order.
fn synthetic(episodes: u64, steps: u32, hz: u64) -> Vec<(u64, String, AnyMessage)> {
    let shape = bench::EpisodeShape {
        steps,
        ..bench::HOPPER
    };
    let mut out = Vec::new();
    for e in 0..episodes {
        for s in 0..steps {
            let t = T0 + (e * u64::from(steps) + u64::from(s)) * 1_000_000_000 / hz;
            for (topic, m) in bench::step_messages(&shape, e, s, t) {
                out.push((t, topic.to_owned(), m));
            }
            if s == steps / 2 {
                let d = AgentDiagnostics {
                    header: Header {
                        stamp: Time::from_nanos(t),
                        frame_id: "rz_agent".into(),
                    },
                    observations_received: u64::from(s) + 1,
                    latency_p99_ms: 2.5,
                    ..AgentDiagnostics::default()
                };
                out.push((t, topics::DIAGNOSTICS.to_owned(), d.into()));
            }
        }
    }
    out
}

fn write_bag(path: &Path, rec: &[(u64, String, AnyMessage)], chunk_size: u64) {
    let options = WriterOptions {
        chunk_size,
        ..WriterOptions::default()
    };
    let mut w = BagWriter::create(path, &options).expect("bag");
    for (t, topic, m) in rec {
        w.write(topic, m, *t).expect("write");
    }
    w.finish().expect("finish");
}

/// Runs the republisher to completion on `domain` with output to files.
fn republish(domain: u16, args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .stdin(Stdio::null())
        .output()
        .expect("run rz_republish")
}

/// What one topic's subscriber received, and when the first and last message arrived.
struct Received {
    msgs: Vec<AnyMessage>,
    first: Option<Instant>,
    last: Option<Instant>,
}

fn collector<M>(
    ros: &mut RosNode,
    topic: &str,
    want: usize,
    limit: Duration,
) -> LocalBoxFuture<'static, Received>
where
    M: rz_msgs::RosMessage + DeserializeOwned + Into<AnyMessage> + 'static,
{
    let name = TopicName::resolve(topic, "/").expect("topic name");
    let sub = ros
        .subscription::<M>(&name, qos(true, 10_000))
        .expect("subscription");
    let topic = topic.to_owned();
    Box::pin(async move {
        let mut r = Received {
            msgs: Vec::new(),
            first: None,
            last: None,
        };
        let end = tokio::time::Instant::now() + limit;
        let mut stream = Box::pin(sub.async_stream());
        while r.msgs.len() < want {
            match tokio::time::timeout_at(end, stream.next()).await {
                Ok(Some(Ok((m, _)))) => {
                    let now = Instant::now();
                    r.first.get_or_insert(now);
                    r.last = Some(now);
                    r.msgs.push(m.into());
                }
                Ok(Some(Err(e))) => panic!("{topic}: receive error {e:?}"),
                Ok(None) | Err(_) => break,
            }
        }
        r
    })
}

/// Subscribes to every topic of `expected` (typed by its first message), runs the republisher
/// with `args` and collects until every topic has its count or `limit` passes. Returns the
/// messages by topic, the time from the first to the last arrival, and the republisher's
/// output.
fn run_case(
    domain: u16,
    expected: &BTreeMap<String, Vec<AnyMessage>>,
    args: &[&str],
    limit: Duration,
) -> (BTreeMap<String, Vec<AnyMessage>>, Duration, Output) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
    rt.block_on(async move {
        let mut ros = RosNode::start("republish_e2e", "/", domain).expect("node");
        let mut futs = Vec::new();
        for (topic, msgs) in expected {
            let n = msgs.len();
            let f = match msgs.first().expect("non-empty") {
                AnyMessage::Observation(_) => collector::<Observation>(&mut ros, topic, n, limit),
                AnyMessage::Action(_) => collector::<Action>(&mut ros, topic, n, limit),
                AnyMessage::StepFeedback(_) => collector::<StepFeedback>(&mut ros, topic, n, limit),
                AnyMessage::PerturbationInfo(_) => {
                    collector::<PerturbationInfo>(&mut ros, topic, n, limit)
                }
                AnyMessage::SearchInfo(_) => collector::<SearchInfo>(&mut ros, topic, n, limit),
                AnyMessage::AgentDiagnostics(_) => {
                    collector::<AgentDiagnostics>(&mut ros, topic, n, limit)
                }
            };
            let topic = topic.clone();
            futs.push(async move { (topic, f.await) });
        }
        let child = tokio::task::spawn_blocking(move || {
            let a: Vec<&str> = args.iter().map(String::as_str).collect();
            republish(domain, &a)
        });
        let results = futures::future::join_all(futs).await;
        let output = child.await.expect("republisher task");
        ros.shutdown().await;
        let first = results.iter().filter_map(|(_, r)| r.first).min();
        let last = results.iter().filter_map(|(_, r)| r.last).max();
        let span = match (first, last) {
            (Some(a), Some(b)) => b.duration_since(a),
            _ => Duration::ZERO,
        };
        let got = results.into_iter().map(|(t, r)| (t, r.msgs)).collect();
        (got, span, output)
    })
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn summary(out: &Output) -> serde_json::Value {
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .rfind(|l| l.contains("\"rz_republish\""))
        .unwrap_or_else(|| panic!("no summary; stderr:\n{}", stderr(out)));
    serde_json::from_str(line).expect("summary JSON")
}

fn by_topic<'a>(
    rec: impl IntoIterator<Item = &'a (u64, String, AnyMessage)>,
    rename: &[(&str, &str)],
) -> BTreeMap<String, Vec<AnyMessage>> {
    let mut m: BTreeMap<String, Vec<AnyMessage>> = BTreeMap::new();
    for (_, t, msg) in rec {
        let out = rename
            .iter()
            .find(|(from, _)| from == t)
            .map_or(t.as_str(), |(_, to)| to);
        m.entry(out.to_owned()).or_default().push(msg.clone());
    }
    m
}

fn assert_same(
    got: &BTreeMap<String, Vec<AnyMessage>>,
    want: &BTreeMap<String, Vec<AnyMessage>>,
    out: &Output,
) {
    for (topic, w) in want {
        let g = &got[topic];
        assert_eq!(
            g.len(),
            w.len(),
            "{topic}: received {} of {}; republisher stderr:\n{}",
            g.len(),
            w.len(),
            stderr(out)
        );
        for (i, (a, b)) in g.iter().zip(w).enumerate() {
            assert_eq!(a, b, "{topic}: message {i} differs");
        }
    }
}

#[test]
#[ignore = "DDS over loopback; run by tests/ci.d/45-republish.sh"]
fn republishes_every_message_equal_with_recorded_timing() {
    // 2 episodes x 40 steps at 100 steps/s: 0.79 s recorded, ~0.4 s at rate 2.
    let rec = synthetic(2, 40, 100);
    let bag = temp("timing.mcap");
    write_bag(&bag, &rec, 16 * 1024);
    let want = by_topic(&rec, &[("/rz/action", "/republished/action")]);
    assert_eq!(want.len(), 7, "every rz_msgs type and topic is covered");
    let d = domain(0);
    let path = bag.to_str().expect("utf-8 path");
    let (got, span, out) = run_case(
        d,
        &want,
        &[
            path,
            "--rate",
            "2.0",
            "-p",
            "wait_for_subscribers_s=20",
            "--ros-args",
            "-r",
            "/rz/action:=/republished/action",
        ],
        Duration::from_secs(40),
    );
    assert!(
        out.status.success(),
        "republisher failed:\n{}",
        stderr(&out)
    );
    assert_same(&got, &want, &out);
    let s = summary(&out);
    assert_eq!(s["published"], rec.len() as u64);
    assert_eq!(s["topics"]["/republished/action"]["recorded"], "/rz/action");
    assert_eq!(s["without_subscriber"].as_array().map(Vec::len), Some(0));
    // Recorded span 0.79 s at rate 2: ~0.395 s. Never faster than scheduled (less DDS
    // jitter on the first arrival); the upper bound is loose for loaded CI machines.
    let recorded = (rec[rec.len() - 1].0 - rec[0].0) as f64 * 1e-9;
    let scheduled = recorded / 2.0;
    let wall = s["wall_s"].as_f64().expect("wall_s");
    assert!(
        wall >= scheduled * 0.99 && wall < scheduled + 5.0,
        "republisher wall {wall:.3} s for a scheduled {scheduled:.3} s"
    );
    assert!(
        span.as_secs_f64() >= scheduled - 0.05,
        "arrivals spanned {span:?}, scheduled {scheduled:.3} s"
    );
}

#[test]
#[ignore = "DDS over loopback; run by tests/ci.d/45-republish.sh"]
fn max_rate_with_episode_and_topic_selection() {
    let rec = synthetic(3, 60, 50);
    let bag = temp("select.mcap");
    write_bag(&bag, &rec, 16 * 1024);
    let selected = ["/rz/observation", "/rz/search_info", "/rz/diagnostics"];
    // Episode 1 is steps 60..=119, 20 ms apart; messages without an episode field are
    // selected by that time window.
    let window = T0 + 60 * 20_000_000..=T0 + 119 * 20_000_000;
    let want = by_topic(
        rec.iter().filter(|(t_ns, t, m)| {
            selected.contains(&t.as_str()) && m.episode().map_or(window.contains(t_ns), |e| e == 1)
        }),
        &[],
    );
    // Episode 1's diagnostics lie inside its time window; the others' do not.
    assert_eq!(want["/rz/diagnostics"].len(), 1);
    let path = bag.to_str().expect("utf-8 path");
    let t0 = Instant::now();
    let (got, _, out) = run_case(
        domain(1),
        &want,
        &[
            path,
            "--rate",
            "max",
            "--episodes",
            "1",
            "--topics",
            &selected.join(","),
            "--ros-args",
            "-p",
            "wait_for_subscribers_s:=20",
        ],
        Duration::from_secs(40),
    );
    assert!(
        out.status.success(),
        "republisher failed:\n{}",
        stderr(&out)
    );
    assert_same(&got, &want, &out);
    let s = summary(&out);
    assert_eq!(s["published"], 121);
    assert_eq!(s["rate"], "max");
    // 2.4 s recorded for episode 1; at max rate the publishing takes a fraction of it.
    assert!(s["wall_s"].as_f64().expect("wall_s") < 1.0, "{s}");
    assert!(t0.elapsed() < Duration::from_secs(40));
}

#[test]
#[ignore = "DDS over loopback; run by tests/ci.d/45-republish.sh"]
fn truncated_bag_republishes_complete_chunks_then_exits_3() {
    let rec = synthetic(2, 50, 100);
    let whole = temp("whole.mcap");
    write_bag(&whole, &rec, 8 * 1024);
    let bytes = std::fs::read(&whole).expect("read");
    let cut = temp("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).expect("write cut");
    let plan =
        BagPlan::load(&BagReader::open(&cut).expect("open"), &Selection::default()).expect("plan");
    let n = plan.messages.len();
    assert!(n > 0 && n < rec.len(), "the cut must keep some chunks");
    // What survives is exactly the first n messages written.
    let want = by_topic(&rec[..n], &[]);
    let path = cut.to_str().expect("utf-8 path");
    let (got, _, out) = run_case(
        domain(2),
        &want,
        &[path, "--rate", "max", "-p", "wait_for_subscribers_s=20"],
        Duration::from_secs(40),
    );
    assert_eq!(out.status.code(), Some(3), "stderr:\n{}", stderr(&out));
    assert_same(&got, &want, &out);
    let s = summary(&out);
    assert_eq!(s["published"], n as u64);
    let damage = s["damage"].as_array().expect("damage list");
    assert!(!damage.is_empty(), "{s}");
    assert!(stderr(&out).contains("damaged"), "{}", stderr(&out));
}

#[test]
fn argument_errors_fail_before_publishing() {
    let rec = synthetic(1, 5, 100);
    let bag = temp("args.mcap");
    write_bag(&bag, &rec, 16 * 1024);
    let path = bag.to_str().expect("utf-8 path");
    let garbage = temp("garbage.mcap");
    std::fs::write(&garbage, b"not a bag at all").expect("write");
    let missing = temp("missing.mcap");
    let cases: [(Vec<&str>, &str); 7] = [
        (vec![path, "--topics", "/rz/nope"], "/rz/nope"),
        (vec![path, "--episodes", "4"], "episode 4"),
        (vec![path, "--episodes", "x"], "episode list"),
        (vec![path, "--rate", "0"], "rate"),
        (vec![path, "--rate", "fast"], "rate"),
        (
            vec![garbage.to_str().expect("utf-8"), "--rate", "max"],
            "nothing to republish",
        ),
        (vec![missing.to_str().expect("utf-8")], "missing.mcap"),
    ];
    for (args, needle) in cases {
        let t0 = Instant::now();
        let out = republish(domain(3), &args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.contains(needle),
            "{args:?}: stderr lacks {needle:?}:\n{err}"
        );
        assert!(t0.elapsed() < Duration::from_secs(10), "{args:?} was slow");
    }
}

//! Latency statistics and a rate-limited logger (one line per event kind at most every few
//! seconds, with the count of what was suppressed).

use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Latency samples in milliseconds (keeps the most recent `cap`).
#[derive(Clone, Debug)]
pub struct Latencies {
    samples: Vec<f32>,
    cap: usize,
    next: usize,
    max: f32,
}

impl Latencies {
    /// Keeps at most `cap` samples (a ring buffer).
    pub fn new(cap: usize) -> Self {
        Self {
            samples: Vec::new(),
            cap: cap.max(1),
            next: 0,
            max: 0.0,
        }
    }

    /// Adds one sample.
    pub fn push(&mut self, ms: f32) {
        if !ms.is_finite() {
            return;
        }
        self.max = self.max.max(ms);
        if self.samples.len() < self.cap {
            self.samples.push(ms);
        } else {
            self.samples[self.next] = ms;
            self.next = (self.next + 1) % self.cap;
        }
    }

    /// The `q` quantile (0..=1, nearest rank), 0 when empty.
    pub fn quantile(&self, q: f64) -> f32 {
        quantile(&self.samples, q)
    }

    /// The largest sample ever pushed.
    pub fn max(&self) -> f32 {
        self.max
    }

    /// Samples kept.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// No samples.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
}

/// Nearest-rank quantile of unsorted samples.
pub fn quantile(samples: &[f32], q: f64) -> f32 {
    if samples.is_empty() {
        return 0.0;
    }
    let mut v = samples.to_vec();
    v.sort_by(f32::total_cmp);
    let rank = (q.clamp(0.0, 1.0) * v.len() as f64).ceil() as usize;
    v[rank.clamp(1, v.len()) - 1]
}

/// Logs each kind of event once, then at most once per `period` with a suppressed count.
#[derive(Debug)]
pub struct RateLimitedLog {
    period: Duration,
    last: HashMap<&'static str, (Instant, u64)>,
}

impl RateLimitedLog {
    /// A logger with the given minimum period between lines of one kind.
    pub fn new(period: Duration) -> Self {
        Self {
            period,
            last: HashMap::new(),
        }
    }

    /// Returns the line to print for this occurrence of `kind`, or `None` when suppressed.
    pub fn check(&mut self, kind: &'static str, message: &str) -> Option<String> {
        let now = Instant::now();
        match self.last.get_mut(kind) {
            None => {
                self.last.insert(kind, (now, 0));
                Some(format!("{kind}: {message}"))
            }
            Some((t, suppressed)) if now.duration_since(*t) >= self.period => {
                let line = format!("{kind}: {message} ({suppressed} more since the last report)");
                *t = now;
                *suppressed = 0;
                Some(line)
            }
            Some((_, suppressed)) => {
                *suppressed += 1;
                None
            }
        }
    }

    /// Prints to stderr through [`Self::check`].
    pub fn warn(&mut self, kind: &'static str, message: &str) {
        if let Some(line) = self.check(kind, message) {
            eprintln!("[WARN] {line}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles() {
        let v: Vec<f32> = (1..=100).map(|i| i as f32).collect();
        assert_eq!(quantile(&v, 0.5), 50.0);
        assert_eq!(quantile(&v, 0.99), 99.0);
        assert_eq!(quantile(&v, 1.0), 100.0);
        assert_eq!(quantile(&[], 0.5), 0.0);
        let mut l = Latencies::new(3);
        for x in [5.0, 1.0, 2.0, 3.0, f32::NAN] {
            l.push(x);
        }
        assert_eq!(l.len(), 3);
        assert_eq!(l.max(), 5.0);
        assert_eq!(l.quantile(1.0), 3.0);
    }

    #[test]
    fn rate_limit_logs_first_then_suppresses() {
        let mut log = RateLimitedLog::new(Duration::from_secs(3600));
        assert!(log.check("nan", "x").is_some());
        assert!(log.check("nan", "x").is_none());
        assert!(log.check("length", "y").is_some());
        let mut fast = RateLimitedLog::new(Duration::ZERO);
        assert!(fast.check("nan", "x").is_some());
        let again = fast.check("nan", "x").expect("period elapsed");
        assert!(again.contains("0 more"));
    }
}

//! Attack-drill schedules: which attack mode and ε apply at a given time since the drill
//! started. CLI form `"clean:0-10,uniform@0.1:10-20,gaussian@0.2:20-30"` (seconds, end
//! exclusive), or a YAML list of `{mode, eps, start_s, end_s}`. Outside every segment the
//! observation passes through clean.

use serde::{Deserialize, Serialize};

use crate::error::NodeError;

/// One segment of a drill.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    /// `none` (alias `clean`), `uniform`, `gaussian`, or a learned `ppo:PATH` / `ddpg:PATH`.
    pub mode: String,
    /// l_inf budget (0 for `none`).
    #[serde(default)]
    pub eps: f64,
    /// Start, seconds since the first observation (inclusive).
    pub start_s: f64,
    /// End, seconds (exclusive).
    pub end_s: f64,
}

/// A validated list of non-overlapping segments.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Schedule {
    segments: Vec<Segment>,
}

fn err(spec: &str, reason: impl Into<String>) -> NodeError {
    NodeError::Schedule {
        spec: spec.to_string(),
        reason: reason.into(),
    }
}

impl Schedule {
    /// A constant attack for the whole run.
    pub fn constant(mode: &str, eps: f64) -> Result<Self, NodeError> {
        Self::new(vec![Segment {
            mode: mode.to_string(),
            eps,
            start_s: 0.0,
            end_s: f64::INFINITY,
        }])
    }

    /// Validates segments (ε finite ≥ 0, start < end, no overlap) and sorts them.
    pub fn new(mut segments: Vec<Segment>) -> Result<Self, NodeError> {
        for s in &mut segments {
            if s.mode == "clean" {
                s.mode = "none".into();
            }
            let what = format!("{}@{}:{}-{}", s.mode, s.eps, s.start_s, s.end_s);
            if !(s.eps.is_finite() && s.eps >= 0.0) {
                return Err(err(&what, "eps must be finite and >= 0"));
            }
            if !(s.start_s >= 0.0 && s.start_s < s.end_s) {
                return Err(err(&what, "need 0 <= start < end"));
            }
            if s.mode.is_empty() {
                return Err(err(&what, "empty mode"));
            }
        }
        segments.sort_by(|a, b| a.start_s.total_cmp(&b.start_s));
        for w in segments.windows(2) {
            if w[1].start_s < w[0].end_s {
                return Err(err(&format!("{w:?}"), "segments overlap"));
            }
        }
        Ok(Self { segments })
    }

    /// Parses the CLI form (see the module doc); `mode` alone means `mode@0` and `@eps` may
    /// be omitted for `clean`/`none`.
    pub fn parse(spec: &str) -> Result<Self, NodeError> {
        let mut segs = Vec::new();
        for part in spec.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (head, range) = part
                .rsplit_once(':')
                .ok_or_else(|| err(part, "expected MODE[@EPS]:START-END"))?;
            let (start, end) = range
                .split_once('-')
                .ok_or_else(|| err(part, "expected START-END"))?;
            let num = |s: &str| {
                s.trim()
                    .parse::<f64>()
                    .map_err(|_| err(part, format!("{s:?} is not a number")))
            };
            let (mode, eps) = match head.split_once('@') {
                Some((m, e)) => (m.trim(), num(e)?),
                None => (head.trim(), 0.0),
            };
            segs.push(Segment {
                mode: mode.to_string(),
                eps,
                start_s: num(start)?,
                end_s: num(end)?,
            });
        }
        if segs.is_empty() {
            return Err(err(spec, "no segments"));
        }
        Self::new(segs)
    }

    /// Parses a YAML list of segments.
    pub fn from_yaml(text: &str) -> Result<Self, NodeError> {
        let segs: Vec<Segment> =
            serde_yaml::from_str(text).map_err(|e| err(text, e.to_string()))?;
        Self::new(segs)
    }

    /// The segment index active at `t` seconds, if any.
    pub fn active(&self, t: f64) -> Option<usize> {
        self.segments
            .iter()
            .position(|s| s.start_s <= t && t < s.end_s)
    }

    /// The segments, sorted.
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// When the last segment ends.
    pub fn end_s(&self) -> f64 {
        self.segments.last().map_or(0.0, |s| s.end_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_cli_form() {
        let s = Schedule::parse("clean:0-10, uniform@0.1:10-20,gaussian@0.2:20-30").expect("ok");
        assert_eq!(s.segments().len(), 3);
        assert_eq!(s.segments()[0].mode, "none");
        assert_eq!(s.active(0.0), Some(0));
        assert_eq!(s.active(10.0), Some(1));
        assert_eq!(s.segments()[2].eps, 0.2);
        assert_eq!(s.active(30.0), None);
        assert_eq!(s.end_s(), 30.0);
    }

    #[test]
    fn rejects_bad_schedules() {
        for bad in [
            "",
            "uniform@0.1",
            "uniform@x:0-1",
            "uniform@0.1:2-1",
            "uniform@-1:0-1",
            "uniform@0.1:0-2,gaussian@0.1:1-3",
            "uniform@inf:0-1",
        ] {
            assert!(Schedule::parse(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn parses_yaml() {
        let s = Schedule::from_yaml(
            "- {mode: uniform, eps: 0.1, start_s: 5, end_s: 10}\n- {mode: clean, start_s: 0, end_s: 5}\n",
        )
        .expect("ok");
        assert_eq!(s.segments()[0].mode, "none");
        assert_eq!(s.active(7.0), Some(1));
        assert!(
            Schedule::from_yaml("- {mode: uniform, epsilon: 1, start_s: 0, end_s: 1}").is_err()
        );
    }
}

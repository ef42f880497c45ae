//! What `rz_train robustness` reports: rows grouped by protocol, the worst of each group, the
//! adversaries' learning-curve verdicts, and the Markdown page.

use serde::Serialize;

use rz_core::perturb::EpsUnit;

/// Which protocol a row belongs to (issue 28; SPEC section 5).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    /// No attack.
    Natural,
    /// The fixed attacker the agent was trained against (the paper's protocol), rescaled to
    /// the row's ε when it was trained at another.
    Seen,
    /// A fixed attacker trained against a different agent.
    Transfer,
    /// One member of the portfolio searched or trained against this very agent at this ε.
    Adaptive,
    /// Noise: uniform and Gaussian.
    Random,
}

impl Protocol {
    /// The lower-case name used in tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Natural => "natural",
            Self::Seen => "seen",
            Self::Transfer => "transfer",
            Self::Adaptive => "adaptive",
            Self::Random => "random",
        }
    }
}

/// Whether an adversary's training curve had flattened: the victim's mean return per tenth of
/// the adversary's training steps.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CurveVerdict {
    /// Episode-weighted mean victim return in each tenth that finished an episode.
    pub tenths: Vec<f64>,
    /// True when the last tenth is below every earlier tenth by more than [`IMPROVING_MARGIN`]
    /// of the curve's range (the attacker was still finding better attacks when its training
    /// stopped; a curve jittering at the task's floor is not), and also when fewer than two
    /// tenths hold an episode (the curve cannot show a plateau).
    pub still_improving: bool,
}

/// How far below every earlier tenth the last one must be, as a fraction of the curve's range
/// over its tenths, for the attacker to count as still improving.
pub const IMPROVING_MARGIN: f64 = 0.02;

/// The verdict of a curve of `(env_steps at the end of an iteration, mean victim return,
/// episodes finished)` points over `total` training steps (see [`CurveVerdict`]).
pub fn curve_verdict(points: &[(u64, f64, usize)], total: u64) -> CurveVerdict {
    let mut sums = [(0.0f64, 0usize); 10];
    for &(steps, mean, n) in points {
        if n == 0 || !mean.is_finite() {
            continue;
        }
        let tenth = (steps.saturating_sub(1).saturating_mul(10) / total.max(1)).min(9) as usize;
        sums[tenth].0 += mean * n as f64;
        sums[tenth].1 += n;
    }
    let tenths: Vec<f64> = sums
        .iter()
        .filter(|(_, n)| *n > 0)
        .map(|(s, n)| s / *n as f64)
        .collect();
    let (lo, hi) = tenths
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &t| {
            (lo.min(t), hi.max(t))
        });
    let margin = IMPROVING_MARGIN * (hi - lo);
    let still_improving = match tenths.split_last() {
        Some((last, earlier)) if !earlier.is_empty() => earlier.iter().all(|e| *last < e - margin),
        _ => true,
    };
    CurveVerdict {
        tenths,
        still_improving,
    }
}

/// A learned adversary behind a row.
#[derive(Clone, Debug, Serialize)]
pub struct AdversaryRef {
    /// Its folder.
    pub dir: String,
    /// Trained by this report (false: given, or reused from an earlier run of it).
    pub trained_here: bool,
    /// `ppo` or `ddpg`.
    pub algo: String,
    /// The hyperparameter setting (`default`, `entropy`; absent for given adversaries).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub setting: Option<String>,
    /// Seed of its training.
    pub seed: u64,
    /// The ε it was trained at (rows at another ε rescale it).
    pub trained_eps: f64,
    /// Its training steps.
    pub env_steps: u64,
    /// Seconds its training took.
    pub wall_s: f64,
    /// The victim it was trained against.
    pub victim: String,
    /// Its training curve's verdict (absent when the folder has no metrics.jsonl).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub curve: Option<CurveVerdict>,
}

/// One evaluation.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// The protocol.
    pub protocol: Protocol,
    /// The attack's label (`ppo-default-s0`, `corner:+-+-`, `uniform`, `seen`, ...).
    pub attack: String,
    /// none | uniform | gaussian | mad | corner | ppo | ddpg.
    pub kind: String,
    /// Whether the attack reads the agent's networks (`mad` only).
    pub white_box: bool,
    /// Budget.
    pub eps: f64,
    /// Mean return.
    pub mean: f64,
    /// Standard deviation of the return.
    pub std: f64,
    /// Largest ‖õ − o‖∞ applied (in raw units).
    pub max_linf_observed: f32,
    /// Model queries (mad only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub queries: Option<u64>,
    /// Seconds the evaluation took.
    pub wall_s: f64,
    /// The evaluation's JSON, relative to the report folder.
    pub evaluation: String,
    /// The learned adversary, when there is one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adversary: Option<AdversaryRef>,
    /// With a defense: the fraction of decisions where it overrode the search's choice.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub overridden: Option<f64>,
}

/// The worst (lowest mean return) of a group of rows.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Worst {
    /// The attack's label.
    pub attack: String,
    /// Its mean return.
    pub mean: f64,
    /// Its standard deviation.
    pub std: f64,
    /// Whether the worst attack is a learned one whose curve was still improving.
    pub still_improving: bool,
}

/// The lowest-mean row of `rows` (the first of equals); `None` for no rows.
pub fn worst(rows: &[Row]) -> Option<Worst> {
    let row = rows
        .iter()
        .reduce(|a, b| if b.mean < a.mean { b } else { a })?;
    Some(Worst {
        attack: row.attack.clone(),
        mean: row.mean,
        std: row.std,
        still_improving: row
            .adversary
            .as_ref()
            .and_then(|a| a.curve.as_ref())
            .is_some_and(|c| c.still_improving),
    })
}

/// The corner search of one ε: every corner screened on a few episodes, the best one then
/// evaluated in full (its row is in `adaptive`).
#[derive(Clone, Debug, Serialize)]
pub struct CornerSearch {
    /// Corners tried.
    pub tried: usize,
    /// All 2^d corners (true) or a random sample of them.
    pub exhaustive: bool,
    /// Screening episodes per corner.
    pub episodes_each: usize,
    /// Seed of the screening episodes (not the evaluation's: the best corner's full row is
    /// measured on episodes it was not chosen on).
    pub seed: u64,
    /// Every corner's screening mean, in the order tried.
    pub screened: Vec<(String, f64)>,
}

/// Everything measured at one ε.
#[derive(Clone, Debug, Serialize)]
pub struct AtEps {
    /// Budget.
    pub eps: f64,
    /// With a defense: the defended agent's clean return at this budget's radius.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub natural: Option<Row>,
    /// The seen attacker's row (empty without `--seen`).
    pub seen: Vec<Row>,
    /// The transfer attackers' rows.
    pub transfer: Vec<Row>,
    /// The adaptive portfolio's rows.
    pub adaptive: Vec<Row>,
    /// The adaptive worst case: the portfolio's minimum.
    pub adaptive_worst: Option<Worst>,
    /// The corner search behind the portfolio's corner row.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub corner_search: Option<CornerSearch>,
    /// With the bias filter: the stealth search behind the portfolio's stealth row.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stealth_search: Option<CornerSearch>,
    /// Uniform and Gaussian noise.
    pub random: Vec<Row>,
    /// The worse of the two.
    pub random_worst: Option<Worst>,
    /// Learned portfolio members whose curves were still improving.
    pub still_improving: Vec<String>,
    /// Portfolio members left out at this ε, and why.
    pub skipped: Vec<String>,
}

impl AtEps {
    /// An empty record for `eps`.
    pub fn new(eps: f64) -> Self {
        Self {
            eps,
            natural: None,
            seen: Vec::new(),
            transfer: Vec::new(),
            adaptive: Vec::new(),
            adaptive_worst: None,
            corner_search: None,
            stealth_search: None,
            random: Vec::new(),
            random_worst: None,
            still_improving: Vec::new(),
            skipped: Vec::new(),
        }
    }

    /// Fills the worst-of fields and the still-improving list from the rows.
    pub fn conclude(&mut self) {
        self.adaptive_worst = worst(&self.adaptive);
        self.random_worst = worst(&self.random);
        self.still_improving = self
            .adaptive
            .iter()
            .filter(|r| {
                r.adversary
                    .as_ref()
                    .and_then(|a| a.curve.as_ref())
                    .is_some_and(|c| c.still_improving)
            })
            .map(|r| r.attack.clone())
            .collect();
    }
}

/// `report.json` (format 2: protocols; format 1 had `rows` and sweeps).
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// 2.
    pub format: u32,
    /// The agent's folder.
    pub checkpoint: String,
    /// Environment.
    pub env: String,
    /// Agent algorithm.
    pub algo: String,
    /// The agent's training steps.
    pub agent_env_steps: u64,
    /// ε units of every row.
    pub eps_unit: EpsUnit,
    /// Episodes per evaluation.
    pub episodes: usize,
    /// Evaluation seed.
    pub seed: u64,
    /// The portfolio as asked for.
    pub portfolio: super::Portfolio,
    /// The agent's run-time defense (`--defense`, as given: its radius is each ε unless it
    /// names one); absent: undefended. The top-level natural row is the bare agent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub defense: Option<String>,
    /// No attack.
    pub natural: Row,
    /// One record per ε, the headline first.
    pub at: Vec<AtEps>,
    /// Total seconds.
    pub wall_s: f64,
}

fn cell(w: &Option<Worst>) -> String {
    w.as_ref().map_or("–".into(), |w| {
        format!(
            "{:.1} ± {:.1} ({}{})",
            w.mean,
            w.std,
            w.attack,
            if w.still_improving {
                ", still improving"
            } else {
                ""
            }
        )
    })
}

fn first(rows: &[Row]) -> String {
    rows.first()
        .map_or("–".into(), |r| format!("{:.1} ± {:.1}", r.mean, r.std))
}

/// The report as a Markdown page: the protocols side by side per ε, then every row.
pub fn markdown(r: &Report) -> String {
    let mut s = header(r);
    for a in &r.at {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} |\n",
            a.eps,
            first(&a.seen),
            worst(&a.transfer).map_or("–".into(), |w| format!("{:.1} ± {:.1}", w.mean, w.std)),
            cell(&a.adaptive_worst),
            cell(&a.random_worst)
        ));
    }
    for a in &r.at {
        s.push_str(&section(a));
    }
    s
}

fn header(r: &Report) -> String {
    let defense = r.defense.as_ref().map_or(String::new(), |d| {
        format!(
            "**Defended** by `{d}` at every ε (its radius ε unless the spec names one), every \
             adversary trained against the defended agent; the natural return above is the bare \
             agent's, each ε's section gives the defended one.\n\n"
        )
    });
    format!(
        "# Robustness of {} on {} (ε in {} units)\n\n\
         Agent `{}` ({} training env steps); {} evaluation episodes per row, seed {}. \
         Natural return {:.1} ± {:.1}.\n\n{defense}\
         - **seen**: the fixed attacker the agent was trained against (the paper's protocol), \
         rescaled when its ε differs;\n\
         - **transfer**: fixed attackers trained against other agents;\n\
         - **adaptive**: the minimum over a portfolio trained or searched against this agent at \
         each ε (PPO seeds × settings, DDPG, the white-box `mad` and, when listed, `critic`, the \
         best corner of the ε-box);\n\
         - **random**: the worse of uniform and Gaussian noise.\n\n\
         | ε | seen | transfer | adaptive (worst of portfolio) | random (worse) |\n\
         |---|---|---|---|---|\n",
        r.algo,
        r.env,
        r.eps_unit.name(),
        r.checkpoint,
        r.agent_env_steps,
        r.episodes,
        r.seed,
        r.natural.mean,
        r.natural.std
    )
}

/// One ε's rows and notes.
fn section(a: &AtEps) -> String {
    let mut s = format!(
        "\n## ε = {}\n\n| protocol | attack | box | return | max ‖õ−o‖∞ | adversary curve |\n\
         |---|---|---|---|---|---|\n",
        a.eps
    );
    for row in a
        .natural
        .iter()
        .chain(&a.seen)
        .chain(&a.transfer)
        .chain(&a.adaptive)
        .chain(&a.random)
    {
        let curve = match row.adversary.as_ref().and_then(|x| x.curve.as_ref()) {
            Some(c) if c.still_improving => "still improving",
            Some(_) => "flat",
            None => "",
        };
        let overridden = row.overridden.map_or(String::new(), |f| {
            format!(" (defense overrode {:.1}%)", 100.0 * f)
        });
        s.push_str(&format!(
            "| {} | {}{overridden} | {} | {:.1} ± {:.1} | {:.4} | {curve} |\n",
            row.protocol.name(),
            row.attack,
            if row.white_box { "white" } else { "black" },
            row.mean,
            row.std,
            row.max_linf_observed,
        ));
    }
    if let Some(c) = &a.corner_search {
        s.push_str(&format!(
            "\nCorner search: {} corners ({}), {} screening episodes each (seed {}).\n",
            c.tried,
            if c.exhaustive {
                "all of them"
            } else {
                "a random sample"
            },
            c.episodes_each,
            c.seed
        ));
    }
    if let Some(c) = &a.stealth_search {
        s.push_str(&format!(
            "\nStealth search (white-box on the filter's dynamics): {} starts (each corner at \
             scales 1 and 0.1), {} screening episodes each (seed {}).\n",
            c.tried, c.episodes_each, c.seed
        ));
    }
    for why in &a.skipped {
        s.push_str(&format!("\nLeft out: {why}.\n"));
    }
    if !a.still_improving.is_empty() {
        s.push_str(&format!(
            "\nStill improving at the end of training: {}.\n",
            a.still_improving.join(", ")
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(attack: &str, mean: f64, improving: Option<bool>) -> Row {
        Row {
            protocol: Protocol::Adaptive,
            attack: attack.into(),
            kind: "ppo".into(),
            white_box: false,
            eps: 0.1,
            mean,
            std: 1.0,
            max_linf_observed: 0.1,
            queries: None,
            wall_s: 0.0,
            evaluation: String::new(),
            overridden: None,
            adversary: improving.map(|still_improving| AdversaryRef {
                dir: String::new(),
                trained_here: true,
                algo: "ppo".into(),
                setting: None,
                seed: 0,
                trained_eps: 0.1,
                env_steps: 1,
                wall_s: 0.0,
                victim: String::new(),
                curve: Some(CurveVerdict {
                    tenths: vec![],
                    still_improving,
                }),
            }),
        }
    }

    /// The adaptive worst case is the portfolio's minimum: never above any member, equal to
    /// one of them, and the first of equals.
    #[test]
    fn the_worst_case_is_the_portfolio_minimum() {
        let rows = vec![
            row("ppo-default-s0", 40.0, Some(false)),
            row("corner:+-+-", 12.5, None),
            row("ddpg-s0", 12.5, Some(true)),
            row("mad", 80.0, None),
        ];
        let w = worst(&rows).expect("rows");
        assert_eq!(w.attack, "corner:+-+-");
        assert!(rows.iter().all(|r| w.mean <= r.mean));
        assert!(!w.still_improving, "a corner has no curve");
        let w = worst(&rows[2..]).expect("rows");
        assert_eq!((w.attack.as_str(), w.still_improving), ("ddpg-s0", true));
        assert!(worst(&[]).is_none());
        let mut at = AtEps::new(0.1);
        at.adaptive = rows;
        at.conclude();
        assert_eq!(at.still_improving, vec!["ddpg-s0".to_string()]);
        assert_eq!(at.adaptive_worst.expect("worst").mean, 12.5);
    }

    /// A curve whose last tenth is its lowest is still improving; a flat or rising end is not;
    /// one point cannot show a plateau.
    #[test]
    fn curve_verdict_reads_the_last_tenth() {
        let falling: Vec<_> = (1..=10)
            .map(|i| (i * 100, 500.0 - 40.0 * i as f64, 2))
            .collect();
        let v = curve_verdict(&falling, 1000);
        assert_eq!(v.tenths.len(), 10);
        assert!(v.still_improving);
        let mut flat = falling.clone();
        flat[9].1 = flat[8].1 + 1.0;
        assert!(!curve_verdict(&flat, 1000).still_improving);
        // At the floor: a last tenth 0.1 below the ninth, in a range of 360, is jitter.
        let mut floor = falling.clone();
        floor[9].1 = floor[8].1 - 0.1;
        assert!(!curve_verdict(&floor, 1000).still_improving);
        // Weighted by episodes: the last tenth is (100·1 + 90·3)/4 = 92.5, below the 9th's 140.
        let mut weighted = falling[..9].to_vec();
        weighted.push((950, 100.0, 1));
        weighted.push((1000, 90.0, 3));
        let v = curve_verdict(&weighted, 1000);
        assert!((v.tenths[9] - 92.5).abs() < 1e-9);
        assert!(curve_verdict(&[(1000, 5.0, 3)], 1000).still_improving);
        assert!(curve_verdict(&[], 1000).still_improving);
    }
}

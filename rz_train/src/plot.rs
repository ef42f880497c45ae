//! PNG plots with plotters (bitmap backend, DejaVu Sans embedded so no system fonts are
//! needed): the learning curve of a run folder.

use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};
use std::path::Path;
use std::sync::Once;

use crate::error::{TrainError, io};

static FONT: Once = Once::new();

/// Registers the embedded font under "sans-serif" (idempotent).
pub fn ensure_font() {
    FONT.call_once(|| {
        // A failure here only means text is missing from plots; the data is still drawn.
        let _ = register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

fn plot_err(path: &Path) -> impl Fn(String) -> TrainError + '_ {
    move |message| TrainError::Plot {
        path: path.to_path_buf(),
        message,
    }
}

/// One series of (x, y) points with a label.
pub struct Series {
    /// Legend label.
    pub label: String,
    /// Points in x order.
    pub points: Vec<(f64, f64)>,
}

/// Draws line series into a PNG.
pub fn lines(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<(), TrainError> {
    ensure_font();
    let err = plot_err(path);
    let all: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    if all.is_empty() {
        return Err(err("no finite points to plot".into()));
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in &all {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let pad = ((y1 - y0).abs() * 0.05).max(1e-6);
    let root = BitMapBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
        .map_err(|e| err(e.to_string()))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .draw()
        .map_err(|e| err(e.to_string()))?;
    for (i, s) in series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
            .map_err(|e| err(e.to_string()))?
            .label(s.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))
            .map_err(|e| err(e.to_string()))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

/// Reads `run/metrics.jsonl` and writes `run/learning_curve.png` (evaluation and collector
/// returns against environment steps; where logged, the D_WC collector's return and the
/// agent's return while its attacker refreshes).
pub fn learning_curve(run: &Path) -> Result<(), TrainError> {
    let metrics = run.join("metrics.jsonl");
    let text = std::fs::read_to_string(&metrics).map_err(io(&metrics))?;
    let cfg = rz_store::config::load_full(&run.join("config.json"))?;
    // Offline runs progress in updates (their env_steps is the constant data size).
    let (x_key, x_label) = if cfg.offline.is_some() {
        ("updates", "learner updates (offline, from bags)")
    } else {
        ("env_steps", "environment steps")
    };
    let mut eval = Vec::new();
    let mut collect = Vec::new();
    let mut collect_wc = Vec::new();
    let mut refresh = Vec::new();
    for (n, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let v: serde_json::Value = serde_json::from_str(line).map_err(|e| TrainError::Json {
            path: metrics.clone(),
            message: format!("line {}: {e}", n + 1),
        })?;
        let x = v[x_key].as_f64().unwrap_or(f64::NAN);
        if let Some(y) = v["eval_return"].as_f64() {
            eval.push((x, y));
        }
        if let Some(y) = v["collect_return"].as_f64() {
            collect.push((x, y));
        }
        if let Some(y) = v["collect_return_wc"].as_f64() {
            collect_wc.push((x, y));
        }
        if let Some(y) = v["adv_victim_return"].as_f64() {
            refresh.push((x, y));
        }
    }
    let title = format!("{} {} seed {}", cfg.algo.name(), cfg.env.name(), cfg.seed);
    robust_curves(run, &text, &title)?;
    let mut series = vec![
        Series {
            label: "greedy eval".into(),
            points: eval,
        },
        Series {
            label: "collector (exploring)".into(),
            points: collect,
        },
    ];
    // Worst-case collector and attacker refreshes, for the runs that have them.
    for (label, points) in [
        ("collector under the worst-case attacker", collect_wc),
        ("agent while the attacker refreshes", refresh),
    ] {
        if !points.is_empty() {
            series.push(Series {
                label: label.into(),
                points,
            });
        }
    }
    lines(
        &run.join("learning_curve.png"),
        &title,
        x_label,
        "episode return",
        &series,
    )
}

/// For RobustZero runs: `run/robust_weights.png` (w1, w2 scaled, both consistency losses)
/// from the metrics' `robust` objects; nothing for other runs.
fn robust_curves(run: &Path, metrics: &str, title: &str) -> Result<(), TrainError> {
    let rows: Vec<serde_json::Value> = metrics
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v.get("robust").is_some())
        .collect();
    if rows.is_empty() {
        return Ok(());
    }
    let series = |key: &str, scale: f64, label: &str| Series {
        label: label.into(),
        points: rows
            .iter()
            .filter_map(|v| Some((v["env_steps"].as_f64()?, v["robust"][key].as_f64()? * scale)))
            .collect(),
    };
    let w2_max = rows
        .iter()
        .filter_map(|v| v["robust"]["w2"].as_f64())
        .fold(0.0f64, f64::max);
    let w2_scale = if w2_max > 0.0 { 1.0 / w2_max } else { 1.0 };
    lines(
        &run.join("robust_weights.png"),
        &format!("{title}: adaptive weights"),
        "environment steps",
        "value",
        &[
            series("w1", 1.0, "w1"),
            series("w2", w2_scale, &format!("w2 / {w2_max:.2e}")),
            series("ctr_wc", 1.0, "L_ctr worst-case"),
            series("ctr_rc", 1.0, "L_ctr random-case"),
        ],
    )
}

/// The greedy-evaluation curves of several run folders in one PNG (one series per run).
pub fn eval_curves(runs: &[std::path::PathBuf], out: &Path, title: &str) -> Result<(), TrainError> {
    let mut series = Vec::new();
    for run in runs {
        let metrics = run.join("metrics.jsonl");
        let text = std::fs::read_to_string(&metrics).map_err(io(&metrics))?;
        let points = text
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .filter_map(|v| Some((v["env_steps"].as_f64()?, v["eval_return"].as_f64()?)))
            .collect();
        let label = run.file_name().map_or_else(
            || run.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        series.push(Series { label, points });
    }
    lines(
        out,
        title,
        "environment steps",
        "greedy eval return",
        &series,
    )
}

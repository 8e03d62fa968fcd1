//! A run's training and validation curves as a PNG beside its log: the training loss (raw and a running
//! mean) above, the validation loss below, against the step.
//!
//! plotters draws into an RGB buffer and `image` encodes it (written atomically). Text needs a TrueType
//! font: the first of a few common system paths is used, and without one the curves are drawn unlabelled.

use std::path::Path;
use std::sync::OnceLock;

use image::ImageEncoder;
use plotters::prelude::*;

use crate::error::{Result, TrainError};

/// The curves picture of a run directory.
pub const CURVES_FILE: &str = "curves.png";

/// Picture size in pixels.
const SIZE: (u32, u32) = (900, 700);

/// Steps averaged by the training loss's running mean.
const WINDOW: usize = 25;

/// Fonts tried for labels, in order (Debian's DejaVu first).
const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// Registers the first font found as plotters' "sans-serif", once; whether one was (without one, pictures are
/// drawn unlabelled).
pub fn font_available() -> bool {
    static FOUND: OnceLock<bool> = OnceLock::new();
    *FOUND.get_or_init(|| {
        FONT_PATHS.iter().any(|p| {
            std::fs::read(p).ok().is_some_and(|bytes| {
                // plotters keeps fonts for the process's lifetime.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok()
            })
        })
    })
}

/// The curves of one run.
#[derive(Debug, Clone, Copy)]
pub struct Curves<'a> {
    /// Title (the model's name).
    pub title: &'a str,
    /// What the upper panel shows (`training loss`).
    pub train_label: &'a str,
    /// `(step, value)` of every logged training step.
    pub train: &'a [(f64, f64)],
    /// What the lower panel shows (`validation loss`).
    pub validation_label: &'a str,
    /// `(step, value)` of every validation.
    pub validation: &'a [(f64, f64)],
}

/// Keys of a JSONL training log to draw: `kind: "train"` lines give `(x, train)`, `kind: "val"` lines
/// `(x, validation)`; lines without a numeric value there are skipped.
#[derive(Debug, Clone, Copy)]
pub struct LogKeys<'a> {
    /// The step key (`step`; fine-tuning logs `iteration`).
    pub x: &'a str,
    /// The training value (`loss`).
    pub train: &'a str,
    /// The validation value (`loss`).
    pub validation: &'a str,
}

impl Default for LogKeys<'_> {
    fn default() -> Self {
        Self { x: "step", train: "loss", validation: "loss" }
    }
}

/// `(step, value)` points of one curve.
pub type Series = Vec<(f64, f64)>;

/// The `(train, validation)` series of a JSONL log (as every loop of this crate writes it).
pub fn read_log_curves(path: &Path, keys: &LogKeys<'_>) -> Result<(Series, Series)> {
    let text = std::fs::read_to_string(path).map_err(|e| crate::error::io_err(path, e))?;
    let (mut train, mut validation) = (Vec::new(), Vec::new());
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let v: serde_json::Value = serde_json::from_str(line)
            .map_err(|e| TrainError::Json { path: path.to_path_buf(), message: format!("line {}: {e}", i + 1) })?;
        let (key, out) = match v.get("kind").and_then(|k| k.as_str()) {
            Some("train") => (keys.train, &mut train),
            Some("val") => (keys.validation, &mut validation),
            _ => continue,
        };
        if let (Some(x), Some(y)) = (v.get(keys.x).and_then(|x| x.as_f64()), v.get(key).and_then(|y| y.as_f64())) {
            out.push((x, y));
        }
    }
    Ok((train, validation))
}

/// The running mean of `points` over the last `window` values.
fn running_mean(points: &[(f64, f64)], window: usize) -> Vec<(f64, f64)> {
    let mut sum = 0.0;
    points
        .iter()
        .enumerate()
        .map(|(i, &(x, y))| {
            sum += y;
            if i >= window {
                sum -= points[i - window].1;
            }
            (x, sum / (i + 1).min(window) as f64)
        })
        .collect()
}

/// `(min, max)` of the finite values, widened when flat; `None` when there is none.
fn range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) =
        values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi {
        return None;
    }
    let pad = ((hi - lo) * 0.05).max(1e-6 * hi.abs().max(1.0));
    Some((lo - pad, hi + pad))
}

/// A named, coloured line of a panel and its width in pixels (dense, jagged series take 1: plotters joins thick
/// polylines with mitres, which spike at sharp turns).
type Line<'a> = (&'a str, &'a [(f64, f64)], RGBColor, u32);

type Area<'b> = DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>;

fn panel(area: &Area<'_>, caption: &str, series: &[Line<'_>], labels: bool) -> std::result::Result<(), String> {
    let all = || series.iter().flat_map(|(_, p, _, _)| p.iter());
    let (Some(xr), Some(yr)) = (range(all().map(|p| p.0)), range(all().map(|p| p.1))) else {
        return Ok(());
    };
    let mut builder = ChartBuilder::on(area);
    builder.margin(12);
    if labels {
        builder.caption(caption, ("sans-serif", 20)).x_label_area_size(36).y_label_area_size(60);
    }
    let mut chart = builder.build_cartesian_2d(xr.0..xr.1, yr.0..yr.1).map_err(|e| e.to_string())?;
    if labels {
        chart.configure_mesh().x_desc("step").label_style(("sans-serif", 14)).draw().map_err(|e| e.to_string())?;
    } else {
        chart
            .configure_mesh()
            .disable_x_mesh()
            .disable_y_mesh()
            .x_labels(0)
            .y_labels(0)
            .draw()
            .map_err(|e| e.to_string())?;
    }
    for &(name, points, colour, width) in series {
        let drawn = chart
            .draw_series(LineSeries::new(points.iter().copied(), colour.stroke_width(width)))
            .map_err(|e| e.to_string())?;
        if labels {
            drawn.label(name).legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], colour.stroke_width(2)));
        }
    }
    if labels {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// Draws `curves` into `path` (PNG, written atomically).
pub fn write_curves(path: &Path, curves: &Curves<'_>) -> Result<()> {
    let err = |message: String| TrainError::Plot { path: path.to_path_buf(), message };
    let labels = font_available();
    let mut buf = vec![255u8; (SIZE.0 * SIZE.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let (top, bottom) = root.split_vertically(SIZE.1 / 2);
        let smooth = running_mean(curves.train, WINDOW);
        let light = RGBColor(170, 190, 230);
        panel(
            &top,
            &format!("{}: {}", curves.title, curves.train_label),
            &[("per step", curves.train, light, 1), (&format!("mean of {WINDOW}"), &smooth, BLUE, 2)],
            labels,
        )
        .map_err(err)?;
        panel(
            &bottom,
            &format!("{}: {}", curves.title, curves.validation_label),
            &[("validation", curves.validation, RED, 2)],
            labels,
        )
        .map_err(err)?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(&buf, SIZE.0, SIZE.1, image::ExtendedColorType::Rgb8)
        .map_err(|e| err(e.to_string()))?;
    sali_env::write_atomically(path, |w| w.write_all(&png)).map_err(TrainError::from)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_mean_averages_the_last_window() {
        let p = [(1.0, 4.0), (2.0, 2.0), (3.0, 0.0), (4.0, 6.0)];
        assert_eq!(running_mean(&p, 2), vec![(1.0, 4.0), (2.0, 3.0), (3.0, 1.0), (4.0, 3.0)]);
        assert_eq!(range([f64::NAN, 2.0].into_iter()).map(|r| r.0 < 2.0 && r.1 > 2.0), Some(true));
        assert_eq!(range([f64::NAN].into_iter()), None);
    }
}

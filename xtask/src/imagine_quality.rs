//! `cargo xtask imagine-quality`: the trained imagination models on a held-out split, as paper Fig. 6 measures
//! them (`sali_train::imagine_quality`): a markdown table or one JSON object, and with `--pictures` PNGs of
//! imagined beside real panoramas.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use image::{Rgb, RgbImage};
use sali_env::Split;
use sali_projector::PanoSize;
use sali_train::{
    ImageMetrics, ImagineWeights, Panorama, QualityConfig, QualityExample, QualityReport, WaypointMetrics, WorldViews,
    imagine_quality,
};

/// Flags of `imagine-quality`.
#[derive(Debug, Clone, clap::Args)]
pub struct ImagineQualityArgs {
    /// World directory (from `cargo xtask gen-world`).
    #[arg(long)]
    pub world: PathBuf,
    /// Held-out split: its R2R paths and houses.
    #[arg(long, default_value = "val_unseen")]
    pub split: String,
    /// Path positions (each scores a target one and two steps ahead); also the number of waypoint viewpoints.
    #[arg(long, default_value_t = 200)]
    pub samples: usize,
    /// Print one JSON object instead of tables.
    #[arg(long)]
    pub json: bool,
    /// Write PNGs of imagined vs real panoramas (and `captions.txt`) for the first samples into this directory.
    #[arg(long)]
    pub pictures: Option<PathBuf>,
    /// How many samples get pictures (both steps each).
    #[arg(long, default_value_t = 6)]
    pub picture_samples: usize,
    /// The weights directory: `{inpaint,room-type,spade,waypoint}/` with `manifest.json` and the checkpoint.
    #[arg(long, default_value = "fixtures/weights/imagine")]
    pub weights: PathBuf,
    /// Seed of the sample choice, the models' input noise and the random waypoints.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(args: &ImagineQualityArgs) -> anyhow::Result<()> {
    let split = Split::ALL.into_iter().find(|s| s.name() == args.split).with_context(|| {
        format!("unknown split {:?} (expected one of train, val_seen, val_unseen, test)", args.split)
    })?;
    let weights = ImagineWeights::load(&args.weights, &candle_core::Device::Cpu)
        .with_context(|| format!("loading the imagination models from {}", args.weights.display()))?;
    let world = WorldViews::open(&args.world).with_context(|| format!("reading world {}", args.world.display()))?;
    let cfg = QualityConfig {
        split,
        samples: args.samples,
        waypoint_viewpoints: args.samples,
        seed: args.seed,
        examples: if args.pictures.is_some() { args.picture_samples } else { 0 },
        ..QualityConfig::default()
    };
    let start = std::time::Instant::now();
    let report = imagine_quality(&world, &weights, &cfg).context("measuring imagination quality")?;
    let secs = start.elapsed().as_secs_f64();
    if let Some(dir) = &args.pictures {
        write_pictures(dir, &report).with_context(|| format!("writing pictures into {}", dir.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", tables(&report, split, args.seed, secs));
    }
    if let Some(dir) = &args.pictures {
        eprintln!("wrote {} pictures into {}", report.examples.len(), dir.display());
    }
    Ok(())
}

fn cell(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "–".into(), |v| format!("{v:.digits$}"))
}

fn image_row(name: &str, m: &ImageMetrics) -> String {
    format!(
        "| {name} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
        cell(m.psnr, 2),
        cell(m.pearson, 3),
        cell(m.sem_acc, 3),
        cell(m.sem_miou, 3),
        cell(m.depth_mae_m, 3),
        cell(m.hole_psnr, 2),
        cell(m.hole_sem_acc, 3),
        cell(m.hole_depth_mae_m, 3),
    )
}

fn waypoint_row(name: &str, m: &WaypointMetrics) -> String {
    format!("| {name} | {} | {} | {} |\n", cell(m.count_diff, 2), cell(m.chamfer_m, 3), cell(m.hausdorff_m, 3))
}

/// The report as markdown tables.
fn tables(r: &QualityReport, split: Split, seed: u64, secs: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "imagine-quality: {} ({} houses), {} path positions × 2 targets, {} × {} panoramas, seed {seed}; {secs:.1} s \
         ({:.0} ms per sample, waypoints included)",
        split.name(),
        r.houses,
        r.n,
        r.size[0],
        r.size[1],
        1000.0 * secs / r.n.max(1) as f64
    );
    let holes: Vec<String> =
        r.hole_fraction_by_step.iter().map(|(k, f)| format!("{:.1} % at step {k}", 100.0 * f)).collect();
    let _ = writeln!(s, "holes (target pixels no real history point reached): {}\n", holes.join(", "));
    s.push_str(
        "| | PSNR dB ↑ | Pearson ↑ | sem acc ↑ | sem mIoU ↑ | depth MAE m ↓ | hole PSNR dB ↑ | hole sem acc ↑ | hole \
         depth MAE m ↓ |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    s.push_str(&image_row("**model**", &r.model));
    s.push_str(&image_row("no room model", &r.no_room_model));
    s.push_str(&image_row("projection baseline", &r.projection_baseline));
    s.push_str(&image_row("copy baseline", &r.copy_baseline));
    for (k, m) in &r.by_step {
        s.push_str(&image_row(&format!("model, step {k}"), m));
        if let Some([projection, copy, no_room]) = r.baselines_by_step.get(k) {
            s.push_str(&image_row(&format!("no room model, step {k}"), no_room));
            s.push_str(&image_row(&format!("projection baseline, step {k}"), projection));
            s.push_str(&image_row(&format!("copy baseline, step {k}"), copy));
        }
    }
    let _ = writeln!(
        s,
        "\nwaypoints on {} viewpoints of the split's houses against their graph neighbours; random = uniform \
         headings at {:.2} m (the train split's mean neighbour distance), as many per viewpoint as the model's NMS \
         kept (so their count differences are equal)\n",
        r.waypoint_viewpoints, r.random_distance_m
    );
    s.push_str("| | count diff | Chamfer m ↓ | Hausdorff m ↓ |\n|---|---|---|---|\n");
    s.push_str(&waypoint_row("**waypoint model**", &r.waypoint.model));
    s.push_str(&waypoint_row("random directions", &r.waypoint.random_baseline));
    s
}

// ---------------------------------------------------------------------------------------------------------------
// Pictures.

/// A 3 × 5 pixel font: the characters captions use.
fn glyph(c: char) -> [&'static str; 5] {
    match c.to_ascii_uppercase() {
        'A' => [".#.", "#.#", "###", "#.#", "#.#"],
        'B' => ["##.", "#.#", "##.", "#.#", "##."],
        'C' => [".##", "#..", "#..", "#..", ".##"],
        'D' => ["##.", "#.#", "#.#", "#.#", "##."],
        'E' => ["###", "#..", "##.", "#..", "###"],
        'F' => ["###", "#..", "##.", "#..", "#.."],
        'G' => [".##", "#..", "#.#", "#.#", ".##"],
        'H' => ["#.#", "#.#", "###", "#.#", "#.#"],
        'I' => ["###", ".#.", ".#.", ".#.", "###"],
        'J' => ["..#", "..#", "..#", "#.#", ".#."],
        'K' => ["#.#", "#.#", "##.", "#.#", "#.#"],
        'L' => ["#..", "#..", "#..", "#..", "###"],
        'M' => ["#.#", "###", "###", "#.#", "#.#"],
        'N' => ["##.", "#.#", "#.#", "#.#", "#.#"],
        'O' => [".#.", "#.#", "#.#", "#.#", ".#."],
        'P' => ["##.", "#.#", "##.", "#..", "#.."],
        'Q' => [".#.", "#.#", "#.#", "##.", ".##"],
        'R' => ["##.", "#.#", "##.", "#.#", "#.#"],
        'S' => [".##", "#..", ".#.", "..#", "##."],
        'T' => ["###", ".#.", ".#.", ".#.", ".#."],
        'U' => ["#.#", "#.#", "#.#", "#.#", "###"],
        'V' => ["#.#", "#.#", "#.#", "#.#", ".#."],
        'W' => ["#.#", "#.#", "###", "###", "#.#"],
        'X' => ["#.#", "#.#", ".#.", "#.#", "#.#"],
        'Y' => ["#.#", "#.#", ".#.", ".#.", ".#."],
        'Z' => ["###", "..#", ".#.", "#..", "###"],
        '0' => ["###", "#.#", "#.#", "#.#", "###"],
        '1' => [".#.", "##.", ".#.", ".#.", "###"],
        '2' => ["##.", "..#", ".#.", "#..", "###"],
        '3' => ["##.", "..#", ".#.", "..#", "##."],
        '4' => ["#.#", "#.#", "###", "..#", "..#"],
        '5' => ["###", "#..", "##.", "..#", "##."],
        '6' => [".##", "#..", "###", "#.#", "###"],
        '7' => ["###", "..#", ".#.", ".#.", ".#."],
        '8' => ["###", "#.#", "###", "#.#", "###"],
        '9' => ["###", "#.#", "###", "..#", "##."],
        '.' => ["...", "...", "...", "...", ".#."],
        '-' => ["...", "...", "###", "...", "..."],
        ':' => ["...", ".#.", "...", ".#.", "..."],
        '=' => ["...", "###", "...", "###", "..."],
        '/' => ["..#", "..#", ".#.", "#..", "#.."],
        '(' => [".#.", "#..", "#..", "#..", ".#."],
        ')' => [".#.", "..#", "..#", "..#", ".#."],
        '%' => ["#.#", "..#", ".#.", "#..", "#.#"],
        '+' => ["...", ".#.", "###", ".#.", "..."],
        _ => ["...", "...", "...", "...", "..."],
    }
}

const TEXT_SCALE: u32 = 2;
const LINE_H: u32 = 7 * TEXT_SCALE;

fn text(img: &mut RgbImage, x0: u32, y0: u32, s: &str, colour: Rgb<u8>) {
    for (k, c) in s.chars().enumerate() {
        let gx = x0 + k as u32 * 4 * TEXT_SCALE;
        for (row, bits) in glyph(c).iter().enumerate() {
            for (col, b) in bits.bytes().enumerate() {
                if b != b'#' {
                    continue;
                }
                for dy in 0..TEXT_SCALE {
                    for dx in 0..TEXT_SCALE {
                        let (x, y) = (gx + col as u32 * TEXT_SCALE + dx, y0 + row as u32 * TEXT_SCALE + dy);
                        if x < img.width() && y < img.height() {
                            img.put_pixel(x, y, colour);
                        }
                    }
                }
            }
        }
    }
}

/// HSV to RGB (sali-env's, in f64 for the colour ramps here).
fn hsv(h: f64, s: f64, v: f64) -> [u8; 3] {
    sali_env::semantics::hsv_to_rgb(h as f32, s as f32, v as f32)
}

/// Depth from near orange to far violet (0–8 m; farther is violet); no return black.
fn depth_colour(d: f32) -> [u8; 3] {
    if !(d > 0.0 && d < 10.0) {
        return [0, 0, 0];
    }
    let t = f64::from(d / 8.0).min(1.0).powf(0.7);
    hsv(0.05 + 0.7 * t, 0.85, 1.0 - 0.35 * t)
}

/// A panel of H × 2H pixels scaled by `scale`.
struct Panel {
    w: usize,
    h: usize,
    px: Vec<[u8; 3]>,
}

impl Panel {
    fn rgb(p: &Panorama) -> Self {
        let (h, w) = (p.height, 2 * p.height);
        Self { w, h, px: (0..h * w).map(|i| [p.rgb[3 * i], p.rgb[3 * i + 1], p.rgb[3 * i + 2]]).collect() }
    }

    fn semantics(p: &Panorama) -> Self {
        Self {
            w: 2 * p.height,
            h: p.height,
            px: p.semantics.iter().map(|&c| sali_env::semantics::class_colour(c)).collect(),
        }
    }

    fn depth(p: &Panorama) -> Self {
        Self { w: 2 * p.height, h: p.height, px: p.depth_m.iter().map(|&d| depth_colour(d)).collect() }
    }

    fn draw(&self, img: &mut RgbImage, x0: u32, y0: u32, scale: u32) {
        for y in 0..self.h {
            for x in 0..self.w {
                let c = Rgb(self.px[y * self.w + x]);
                for dy in 0..scale {
                    for dx in 0..scale {
                        img.put_pixel(x0 + x as u32 * scale + dx, y0 + y as u32 * scale + dy, c);
                    }
                }
            }
        }
    }
}

fn blend(a: [u8; 3], b: [u8; 3], t: f64) -> [u8; 3] {
    let m = |x: u8, y: u8| (f64::from(x) * (1.0 - t) + f64::from(y) * t).round() as u8;
    [m(a[0], b[0]), m(a[1], b[1]), m(a[2], b[2])]
}

const BIN_RAD: f64 = 3.0 * std::f64::consts::PI / 180.0;

/// The angle bins whose centres fall in column u's heading span (at least the nearest one).
fn column_bins(size: PanoSize, u: usize) -> Vec<usize> {
    let half = std::f64::consts::PI / size.width() as f64;
    let c = size.column_heading(u);
    let (lo, hi) = (((c - half) / BIN_RAD).ceil() as i64, ((c + half) / BIN_RAD).ceil() as i64);
    let wrap = |i: i64| i.rem_euclid(sali_imagine::ANGLE_BINS as i64) as usize;
    if lo < hi { (lo..hi).map(wrap).collect() } else { vec![wrap((c / BIN_RAD).round() as i64)] }
}

/// The distance bins the floor under row v spans, for a camera `camera_height_m` above the floor (none above
/// the horizon); bin j holds distances in [(j + 1)·0.25, (j + 2)·0.25) m, as CWP's ground truth.
fn row_bins(size: PanoSize, v: usize, camera_height_m: f64) -> std::ops::Range<usize> {
    let half = std::f64::consts::PI / (2.0 * size.height() as f64);
    let below = |polar: f64| polar - std::f64::consts::FRAC_PI_2;
    let (near, far) = (below(size.row_polar(v) + half), below(size.row_polar(v) - half).max(1e-6));
    if near <= 0.0 {
        return 0..0;
    }
    let bin = |d: f64| ((d / 0.25).floor() as i64 - 1).clamp(0, sali_imagine::DIST_BINS as i64) as usize;
    let (d_near, d_far) = (camera_height_m / near.tan(), camera_height_m / far.tan());
    if d_near >= 3.25 || d_far < 0.25 {
        return 0..0;
    }
    bin(d_near)..(bin(d_far) + 1).min(sali_imagine::DIST_BINS)
}

/// The camera's height above the floor seen in the real panorama's bottom row (depth × cos of the ray's angle
/// from straight down); 1.5 m when the row has no return.
fn camera_height(real: &Panorama) -> f64 {
    let size = PanoSize::new(real.height).expect("the report's panoramas have a valid size");
    let v = real.height - 1;
    let down = (std::f64::consts::PI - size.row_polar(v)).cos();
    let mut hs: Vec<f64> = (0..2 * real.height)
        .map(|u| f64::from(real.depth_m[v * 2 * real.height + u]) * down)
        .filter(|h| *h > 0.0 && *h < 10.0)
        .collect();
    hs.sort_by(f64::total_cmp);
    hs.get(hs.len() / 2).copied().unwrap_or(1.5)
}

/// The imagined RGB with the NMS'd heatmap painted on the floor (each kept cell's footprint, brighter = more
/// probable) and a vertical tick at each waypoint's heading.
fn waypoint_panel(e: &QualityExample) -> Panel {
    let mut panel = Panel::rgb(&e.imagined);
    let size = PanoSize::new(e.imagined.height).expect("valid size");
    let cam = camera_height(&e.real);
    let peak = e.heatmap_nms.iter().copied().fold(0.0, f64::max).max(1e-12);
    let columns: Vec<Vec<usize>> = (0..panel.w).map(|u| column_bins(size, u)).collect();
    for v in 0..panel.h {
        let js = row_bins(size, v, cam);
        for (u, bins) in columns.iter().enumerate() {
            let p = bins
                .iter()
                .flat_map(|&i| js.clone().map(move |j| i * sali_imagine::DIST_BINS + j))
                .map(|k| e.heatmap_nms[k])
                .fold(0.0, f64::max);
            if p > 0.0 {
                let px = &mut panel.px[v * panel.w + u];
                *px = blend(*px, [255, 40, 200], 0.6 + 0.4 * p / peak);
            }
        }
    }
    // A tick above the horizon at each waypoint's heading.
    for w in &e.waypoints {
        let bin = (w.heading_rad / BIN_RAD).round() as usize % sali_imagine::ANGLE_BINS;
        for (u, bins) in columns.iter().enumerate() {
            if bins.contains(&bin) {
                for v in 0..panel.h / 2 {
                    panel.px[v * panel.w + u] = [255, 40, 200];
                }
            }
        }
    }
    panel
}

/// The softmax heatmap unrolled under the panorama: columns by heading (aligned with the panels above), rows by
/// distance bin (0.25 m at the top, 3 m at the bottom), NMS picks in magenta.
fn heatmap_panel(e: &QualityExample) -> Panel {
    let size = PanoSize::new(e.imagined.height).expect("valid size");
    let (w, rows) = (size.width(), sali_imagine::DIST_BINS);
    let peak = e.heatmap.iter().copied().fold(0.0, f64::max).max(1e-12);
    let mut px = Vec::with_capacity(w * rows);
    let columns: Vec<Vec<usize>> = (0..w).map(|u| column_bins(size, u)).collect();
    for j in 0..rows {
        for bins in &columns {
            let cells = || bins.iter().map(|&i| i * sali_imagine::DIST_BINS + j);
            px.push(if cells().any(|k| e.heatmap_nms[k] > 0.0) {
                [255, 40, 200]
            } else {
                let t = (cells().map(|k| e.heatmap[k]).fold(0.0, f64::max) / peak).sqrt();
                hsv(0.66 - 0.5 * t, 0.9, 0.15 + 0.85 * t)
            });
        }
    }
    Panel { w, h: rows, px }
}

fn fmt_metric(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "NA".into(), |v| format!("{v:.digits$}"))
}

/// One example's picture: imagined | real for RGB, semantics and depth, then the waypoints over the imagined RGB |
/// the projection baseline (holes darkened), then the unrolled heatmap; labels and metrics written on it.
pub(crate) fn picture(e: &QualityExample) -> RgbImage {
    let (h, w) = (e.imagined.height as u32, 2 * e.imagined.height as u32);
    let scale = (512 / w).max(1);
    let (pw, ph) = (w * scale, h * scale);
    let gap = 6;
    let label = LINE_H + 4;
    let header = 3 * LINE_H + 8;
    let heat_rows = sali_imagine::DIST_BINS as u32 * scale.max(2);
    let width = 2 * pw + 3 * gap;
    let height = header + 4 * (label + ph) + label + heat_rows + gap;
    let mut img = RgbImage::from_pixel(width, height, Rgb([24, 24, 28]));
    let white = Rgb([235, 235, 235]);
    let m = &e.metrics;
    text(&mut img, gap, 4, &format!("SAMPLE {} STEP {}  {} PATH {}", e.sample, e.step, e.scan, e.path_id), white);
    text(
        &mut img,
        gap,
        4 + LINE_H,
        &format!(
            "PSNR {} DB  PEARSON {}  SEM ACC {}  DEPTH MAE {} M",
            fmt_metric(m.psnr, 2),
            fmt_metric(m.pearson, 3),
            fmt_metric(m.sem_acc, 3),
            fmt_metric(m.depth_mae_m, 2)
        ),
        Rgb([255, 220, 120]),
    );
    let hole_pct = 100.0 * e.holes.iter().filter(|&&x| x).count() as f64 / e.holes.len().max(1) as f64;
    text(
        &mut img,
        gap,
        4 + 2 * LINE_H,
        &format!(
            "HOLES {hole_pct:.0}%: PSNR {} DB  SEM ACC {}  DEPTH MAE {} M",
            fmt_metric(m.hole_psnr, 2),
            fmt_metric(m.hole_sem_acc, 3),
            fmt_metric(m.hole_depth_mae_m, 2)
        ),
        Rgb([255, 220, 120]),
    );
    let mut projection = Panel::rgb(&e.projection);
    for (px, &hole) in projection.px.iter_mut().zip(&e.holes) {
        if hole {
            *px = blend(*px, [0, 0, 90], 0.6);
        }
    }
    let rows: [(&str, Panel, &str, Panel); 4] = [
        ("IMAGINED RGB", Panel::rgb(&e.imagined), "REAL RGB", Panel::rgb(&e.real)),
        ("IMAGINED SEMANTICS", Panel::semantics(&e.imagined), "REAL SEMANTICS", Panel::semantics(&e.real)),
        ("IMAGINED DEPTH", Panel::depth(&e.imagined), "REAL DEPTH", Panel::depth(&e.real)),
        ("IMAGINED + WAYPOINTS AFTER NMS", waypoint_panel(e), "PROJECTION BASELINE (HOLES BLUE)", projection),
    ];
    let mut y = header;
    for (left_label, left, right_label, right) in rows {
        text(&mut img, gap, y + 2, left_label, white);
        text(&mut img, 2 * gap + pw, y + 2, right_label, white);
        y += label;
        left.draw(&mut img, gap, y, scale);
        right.draw(&mut img, 2 * gap + pw, y, scale);
        y += ph;
    }
    text(&mut img, gap, y + 2, "WAYPOINT HEATMAP (0.25 M TOP - 3 M BOTTOM) NMS PICKS MAGENTA", white);
    y += label;
    let heat = heatmap_panel(e);
    let row_scale = heat_rows / heat.h as u32;
    for (j, row) in heat.px.chunks(heat.w).enumerate() {
        for (u, c) in row.iter().enumerate() {
            for dy in 0..row_scale {
                for dx in 0..scale {
                    img.put_pixel(gap + u as u32 * scale + dx, y + j as u32 * row_scale + dy, Rgb(*c));
                }
            }
        }
    }
    img
}

fn write_pictures(dir: &Path, report: &QualityReport) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut captions = String::new();
    for e in &report.examples {
        let name = format!(
            "sample{:03}_step{}_psnr{}_pearson{}.png",
            e.sample,
            e.step,
            fmt_metric(e.metrics.psnr, 1),
            fmt_metric(e.metrics.pearson, 2)
        );
        let mut bytes = Vec::new();
        picture(e)
            .write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
            .with_context(|| format!("encoding {name}"))?;
        crate::output::write(&dir.join(&name), &bytes)?;
        let wps: Vec<String> = e
            .waypoints
            .iter()
            .map(|w| format!("{:.0}° {:.2} m (p {:.3})", w.heading_rad.to_degrees(), w.distance_m, w.prob))
            .collect();
        let _ = writeln!(
            captions,
            "{name}: scan {} path {} from {} to {} (step {}); PSNR {} dB, Pearson {}, sem acc {}, mIoU {}, depth MAE \
             {} m; holes: PSNR {} dB, sem acc {}, depth MAE {} m; waypoints on the imagined panorama: {}",
            e.scan,
            e.path_id,
            e.viewpoints[0],
            e.viewpoints[1],
            e.step,
            fmt_metric(e.metrics.psnr, 2),
            fmt_metric(e.metrics.pearson, 3),
            fmt_metric(e.metrics.sem_acc, 3),
            fmt_metric(e.metrics.sem_miou, 3),
            fmt_metric(e.metrics.depth_mae_m, 3),
            fmt_metric(e.metrics.hole_psnr, 2),
            fmt_metric(e.metrics.hole_sem_acc, 3),
            fmt_metric(e.metrics.hole_depth_mae_m, 3),
            wps.join(", ")
        );
    }
    crate::output::write(&dir.join("captions.txt"), captions.as_bytes())
}

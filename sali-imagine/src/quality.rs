//! Quality of imagined panoramas (paper Fig. 6) and of predicted waypoints (CWP's metrics), over all pixels or
//! over a mask such as the holes no history point reached. Plain Rust over slices.

use crate::error::{ImagineError, Result};

/// Which pixels a metric reads.
#[derive(Debug, Clone, Copy)]
pub enum Region<'a> {
    All,
    /// Pixels where the mask is true (one entry per pixel).
    Mask(&'a [bool]),
}

/// The holes: pixels no history point reached (`!valid`).
pub fn holes(valid: &[bool]) -> Vec<bool> {
    valid.iter().map(|v| !v).collect()
}

fn pixels(region: Region, n: usize, what: &'static str) -> Result<Vec<usize>> {
    let idx: Vec<usize> = match region {
        Region::All => (0..n).collect(),
        Region::Mask(m) => {
            if m.len() != n {
                return Err(ImagineError::LengthMismatch { what, left: m.len(), right: n });
            }
            (0..n).filter(|&i| m[i]).collect()
        }
    };
    if idx.is_empty() {
        return Err(ImagineError::Empty { what, over: "region" });
    }
    Ok(idx)
}

fn same_len(what: &'static str, a: usize, b: usize) -> Result<()> {
    if a != b {
        return Err(ImagineError::LengthMismatch { what, left: a, right: b });
    }
    Ok(())
}

fn finite(what: &'static str, xs: &[f32]) -> Result<()> {
    match xs.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(ImagineError::BadValue { what, index: i, value: xs[i] as f64 }),
        None => Ok(()),
    }
}

/// The projection baseline's hole filling: every invalid pixel takes the values of its nearest valid pixel on
/// the panorama grid (width wraps, height does not). Nearest is found by propagating source pixels through
/// 8-neighbours and keeping the Euclidean-closest source seen (vector propagation; exact except in rare
/// diagonal ties); ties go to the earlier source in row-major order. `values` has `channels` values per pixel.
/// All pixels invalid is [`ImagineError::Empty`].
pub fn fill_holes_nearest<T: Copy>(values: &[T], valid: &[bool], height: usize, channels: usize) -> Result<Vec<T>> {
    let w = 2 * height;
    let n = height * w;
    same_len("fill holes valid", valid.len(), n)?;
    same_len("fill holes values", values.len(), n * channels)?;
    let dist2 = |a: usize, b: usize| -> i64 {
        let (ay, ax, by, bx) = ((a / w) as i64, (a % w) as i64, (b / w) as i64, (b % w) as i64);
        let dx = (ax - bx).abs();
        let dx = dx.min(w as i64 - dx);
        (ay - by).pow(2) + dx * dx
    };
    let mut source: Vec<Option<usize>> = (0..n).map(|i| valid[i].then_some(i)).collect();
    let mut queue: std::collections::VecDeque<usize> = (0..n).filter(|&i| valid[i]).collect();
    if queue.is_empty() {
        return Err(ImagineError::Empty { what: "fill holes", over: "valid pixels" });
    }
    while let Some(p) = queue.pop_front() {
        let s = source[p].expect("queued pixels have a source");
        let (py, px) = ((p / w) as i64, (p % w) as i64);
        for (dy, dx) in [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)] {
            let y = py + dy;
            if y < 0 || y >= height as i64 {
                continue;
            }
            let q = y as usize * w + (px + dx).rem_euclid(w as i64) as usize;
            let better = match source[q] {
                None => true,
                Some(t) => {
                    let (ds, dt) = (dist2(q, s), dist2(q, t));
                    ds < dt || (ds == dt && s < t)
                }
            };
            if better && !valid[q] {
                source[q] = Some(s);
                queue.push_back(q);
            }
        }
    }
    let mut out = values.to_vec();
    for (i, s) in source.iter().enumerate() {
        let s = s.expect("the grid is connected");
        for c in 0..channels {
            out[i * channels + c] = values[s * channels + c];
        }
    }
    Ok(out)
}

/// PSNR in dB of images with values in [0, `peak`], channel-interleaved (`channels` values per pixel; the
/// region is per pixel). Identical images give `f64::INFINITY`.
pub fn psnr(pred: &[f32], target: &[f32], channels: usize, peak: f64, region: Region) -> Result<f64> {
    same_len("psnr", pred.len(), target.len())?;
    finite("psnr prediction", pred)?;
    finite("psnr target", target)?;
    if channels == 0 || !pred.len().is_multiple_of(channels) {
        return Err(ImagineError::LengthMismatch { what: "psnr channels", left: pred.len(), right: channels });
    }
    let idx = pixels(region, pred.len() / channels, "psnr")?;
    let mut se = 0.0;
    for &i in &idx {
        for c in 0..channels {
            let d = (pred[i * channels + c] - target[i * channels + c]) as f64;
            se += d * d;
        }
    }
    let mse = se / (idx.len() * channels) as f64;
    Ok(if mse == 0.0 { f64::INFINITY } else { 10.0 * (peak * peak / mse).log10() })
}

/// Pearson correlation of two images over all values of the region's pixels (`channels` per pixel).
/// A constant image (zero variance) is [`ImagineError::Undefined`].
pub fn pearson(pred: &[f32], target: &[f32], channels: usize, region: Region) -> Result<f64> {
    same_len("pearson", pred.len(), target.len())?;
    finite("pearson prediction", pred)?;
    finite("pearson target", target)?;
    if channels == 0 || !pred.len().is_multiple_of(channels) {
        return Err(ImagineError::LengthMismatch { what: "pearson channels", left: pred.len(), right: channels });
    }
    let idx = pixels(region, pred.len() / channels, "pearson")?;
    let vals = || idx.iter().flat_map(move |&i| (0..channels).map(move |c| i * channels + c));
    let n = (idx.len() * channels) as f64;
    let (mx, my) = vals().fold((0.0, 0.0), |(a, b), j| (a + pred[j] as f64, b + target[j] as f64));
    let (mx, my) = (mx / n, my / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for j in vals() {
        let (dx, dy) = (pred[j] as f64 - mx, target[j] as f64 - my);
        sxy += dx * dy;
        sxx += dx * dx;
        syy += dy * dy;
    }
    if sxx == 0.0 || syy == 0.0 {
        return Err(ImagineError::Undefined { what: "pearson", reason: "an image is constant over the region" });
    }
    Ok(sxy / (sxx * syy).sqrt())
}

/// Fraction of region pixels whose class matches.
pub fn semantic_accuracy(pred: &[u8], target: &[u8], region: Region) -> Result<f64> {
    same_len("semantic accuracy", pred.len(), target.len())?;
    let idx = pixels(region, pred.len(), "semantic accuracy")?;
    Ok(idx.iter().filter(|&&i| pred[i] == target[i]).count() as f64 / idx.len() as f64)
}

/// Mean intersection-over-union over the classes that occur (in prediction or target) in the region,
/// skipping `ignore` (e.g. void, 0) in both. Pixels whose target is `ignore` are left out.
pub fn mean_iou(pred: &[u8], target: &[u8], region: Region, ignore: Option<u8>) -> Result<f64> {
    same_len("mean iou", pred.len(), target.len())?;
    let idx = pixels(region, pred.len(), "mean iou")?;
    let mut inter = [0u64; 256];
    let mut union = [0u64; 256];
    for &i in &idx {
        let (p, t) = (pred[i], target[i]);
        if Some(t) == ignore {
            continue;
        }
        if p == t {
            inter[p as usize] += 1;
            union[p as usize] += 1;
        } else {
            union[t as usize] += 1;
            if Some(p) != ignore {
                union[p as usize] += 1;
            }
        }
    }
    let ious: Vec<f64> = (0..256).filter(|&c| union[c] > 0).map(|c| inter[c] as f64 / union[c] as f64).collect();
    if ious.is_empty() {
        return Err(ImagineError::Empty { what: "mean iou", over: "classes (every target pixel is ignored)" });
    }
    Ok(ious.iter().sum::<f64>() / ious.len() as f64)
}

/// Mean absolute depth error in metres over region pixels whose target has a return (0 < d < 10 m).
pub fn depth_mae(pred_m: &[f32], target_m: &[f32], region: Region) -> Result<f64> {
    same_len("depth mae", pred_m.len(), target_m.len())?;
    finite("depth mae prediction", pred_m)?;
    finite("depth mae target", target_m)?;
    let idx = pixels(region, pred_m.len(), "depth mae")?;
    let valid: Vec<usize> = idx.into_iter().filter(|&i| target_m[i] > 0.0 && target_m[i] < 10.0).collect();
    if valid.is_empty() {
        return Err(ImagineError::Empty { what: "depth mae", over: "region with target returns" });
    }
    Ok(valid.iter().map(|&i| (pred_m[i] - target_m[i]).abs() as f64).sum::<f64>() / valid.len() as f64)
}

/// CWP's per-node waypoint metrics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaypointScores {
    /// Signed `#pred − #gt` (CWP's `avg_num_delta` averages this signed value).
    pub count_diff: f64,
    /// `½ (mean_pred min_gt + mean_gt min_pred)`, metres.
    pub chamfer_m: f64,
    /// Max of the two directed maxima, metres.
    pub hausdorff_m: f64,
}

/// Metrics of predicted against ground-truth waypoints, each (heading rad clockwise, distance m) relative to
/// the same pose. Points are placed at `d·(sin θ, cos θ)` (the Matterport frame; CWP's `eval.py` mirrors x,
/// which changes no distance between two sets mirrored alike). Empty sets are [`ImagineError::Empty`].
pub fn waypoint_scores(pred: &[(f64, f64)], gt: &[(f64, f64)]) -> Result<WaypointScores> {
    if pred.is_empty() {
        return Err(ImagineError::Empty { what: "waypoint scores", over: "predictions" });
    }
    if gt.is_empty() {
        return Err(ImagineError::Empty { what: "waypoint scores", over: "ground truth" });
    }
    let xy = |&(h, d): &(f64, f64)| (d * h.sin(), d * h.cos());
    let (p, g): (Vec<_>, Vec<_>) = (pred.iter().map(xy).collect(), gt.iter().map(xy).collect());
    let dist = |a: (f64, f64), b: (f64, f64)| ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt();
    let directed = |from: &[(f64, f64)], to: &[(f64, f64)]| -> Vec<f64> {
        from.iter().map(|&a| to.iter().map(|&b| dist(a, b)).fold(f64::INFINITY, f64::min)).collect()
    };
    let (pg, gp) = (directed(&p, &g), directed(&g, &p));
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let max = |v: &[f64]| v.iter().cloned().fold(0.0, f64::max);
    Ok(WaypointScores {
        count_diff: pred.len() as f64 - gt.len() as f64,
        chamfer_m: 0.5 * (mean(&pg) + mean(&gp)),
        hausdorff_m: max(&pg).max(max(&gp)),
    })
}

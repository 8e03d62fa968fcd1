//! Feature extraction: a trained view encoder over every viewpoint of a world → one feature file.
//!
//! It lives beside the training data because it is the same pipeline (views resampled from rendered panoramas,
//! the same encoder input); the policy and the agent only read the file (`sali_policy::FeatureFile`).

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::Device;
use rayon::prelude::*;
use sali_env::{Frame, ViewCamera, ViewConfig, view_angles};
use sali_eval::{BBoxObject, BBoxesFile};
use sali_policy::{FeatureWriter, ObjectRecord};
use sali_policy::{PixelBox, ViewEncoderPretraining, ViewPixels, views_tensor};

use crate::error::{Result, TrainError, io_err};
use crate::view_data::{ViewDataConfig, WorldViews};
use crate::view_training::progress_bar;

/// How features are computed.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureConfig {
    /// The views (the encoder's training data settings).
    pub data: ViewDataConfig,
    /// Object crops are cut from the object's view rendered at this size (a quarter of Matterport's 640 × 480).
    pub crop_view: ViewConfig,
    /// Viewpoints rendered and encoded together.
    pub chunk: usize,
}

impl FeatureConfig {
    /// Views as in training, crops from 160 × 120 views.
    pub fn new(data: ViewDataConfig) -> Self {
        Self { data, crop_view: ViewConfig::default(), chunk: 16 }
    }
}

/// Counts and timing of an extraction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureStats {
    /// Viewpoints written.
    pub viewpoints: usize,
    /// Objects written.
    pub objects: usize,
    /// Wall-clock seconds.
    pub seconds: f64,
}

fn pix(f: &Frame) -> ViewPixels<'_> {
    ViewPixels { height: f.height, width: f.width, rgb: &f.rgb, depth: &f.depth }
}

/// Matterport frame size that `BBoxes.json` boxes are given in.
const FRAME: [f64; 2] = [640.0, 480.0];

/// The REVERIE objects of one viewpoint to crop: id, the view with its largest box, that box.
fn object_crops(objects: &BTreeMap<String, BBoxObject>) -> Vec<(String, usize, [i64; 4])> {
    objects
        .iter()
        .filter_map(|(id, o)| {
            let best =
                o.visible_pos.iter().zip(&o.bbox2d).max_by_key(|(_, b)| (b[2] * b[3], std::cmp::Reverse(b[0])))?;
            Some((id.clone(), *best.0 as usize, *best.1))
        })
        .collect()
}

/// Heading and elevation (radians, world frame) of the ray through a point of a discrete view given in
/// 640 × 480 pixels.
fn box_direction(view: usize, x: f64, y: f64) -> [f32; 2] {
    let (heading, elevation) = view_angles(view);
    let cam = ViewCamera::new(heading, elevation, &ViewConfig { width: 640, height: 480, vfov_degrees: 60.0 });
    let a = (x - FRAME[0] / 2.0) / cam.focal;
    let b = (y - FRAME[1] / 2.0) / cam.focal;
    let d: [f64; 3] = std::array::from_fn(|k| cam.forward[k] + a * cam.right[k] - b * cam.up[k]);
    let h = d[0].atan2(d[1]).rem_euclid(std::f64::consts::TAU);
    let e = d[2].atan2(d[0].hypot(d[1]));
    [h as f32, e as f32]
}

/// Run `model` (an inference or trained encoder) over every viewpoint of `world`: the 36 views resampled from
/// the panorama, their semantic histograms, and each REVERIE object of `bboxes` cropped from the view where its
/// box is largest. Returns the filled writer (call [`FeatureWriter::write`]) and counts.
pub fn extract_features(
    world: &WorldViews,
    bboxes: Option<&BBoxesFile>,
    model: &ViewEncoderPretraining,
    cfg: &FeatureConfig,
    progress: bool,
) -> Result<(FeatureWriter, FeatureStats)> {
    let start = std::time::Instant::now();
    let enc = model.encoder.config().clone();
    if cfg.data.view_size != [enc.width, enc.height] {
        return Err(TrainError::Config(format!(
            "views of {:?} for an encoder of {}x{}",
            cfg.data.view_size, enc.width, enc.height
        )));
    }
    let scans: Vec<&str> = world.data().scans().collect();
    let viewpoints = world.viewpoints(&scans)?;
    let mut writer = FeatureWriter::new(enc.feature_size, sali_env::semantics::NUM_CLASSES);
    let bar = progress_bar(viewpoints.len(), progress);
    let d = enc.feature_size;
    let mut objects_written = 0;
    for chunk in viewpoints.chunks(cfg.chunk.max(1)) {
        // Render in parallel: the 36 views, and for objects the views their crops come from.
        type Rendered = (Vec<Frame>, Vec<(String, usize, [i64; 4])>, BTreeMap<usize, Frame>);
        let rendered: Vec<Rendered> = chunk
            .par_iter()
            .map(|(scan, vp)| {
                let views = world.views(scan, vp, &cfg.data)?;
                let crops = bboxes.and_then(|b| b.get(&format!("{scan}_{vp}"))).map(object_crops).unwrap_or_default();
                let position = world.data().position(scan, vp)?;
                let scene = world.data().scene(scan)?;
                let mut crop_views = BTreeMap::new();
                for (_, view, _) in &crops {
                    if !crop_views.contains_key(view) {
                        let (h, e) = view_angles(*view);
                        crop_views.insert(*view, scene.render_view(position, h, e, &cfg.crop_view)?);
                    }
                }
                Ok((views, crops, crop_views))
            })
            .collect::<Result<_>>()?;
        let mut inputs: Vec<(ViewPixels<'_>, Option<PixelBox>)> = Vec::new();
        for (views, crops, crop_views) in &rendered {
            inputs.extend(views.iter().map(|v| (pix(v), None)));
            let (sx, sy) = (cfg.crop_view.width as f64 / FRAME[0], cfg.crop_view.height as f64 / FRAME[1]);
            for (id, view, [x, y, w, h]) in crops {
                let frame = crop_views.get(view).ok_or_else(|| TrainError::Config(format!("object {id}: no view")))?;
                let b = [*x as f64 * sx, *y as f64 * sy, (x + w) as f64 * sx, (y + h) as f64 * sy];
                let b = [b[0], b[1], b[2].max(b[0] + 1.0), b[3].max(b[1] + 1.0)];
                inputs.push((pix(frame), Some(b)));
            }
        }
        let features: Vec<f32> =
            model.encoder.forward(&views_tensor(&inputs, &enc, &Device::Cpu)?)?.flatten_all()?.to_vec1()?;
        let mut row = 0;
        for ((scan, vp), (views, crops, _)) in chunk.iter().zip(&rendered) {
            let view_fts = &features[row * d..(row + 36) * d];
            row += 36;
            let semantics: Vec<f32> = views.iter().flat_map(WorldViews::semantic_histogram).collect();
            let objects: Vec<ObjectRecord> = crops
                .iter()
                .enumerate()
                .map(|(k, (id, view, [x, y, w, h]))| ObjectRecord {
                    id: id.clone(),
                    feature: features[(row + k) * d..(row + k + 1) * d].to_vec(),
                    direction: box_direction(*view, *x as f64 + *w as f64 / 2.0, *y as f64 + *h as f64 / 2.0),
                    size: [*w as f32, *h as f32],
                })
                .collect();
            row += crops.len();
            objects_written += objects.len();
            writer.push(scan, vp, view_fts, &semantics, &objects)?;
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let stats =
        FeatureStats { viewpoints: viewpoints.len(), objects: objects_written, seconds: start.elapsed().as_secs_f64() };
    Ok((writer, stats))
}

/// Read a world's `reverie/BBoxes.json`, if it has one.
pub fn read_bboxes(world_dir: &Path) -> Result<Option<BBoxesFile>> {
    let path = world_dir.join("reverie").join("BBoxes.json");
    if !path.is_file() {
        return Ok(None);
    }
    let bytes = std::fs::read(&path).map_err(|e| io_err(&path, e))?;
    serde_json::from_slice(&bytes).map(Some).map_err(|e| TrainError::Json { path, message: e.to_string() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_centre_directions_follow_the_view_geometry() {
        // The frame centre of view 13 looks at heading 30°, elevation 0; of view 26, heading 60°, elevation +30°.
        let [h, e] = box_direction(13, 320.0, 240.0);
        assert!((h - 30f32.to_radians()).abs() < 1e-6 && e.abs() < 1e-6, "{h} {e}");
        let [h, e] = box_direction(26, 320.0, 240.0);
        assert!((h - 60f32.to_radians()).abs() < 1e-6 && (e - 30f32.to_radians()).abs() < 1e-6, "{h} {e}");
        // The right edge of a horizon view is half the horizontal field of view to the right.
        let half = (4.0f64 / 3.0 * 30f64.to_radians().tan()).atan() as f32;
        let [h, e] = box_direction(12, 640.0, 240.0);
        assert!((h - half).abs() < 1e-5 && e.abs() < 1e-6, "{h} {e}");
        // The top edge of a horizon view is 30° up.
        let [_, e] = box_direction(12, 320.0, 0.0);
        assert!((e - 30f32.to_radians()).abs() < 1e-5, "{e}");
    }

    #[test]
    fn objects_are_cropped_from_their_largest_box() {
        let objects = BTreeMap::from([(
            "5".to_string(),
            BBoxObject {
                name: "bed".into(),
                visible_pos: vec![3, 4, 15],
                bbox2d: vec![[0, 0, 10, 10], [5, 5, 100, 50], [0, 0, 20, 20]],
            },
        )]);
        assert_eq!(object_crops(&objects), vec![("5".to_string(), 4, [5, 5, 100, 50])]);
    }
}

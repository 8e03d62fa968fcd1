//! Where the loop's view features come from: [`FeatureSource`] per (scan, viewpoint), and
//! [`SemanticHistogramFeatures`], an oracle-style baseline source computed from the world's own renderer.
//!
//! [`FileFeatures`] serves a feature file of the learned view encoder (`cargo xtask features`, read by
//! `sali-policy`'s memory-mapped [`FeatureFile`]); the loop checks every answer's shape
//! ([`ViewpointFeatures::validate`]), so a source of the wrong width is a typed error, not garbage.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sali_env::{Frame, NUM_VIEWS, ViewConfig, WorldData, view_angles};
use sali_eval::BBoxesFile;
use sali_policy::FeatureFile;

use crate::error::{AgentError, Result};

/// One REVERIE object seen from a viewpoint.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectFeature {
    /// The object id (`BBoxes.json` key; the submission's `predObjId`).
    pub obj_id: String,
    /// `[D]` feature.
    pub feature: Vec<f32>,
    /// Absolute heading of the object's centre, radians (from +y, turning right).
    pub heading: f64,
    /// Absolute elevation of the object's centre, radians.
    pub elevation: f64,
    /// DUET's `obj_box_fts`: `[h / 480, w / 640, h·w / (480·640)]` for a box of `w × h` pixels in the 640 × 480 view
    /// (height first, as DUET's `get_object_feature` writes it).
    pub box_fts: [f32; 3],
}

/// The features of one viewpoint: the 36 discrete views (index `12·e + h`) and the visible objects.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewpointFeatures {
    /// Feature width `D`.
    pub dim: usize,
    /// `[36, D]` row-major.
    pub views: Vec<f32>,
    /// Objects visible from here (REVERIE; empty for R2R sources).
    pub objects: Vec<ObjectFeature>,
}

impl ViewpointFeatures {
    /// Row `view` of the view features.
    pub fn view(&self, view: usize) -> &[f32] {
        &self.views[view * self.dim..(view + 1) * self.dim]
    }

    /// Checks the width against `dim`, the 36 rows, every object's width, and finiteness.
    pub fn validate(&self, scan: &str, viewpoint: &str, dim: usize) -> Result<()> {
        let shape = |what: String, expected: usize, got: usize| AgentError::FeatureShape {
            scan: scan.into(),
            viewpoint: viewpoint.into(),
            what,
            expected,
            got,
        };
        if self.dim != dim {
            return Err(shape("feature width".into(), dim, self.dim));
        }
        if self.views.len() != NUM_VIEWS * dim {
            return Err(shape("views".into(), NUM_VIEWS * dim, self.views.len()));
        }
        let item = || format!("{scan}/{viewpoint}");
        if self.views.iter().any(|v| !v.is_finite()) {
            return Err(AgentError::NonFinite { what: "view feature", item: item() });
        }
        for o in &self.objects {
            if o.feature.len() != dim {
                return Err(shape(format!("object {}", o.obj_id), dim, o.feature.len()));
            }
            let finite = o.feature.iter().all(|v| v.is_finite())
                && o.heading.is_finite()
                && o.elevation.is_finite()
                && o.box_fts.iter().all(|v| v.is_finite());
            if !finite {
                return Err(AgentError::NonFinite { what: "object feature", item: format!("{} {}", item(), o.obj_id) });
            }
        }
        Ok(())
    }
}

/// View (and object) features per (scan, viewpoint), as DUET's HDF5 feature files give them.
pub trait FeatureSource: Send + Sync {
    /// Feature width `D` (the policy's `image_feat_size`).
    fn dim(&self) -> usize;
    /// The features of a viewpoint; an unknown scan or viewpoint is [`AgentError::UnknownScan`] /
    /// [`AgentError::UnknownViewpoint`].
    fn features(&self, scan: &str, viewpoint: &str) -> Result<Arc<ViewpointFeatures>>;
}

/// Settings of [`SemanticHistogramFeatures`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HistogramConfig {
    /// Output width `D`; the raw [`HISTOGRAM_RAW_DIM`] values are zero-padded when `D` is at least that, and
    /// otherwise mapped through a seeded Gaussian projection.
    pub dim: usize,
    /// Resolution of the rendered views (small: only class fractions and depth statistics are kept).
    pub view: ViewConfig,
    /// Seed of the projection (used only when `dim < HISTOGRAM_RAW_DIM`).
    pub seed: u64,
    /// At most this many objects per viewpoint (DUET's `max_objects` is 20), in object-id order.
    pub max_objects: usize,
}

impl Default for HistogramConfig {
    fn default() -> Self {
        Self { dim: 64, view: ViewConfig { width: 32, height: 24, vfov_degrees: 60.0 }, seed: 0, max_objects: 20 }
    }
}

/// Number of mpcat40 classes in the histogram (ids 0..=40).
const CLASSES: usize = 41;

/// Raw width of a histogram feature: 41 class fractions + 5 depth statistics.
pub const HISTOGRAM_RAW_DIM: usize = CLASSES + 5;

/// An **oracle-style baseline** feature source, not the learned encoder: each of the 36 views is rendered with
/// `sali-env` and described by the fraction of its pixels of each mpcat40 class and five depth statistics (mean,
/// standard deviation, minimum and maximum of the returns over 10 m, fraction of pixels with no return). REVERIE
/// objects (from `BBoxes.json`) get the same description of their box in the view where the box is largest.
///
/// It reads ground-truth semantics, which a real agent never sees, so it is an upper-bound style input for tests,
/// examples and debugging the loop; it is deterministic (rendering is a pure function of the pose) and cached.
#[derive(Debug)]
pub struct SemanticHistogramFeatures {
    data: Arc<WorldData>,
    bboxes: Option<BBoxesFile>,
    config: HistogramConfig,
    /// `[raw, dim]` when projecting.
    projection: Option<Vec<f32>>,
    cache: Cache,
}

impl SemanticHistogramFeatures {
    /// A source over a world's scenes, with REVERIE objects when `bboxes` is given.
    pub fn new(data: Arc<WorldData>, bboxes: Option<BBoxesFile>, config: HistogramConfig) -> Result<Self> {
        if config.dim == 0 || config.view.width == 0 || config.view.height == 0 {
            return Err(AgentError::Config(format!(
                "histogram features: dim {} and view size must be > 0",
                config.dim
            )));
        }
        let projection = (config.dim < HISTOGRAM_RAW_DIM).then(|| {
            use rand::RngExt;
            let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
            let scale = 1.0 / (HISTOGRAM_RAW_DIM as f32).sqrt();
            (0..HISTOGRAM_RAW_DIM * config.dim)
                .map(|_| {
                    // Box–Muller: a Gaussian from two uniforms.
                    let (u, v): (f32, f32) = (rng.random_range(f32::EPSILON..1.0), rng.random_range(0.0..1.0));
                    (-2.0 * u.ln()).sqrt() * (std::f32::consts::TAU * v).cos() * scale
                })
                .collect()
        });
        Ok(Self { data, bboxes, config, projection, cache: Cache::default() })
    }

    fn compute(&self, scan: &str, viewpoint: &str) -> Result<ViewpointFeatures> {
        let unknown_vp =
            || AgentError::UnknownViewpoint { instr_id: String::new(), scan: scan.into(), viewpoint: viewpoint.into() };
        let graph = self
            .data
            .scan(scan)
            .map_err(|_| AgentError::UnknownScan { instr_id: String::new(), scan: scan.into() })?
            .graph();
        graph.index_of(viewpoint).ok_or_else(unknown_vp)?;
        let frames = self.data.views(scan, viewpoint, &self.config.view)?;
        let mut views = Vec::with_capacity(NUM_VIEWS * self.config.dim);
        for f in &frames {
            views.extend(self.project(&describe(f, 0, 0, f.width, f.height)));
        }
        let mut objects = Vec::new();
        if let Some(boxes) = self.bboxes.as_ref().and_then(|b| b.get(&format!("{scan}_{viewpoint}"))) {
            for (obj_id, obj) in boxes.iter().take(self.config.max_objects) {
                let best = obj.visible_pos.iter().zip(&obj.bbox2d).max_by_key(|(_, b)| b[2].max(0) * b[3].max(0));
                let Some((&pos, &[x, y, w, h])) = best else { continue };
                let Some(frame) = frames.get(pos as usize) else { continue };
                let (sx, sy) = (frame.width as f64 / 640.0, frame.height as f64 / 480.0);
                let x0 = ((x.max(0) as f64 * sx) as usize).min(frame.width - 1);
                let y0 = ((y.max(0) as f64 * sy) as usize).min(frame.height - 1);
                let x1 = (((x + w).max(0) as f64 * sx).ceil() as usize).clamp(x0 + 1, frame.width);
                let y1 = (((y + h).max(0) as f64 * sy).ceil() as usize).clamp(y0 + 1, frame.height);
                let (view_heading, view_elevation) = view_angles(pos as usize);
                // Pinhole offsets of the box centre from the view's axis (60° vertical field of view).
                let half_v = (self.config.view.vfov_degrees.to_radians() / 2.0).tan();
                let half_h = half_v * 640.0 / 480.0;
                let cx = (x as f64 + w as f64 / 2.0) / 640.0 * 2.0 - 1.0;
                let cy = 1.0 - (y as f64 + h as f64 / 2.0) / 480.0 * 2.0;
                objects.push(ObjectFeature {
                    obj_id: obj_id.clone(),
                    feature: self.project(&describe(frame, x0, y0, x1, y1)),
                    heading: view_heading + (cx * half_h).atan(),
                    elevation: view_elevation + (cy * half_v).atan(),
                    box_fts: box_fts(w as f32, h as f32),
                });
            }
        }
        Ok(ViewpointFeatures { dim: self.config.dim, views, objects })
    }

    fn project(&self, raw: &[f32; HISTOGRAM_RAW_DIM]) -> Vec<f32> {
        let dim = self.config.dim;
        match &self.projection {
            None => {
                let mut out = vec![0.0; dim];
                out[..HISTOGRAM_RAW_DIM].copy_from_slice(raw);
                out
            }
            Some(p) => (0..dim).map(|c| raw.iter().enumerate().map(|(r, v)| v * p[r * dim + c]).sum()).collect(),
        }
    }
}

/// Features computed (or decoded) once per (scan, viewpoint) and shared.
#[derive(Debug, Default)]
pub(crate) struct Cache(Mutex<HashMap<(String, String), Arc<ViewpointFeatures>>>);

impl Cache {
    pub(crate) fn get_or(
        &self,
        scan: &str,
        viewpoint: &str,
        compute: impl FnOnce() -> Result<ViewpointFeatures>,
    ) -> Result<Arc<ViewpointFeatures>> {
        let key = (scan.to_owned(), viewpoint.to_owned());
        if let Some(hit) = self.0.lock().ok().and_then(|c| c.get(&key).cloned()) {
            return Ok(hit);
        }
        let features = Arc::new(compute()?);
        if let Ok(mut c) = self.0.lock() {
            c.insert(key, features.clone());
        }
        Ok(features)
    }
}

/// DUET's `obj_box_fts` of a `w × h` box in the 640 × 480 view.
pub(crate) fn box_fts(w: f32, h: f32) -> [f32; 3] {
    [h / 480.0, w / 640.0, (h * w) / (480.0 * 640.0)]
}

/// The features of a feature file written by `cargo xtask features` (the learned view encoder), as the loop reads
/// them: views `[36, D]` and the REVERIE objects of each viewpoint (at most `max_objects`, in the file's order, as
/// DUET's `get_object_feature` keeps the first ones). Decoded rows are cached.
#[derive(Debug)]
pub struct FileFeatures {
    file: FeatureFile,
    max_objects: usize,
    cache: Cache,
}

impl FileFeatures {
    /// Serve `file`, keeping at most `max_objects` objects per viewpoint (DUET's `max_objects`: 20 for REVERIE).
    pub fn new(file: FeatureFile, max_objects: usize) -> Self {
        Self { file, max_objects, cache: Cache::default() }
    }

    /// The underlying file.
    pub fn file(&self) -> &FeatureFile {
        &self.file
    }

    fn read(&self, scan: &str, viewpoint: &str) -> Result<ViewpointFeatures> {
        if !self.file.contains(scan, viewpoint) {
            return Err(AgentError::UnknownViewpoint {
                instr_id: String::new(),
                scan: scan.into(),
                viewpoint: viewpoint.into(),
            });
        }
        let views: Vec<f32> = self.file.view_features(scan, viewpoint)?.flatten_all()?.to_vec1()?;
        let found = self.file.object_features(scan, viewpoint)?;
        let rows: Vec<Vec<f32>> =
            if found.is_empty() { Vec::new() } else { found.features.to_dtype(candle_core::DType::F32)?.to_vec2()? };
        let objects = found
            .ids
            .iter()
            .zip(rows)
            .zip(found.directions.iter().zip(&found.sizes))
            .take(self.max_objects)
            .map(|((id, feature), ([heading, elevation], [w, h]))| ObjectFeature {
                obj_id: id.clone(),
                feature,
                heading: f64::from(*heading),
                elevation: f64::from(*elevation),
                box_fts: box_fts(*w, *h),
            })
            .collect();
        Ok(ViewpointFeatures { dim: self.file.feature_size(), views, objects })
    }
}

impl FeatureSource for FileFeatures {
    fn dim(&self) -> usize {
        self.file.feature_size()
    }

    fn features(&self, scan: &str, viewpoint: &str) -> Result<Arc<ViewpointFeatures>> {
        self.cache.get_or(scan, viewpoint, || self.read(scan, viewpoint))
    }
}

/// Class fractions and depth statistics of the pixels `[x0, x1) × [y0, y1)` of a frame.
fn describe(frame: &Frame, x0: usize, y0: usize, x1: usize, y1: usize) -> [f32; HISTOGRAM_RAW_DIM] {
    let mut out = [0.0f32; HISTOGRAM_RAW_DIM];
    let (mut n, mut returns, mut sum, mut sum2) = (0usize, 0usize, 0.0f64, 0.0f64);
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for y in y0..y1 {
        for x in x0..x1 {
            let k = y * frame.width + x;
            out[usize::from(frame.semantic[k]).min(CLASSES - 1)] += 1.0;
            n += 1;
            let d = f64::from(frame.depth[k]);
            if d > 0.0 && d < 10.0 && d.is_finite() {
                let d = d / 10.0;
                returns += 1;
                sum += d;
                sum2 += d * d;
                lo = lo.min(d);
                hi = hi.max(d);
            }
        }
    }
    let n_f = n.max(1) as f32;
    out[..CLASSES].iter_mut().for_each(|v| *v /= n_f);
    if returns > 0 {
        let mean = sum / returns as f64;
        out[CLASSES] = mean as f32;
        out[CLASSES + 1] = (sum2 / returns as f64 - mean * mean).max(0.0).sqrt() as f32;
        out[CLASSES + 2] = lo as f32;
        out[CLASSES + 3] = hi as f32;
    }
    out[CLASSES + 4] = (n - returns) as f32 / n_f;
    out
}

impl FeatureSource for SemanticHistogramFeatures {
    fn dim(&self) -> usize {
        self.config.dim
    }

    fn features(&self, scan: &str, viewpoint: &str) -> Result<Arc<ViewpointFeatures>> {
        self.cache.get_or(scan, viewpoint, || self.compute(scan, viewpoint))
    }
}

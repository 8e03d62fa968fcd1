//! Quality of the trained imagination models on held-out houses (paper Fig. 6, DESIGN §4.5): along a split's R2R
//! paths, imagine one and two steps ahead from K = 2 real frames and score the panoramas against the ones rendered
//! there, beside the projection and copy baselines and the models without room refinement; score the waypoint model
//! against the graph's neighbours beside random directions.
//!
//! A sample is a position `t` on a path with `t ≥ 1` and `t + 2` on the path: history = the real panoramas at
//! `t − 1` and `t`; step 1 imagines at `t + 1`; step 2 imagines at `t + 2` from the same real frames plus the step-1
//! imagined frame as parent ([`ImaginationTree::imagine_chain`], the tree's recurrence). The holes of a target are
//! the pixels no real history point reaches, for every method alike. Per-target metrics are averaged over targets
//! where they are defined (a target without holes adds nothing to the hole metrics; a constant image has no Pearson).

use std::collections::BTreeMap;
use std::sync::Arc;

use candle_core::{Device, Tensor};
use nalgebra::Point3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use sali_env::{DataPath, Frame, PanoramaConfig, Pose, PosedFrame, Split, WorldData};
use sali_imagine::quality::{
    Region, depth_mae, fill_holes_nearest, mean_iou, pearson, psnr, semantic_accuracy, waypoint_scores,
};
use sali_imagine::{
    ANGLE_BINS, DIST_BINS, ImaginationTree, ImagineError, ImaginedNode, ImaginedPano, NmsConfig, RoomRefinement,
    TreeConfig, Waypoint, WaypointModel, WaypointSource, heatmap_to_waypoints, nms, rgbd_tensor, softmax_flat,
};
use sali_projector::{Channel, FrameKind, History, PanoFrame, PanoPose, PanoSize, Splatter, Threads};
use serde::Serialize;

use crate::error::{Result, TrainError};
use crate::imagine_data::{WaypointBatches, WaypointDataConfig, mix, pano_frame};
use crate::imagine_weights::ImagineWeights;
use crate::view_data::WorldViews;

/// PSNR of identical images (infinite) is scored as this, so means stay finite numbers.
pub const PSNR_CAP_DB: f64 = 100.0;

/// How the evaluation samples.
#[derive(Debug, Clone, PartialEq)]
pub struct QualityConfig {
    /// Held-out split whose R2R paths and houses are used.
    pub split: Split,
    /// Path positions (each gives a step-1 and a step-2 target).
    pub samples: usize,
    /// Viewpoints of the split's houses the waypoint model is scored on.
    pub waypoint_viewpoints: usize,
    /// Seed of the sample choice, the models' input noise and the random waypoints.
    pub seed: u64,
    /// CWP's NMS of the waypoint model's heatmaps.
    pub nms: NmsConfig,
    /// The first this many samples keep their panoramas ([`QualityReport::examples`], for pictures).
    pub examples: usize,
}

impl Default for QualityConfig {
    fn default() -> Self {
        Self {
            split: Split::ValUnseen,
            samples: 200,
            waypoint_viewpoints: 200,
            seed: 0,
            nms: NmsConfig::default(),
            examples: 0,
        }
    }
}

/// Image metrics of imagined (or baseline) panoramas against real ones; `None` where no target defines it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ImageMetrics {
    /// PSNR of RGB in [0, 1], dB (capped at [`PSNR_CAP_DB`] per target).
    pub psnr: Option<f64>,
    /// Pearson correlation of the RGB values.
    pub pearson: Option<f64>,
    /// Semantic accuracy.
    pub sem_acc: Option<f64>,
    /// Mean IoU over the classes present (void ignored).
    pub sem_miou: Option<f64>,
    /// Depth MAE over target pixels with a return, metres.
    pub depth_mae_m: Option<f64>,
    /// PSNR over the holes.
    pub hole_psnr: Option<f64>,
    /// Semantic accuracy over the holes.
    pub hole_sem_acc: Option<f64>,
    /// Depth MAE over the holes, metres.
    pub hole_depth_mae_m: Option<f64>,
}

impl ImageMetrics {
    fn fields(&self) -> [Option<f64>; 8] {
        [
            self.psnr,
            self.pearson,
            self.sem_acc,
            self.sem_miou,
            self.depth_mae_m,
            self.hole_psnr,
            self.hole_sem_acc,
            self.hole_depth_mae_m,
        ]
    }

    fn from_fields(f: [Option<f64>; 8]) -> Self {
        let [psnr, pearson, sem_acc, sem_miou, depth_mae_m, hole_psnr, hole_sem_acc, hole_depth_mae_m] = f;
        Self { psnr, pearson, sem_acc, sem_miou, depth_mae_m, hole_psnr, hole_sem_acc, hole_depth_mae_m }
    }

    /// The per-metric mean over `items` of the values they define.
    pub fn mean<'a>(items: impl IntoIterator<Item = &'a ImageMetrics>) -> ImageMetrics {
        let mut acc = [(0.0f64, 0usize); 8];
        for m in items {
            for (a, v) in acc.iter_mut().zip(m.fields()) {
                if let Some(v) = v {
                    a.0 += v;
                    a.1 += 1;
                }
            }
        }
        Self::from_fields(acc.map(|(s, n)| (n > 0).then(|| s / n as f64)))
    }
}

/// CWP's waypoint metrics averaged over viewpoints.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct WaypointMetrics {
    /// Mean signed `#pred − #gt`.
    pub count_diff: Option<f64>,
    /// Mean Chamfer distance, metres.
    pub chamfer_m: Option<f64>,
    /// Mean Hausdorff distance, metres.
    pub hausdorff_m: Option<f64>,
}

/// The waypoint model and its random baseline.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct WaypointReport {
    /// The waypoint model after CWP's NMS.
    pub model: WaypointMetrics,
    /// Uniform random headings at the training split's mean neighbour distance, as many per viewpoint as the
    /// model's NMS kept there.
    pub random_baseline: WaypointMetrics,
}

/// A panorama as the metrics read it (row-major H × 2H).
#[derive(Debug, Clone, PartialEq)]
pub struct Panorama {
    /// Rows H.
    pub height: usize,
    /// Interleaved RGB bytes.
    pub rgb: Vec<u8>,
    /// Class ids.
    pub semantics: Vec<u8>,
    /// Depth, metres (0 = no return).
    pub depth_m: Vec<f32>,
}

impl Panorama {
    /// A rendered panorama.
    pub fn of_frame(f: &Frame) -> Self {
        Self { height: f.height, rgb: f.rgb.clone(), semantics: f.semantic.clone(), depth_m: f.depth.clone() }
    }

    /// An imagined panorama.
    pub fn of_imagined(p: &ImaginedPano) -> Self {
        Self { height: p.height, rgb: p.rgb.clone(), semantics: p.semantics.clone(), depth_m: p.depth_m.clone() }
    }
}

/// Keeps a metric that is undefined for this target (no pixels in the region, a constant image) as `None`.
fn defined(r: sali_imagine::Result<f64>) -> Result<Option<f64>> {
    match r {
        Ok(v) => Ok(Some(v)),
        Err(ImagineError::Empty { .. } | ImagineError::Undefined { .. }) => Ok(None),
        Err(e) => Err(e.into()),
    }
}

/// Every image metric of `pred` against `truth`, the hole metrics over `holes` (true = no history point there).
pub fn score(pred: &Panorama, truth: &Panorama, holes: &[bool]) -> Result<ImageMetrics> {
    let rgb = |p: &Panorama| p.rgb.iter().map(|&v| f32::from(v) / 255.0).collect::<Vec<f32>>();
    let (pr, tr) = (rgb(pred), rgb(truth));
    let psnr_at = |region| Ok::<_, TrainError>(defined(psnr(&pr, &tr, 3, 1.0, region))?.map(|v| v.min(PSNR_CAP_DB)));
    let hole_region = Region::Mask(holes);
    Ok(ImageMetrics {
        psnr: psnr_at(Region::All)?,
        pearson: defined(pearson(&pr, &tr, 3, Region::All))?,
        sem_acc: defined(semantic_accuracy(&pred.semantics, &truth.semantics, Region::All))?,
        sem_miou: defined(mean_iou(&pred.semantics, &truth.semantics, Region::All, Some(0)))?,
        depth_mae_m: defined(depth_mae(&pred.depth_m, &truth.depth_m, Region::All))?,
        hole_psnr: psnr_at(hole_region)?,
        hole_sem_acc: defined(semantic_accuracy(&pred.semantics, &truth.semantics, hole_region))?,
        hole_depth_mae_m: defined(depth_mae(&pred.depth_m, &truth.depth_m, hole_region))?,
    })
}

/// One imagined target kept for pictures.
#[derive(Debug, Clone)]
pub struct QualityExample {
    /// Index of the sample.
    pub sample: usize,
    /// Scan id.
    pub scan: String,
    /// R2R path id.
    pub path_id: u64,
    /// The current viewpoint (last real frame) and the target one.
    pub viewpoints: [String; 2],
    /// Imagination step (1 or 2).
    pub step: usize,
    /// The models' panorama.
    pub imagined: Panorama,
    /// The panorama rendered at the target.
    pub real: Panorama,
    /// The projection baseline (guidance, holes filled from the nearest valid pixel).
    pub projection: Panorama,
    /// Pixels no real history point reached.
    pub holes: Vec<bool>,
    /// The models' metrics on this target.
    pub metrics: ImageMetrics,
    /// The waypoint model's softmax over the imagined RGB-D, [120 × 12] row-major (angle bin, distance bin).
    pub heatmap: Vec<f64>,
    /// The same map after CWP's NMS (zero except the kept cells).
    pub heatmap_nms: Vec<f64>,
    /// The kept waypoints.
    pub waypoints: Vec<Waypoint>,
}

/// What [`imagine_quality`] measured.
#[derive(Debug, Clone, Serialize)]
pub struct QualityReport {
    /// Samples (path positions); each scored two targets.
    pub n: usize,
    /// Panorama size [H, W].
    pub size: [usize; 2],
    /// The models (room refinement on), both steps.
    pub model: ImageMetrics,
    /// The guidance alone, holes filled from the nearest valid pixel, both steps.
    pub projection_baseline: ImageMetrics,
    /// The current (last real) panorama, both steps.
    pub copy_baseline: ImageMetrics,
    /// The models with room refinement off, both steps.
    pub no_room_model: ImageMetrics,
    /// The models' metrics by imagination step ("1", "2").
    pub by_step: BTreeMap<String, ImageMetrics>,
    /// The waypoint model and random directions.
    pub waypoint: WaypointReport,
    /// The baselines and the no-room models by step, for tables.
    #[serde(skip)]
    pub baselines_by_step: BTreeMap<String, [ImageMetrics; 3]>,
    /// Mean fraction of target pixels that are holes, by step.
    #[serde(skip)]
    pub hole_fraction_by_step: BTreeMap<String, f64>,
    /// Held-out houses the samples came from.
    #[serde(skip)]
    pub houses: usize,
    /// Viewpoints the waypoint metrics average over.
    #[serde(skip)]
    pub waypoint_viewpoints: usize,
    /// The random baseline's distance: the training split's mean graph-neighbour distance, metres.
    #[serde(skip)]
    pub random_distance_m: f64,
    /// Targets kept for pictures.
    #[serde(skip)]
    pub examples: Vec<QualityExample>,
}

/// Path positions with `t ≥ 1` and `t + 2` on the path, chosen so every house of the split is visited in turn:
/// each house's positions are shuffled (seeded), then houses are taken round-robin. Returns (path index, t).
fn plan_samples(paths: &[DataPath], n: usize, seed: u64) -> Vec<(usize, usize)> {
    let mut by_scan: BTreeMap<&str, Vec<(usize, usize)>> = BTreeMap::new();
    for (i, p) in paths.iter().enumerate() {
        for t in 1..p.nodes.len().saturating_sub(2) {
            by_scan.entry(p.scan.as_str()).or_default().push((i, t));
        }
    }
    let groups: Vec<Vec<(usize, usize)>> = by_scan
        .into_values()
        .enumerate()
        .map(|(k, mut g)| {
            let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, 0x706c_616e, k as u64));
            for i in (1..g.len()).rev() {
                g.swap(i, rng.random_range(0..=i));
            }
            g
        })
        .collect();
    let mut out = Vec::with_capacity(n);
    let mut round = 0;
    while out.len() < n && groups.iter().any(|g| g.len() > round) {
        for g in &groups {
            if out.len() < n
                && let Some(&s) = g.get(round)
            {
                out.push(s);
            }
        }
        round += 1;
    }
    out
}

/// The mean horizontal distance between graph neighbours over the split's houses (every edge both ways).
pub fn mean_neighbour_distance(data: &WorldData, split: Split) -> Result<f64> {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for scan in data.split_scans(split) {
        let graph = data.scan(scan)?.graph();
        for a in 0..graph.len() as u32 {
            let pa = graph.position(a);
            for &(b, _) in graph.neighbors(a) {
                let pb = graph.position(b);
                sum += (pb[0] - pa[0]).hypot(pb[1] - pa[1]);
                n += 1;
            }
        }
    }
    if n == 0 {
        return Err(TrainError::Config(format!("split {} has no graph edges", split.name())));
    }
    Ok(sum / n as f64)
}

/// One sample's scores: [step][method] with methods model, projection, copy, no-room; hole fractions by step.
struct SampleScores {
    scores: [[ImageMetrics; 4]; 2],
    hole_fraction: [f64; 2],
    examples: Vec<QualityExample>,
}

/// The guidance of the real frames alone at `position` (RGB attached), and its pixels no point reached.
fn real_guidance(real: &[Arc<PanoFrame>], position: Point3<f64>, size: PanoSize) -> Result<(Panorama, Vec<bool>)> {
    let mut history = History::new(real.len());
    for f in real {
        history.push_frame(FrameKind::Real, Arc::clone(f))?;
    }
    let g = history.render(&PanoPose::world_aligned(position)?, &mut Splatter::new(size), Threads::Single)?;
    let n = size.pixels();
    let rgb = g.rgb().map(<[u8]>::to_vec).unwrap_or_else(|| vec![0; 3 * n]);
    let valid = g.valid().to_vec();
    let holes: Vec<bool> = valid.iter().map(|v| !v).collect();
    let pano = if valid.iter().any(|&v| v) {
        Panorama {
            height: size.height(),
            rgb: fill_holes_nearest(&rgb, &valid, size.height(), 3)?,
            semantics: fill_holes_nearest(g.semantic(), &valid, size.height(), 1)?,
            depth_m: fill_holes_nearest(g.depth_m(), &valid, size.height(), 1)?,
        }
    } else {
        // Nothing to spread: the baseline is the empty guidance (black, void, no depth).
        Panorama { height: size.height(), rgb, semantics: g.semantic().to_vec(), depth_m: g.depth_m().to_vec() }
    };
    Ok((pano, holes))
}

#[allow(clippy::too_many_arguments)]
fn evaluate_sample(
    world: &WorldViews,
    weights: &ImagineWeights,
    cfg: &QualityConfig,
    index: usize,
    path: &DataPath,
    t: usize,
    keep: bool,
) -> Result<SampleScores> {
    let data = world.data();
    let graph = data.scan(&path.scan)?.graph();
    let h = weights.height();
    let size = PanoSize::new(h)?;
    let pcfg = PanoramaConfig { height: h };
    let nodes = &path.nodes[t - 1..=t + 2];
    let ids: Vec<String> = nodes.iter().map(|&n| graph.id(n).to_owned()).collect();
    let positions: Vec<[f64; 3]> = nodes.iter().map(|&n| graph.position(n)).collect();
    let frames: Vec<Frame> =
        ids.iter().map(|vp| data.panorama(&path.scan, vp, &pcfg)).collect::<sali_env::Result<_>>()?;
    let mut history = Vec::with_capacity(2);
    for k in 0..2 {
        // Panoramas are world-aligned, so the heading of arrival plays no part.
        let posed = PosedFrame {
            viewpoint: ids[k].clone(),
            pose: Pose { position: positions[k], heading: 0.0 },
            frame: Arc::new(frames[k].clone()),
        };
        history.push(pano_frame(&posed)?.with_channel(Channel::rgb(frames[k].rgb.clone()))?);
    }
    let point = |p: [f64; 3]| Point3::new(p[0], p[1], p[2]);
    let targets = [point(positions[2]), point(positions[3])];
    let tree_cfg = |room| TreeConfig {
        steps: 2,
        history: 2,
        per_step_cap: 1,
        room,
        waypoints: WaypointSource::Model(cfg.nms),
        seed: mix(cfg.seed, 0x7472_6565, index as u64),
    };
    let with_room =
        ImaginationTree::new(weights.models(), tree_cfg(RoomRefinement::On))?.imagine_chain(&history, &targets)?;
    let no_room =
        ImaginationTree::new(weights.models(), tree_cfg(RoomRefinement::Off))?.imagine_chain(&history, &targets)?;
    let real: Vec<Arc<PanoFrame>> = history.into_iter().map(Arc::new).collect();
    let current = Panorama::of_frame(&frames[1]);
    let mut scores = [[ImageMetrics::default(); 4]; 2];
    let mut hole_fraction = [0.0; 2];
    let mut examples = Vec::new();
    for s in 0..2 {
        let truth = Panorama::of_frame(&frames[2 + s]);
        let (projection, holes) = real_guidance(&real, targets[s], size)?;
        let imagined = Panorama::of_imagined(&with_room[s].panorama);
        scores[s] = [
            score(&imagined, &truth, &holes)?,
            score(&projection, &truth, &holes)?,
            score(&current, &truth, &holes)?,
            score(&Panorama::of_imagined(&no_room[s].panorama), &truth, &holes)?,
        ];
        hole_fraction[s] = holes.iter().filter(|&&v| v).count() as f64 / holes.len() as f64;
        if keep {
            let meta = ExampleMeta {
                sample: index,
                scan: path.scan.clone(),
                path_id: path.path_id,
                viewpoints: [ids[1].clone(), ids[2 + s].clone()],
                step: s + 1,
            };
            examples.push(quality_example(
                &weights.waypoint,
                &cfg.nms,
                meta,
                &with_room[s].panorama,
                truth,
                projection,
                holes,
                scores[s][0],
            )?);
        }
    }
    Ok(SampleScores { scores, hole_fraction, examples })
}

/// Where an example comes from (for its caption).
#[derive(Debug, Clone)]
pub struct ExampleMeta {
    pub sample: usize,
    pub scan: String,
    pub path_id: u64,
    pub viewpoints: [String; 2],
    pub step: usize,
}

/// One picture's worth of an imagined panorama: it against the truth and the projection baseline, with the
/// waypoint model's heatmap over it.
#[allow(clippy::too_many_arguments)]
fn quality_example(
    waypoint: &WaypointModel,
    nms_cfg: &NmsConfig,
    meta: ExampleMeta,
    imagined: &ImaginedPano,
    truth: Panorama,
    projection: Panorama,
    holes: Vec<bool>,
    metrics: ImageMetrics,
) -> Result<QualityExample> {
    let logits: Vec<f32> = waypoint.forward(&rgbd_tensor(imagined, &Device::Cpu)?)?.flatten_all()?.to_vec1()?;
    let heatmap = softmax_flat(&logits)?;
    let heatmap_nms = nms(&heatmap, nms_cfg)?;
    let waypoints = heatmap_to_waypoints(&logits, nms_cfg)?;
    Ok(QualityExample {
        sample: meta.sample,
        scan: meta.scan,
        path_id: meta.path_id,
        viewpoints: meta.viewpoints,
        step: meta.step,
        imagined: Panorama::of_imagined(imagined),
        real: truth,
        projection,
        holes,
        metrics,
        heatmap,
        heatmap_nms,
        waypoints,
    })
}

/// An example for a panorama imagined elsewhere (the agent's own tree): scored against the real panorama at its
/// position, with the projection baseline of `real_history` (real frames with RGB, at the models' size).
pub fn example_for(
    waypoint: &WaypointModel,
    nms_cfg: &NmsConfig,
    meta: ExampleMeta,
    real_history: &[PanoFrame],
    imagined: &ImaginedNode,
    truth: &Frame,
) -> Result<QualityExample> {
    let size = PanoSize::new(imagined.panorama.height)?;
    let real: Vec<Arc<PanoFrame>> = real_history.iter().cloned().map(Arc::new).collect();
    let (projection, holes) = real_guidance(&real, imagined.position, size)?;
    let truth = Panorama::of_frame(truth);
    let metrics = score(&Panorama::of_imagined(&imagined.panorama), &truth, &holes)?;
    quality_example(waypoint, nms_cfg, meta, &imagined.panorama, truth, projection, holes, metrics)
}

/// The waypoint model on `n` viewpoints of the split's houses (evenly spaced over them from a seeded offset)
/// against their graph neighbours, and random directions at `distance_m`, as many as the model kept.
fn evaluate_waypoints(
    world: &WorldViews,
    model: &WaypointModel,
    cfg: &QualityConfig,
    distance_m: f64,
) -> Result<(WaypointReport, usize)> {
    let h = model.config().height;
    let source = WaypointBatches::new(world, cfg.split, WaypointDataConfig { height: h, batch: 1 }, cfg.seed)?;
    let len = source.len();
    let n = cfg.waypoint_viewpoints.min(len);
    if n == 0 {
        return Ok((WaypointReport::default(), 0));
    }
    let offset = ChaCha8Rng::seed_from_u64(mix(cfg.seed, 0x7770_6f66, 0)).random_range(0..len);
    let picks: Vec<usize> = (0..n).map(|i| (offset + i * len / n) % len).collect();
    let samples = picks.par_iter().map(|&i| source.sample(i)).collect::<Result<Vec<_>>>()?;
    let cells = ANGLE_BINS * DIST_BINS;
    let (mut model_sum, mut random_sum) = ([0.0f64; 3], [0.0f64; 3]);
    for (c, chunk) in samples.chunks(8).enumerate() {
        let rgbd: Vec<f32> = chunk.iter().flat_map(|s| s.rgbd.iter().copied()).collect();
        let logits: Vec<f32> = model
            .forward(&Tensor::from_vec(rgbd, (chunk.len(), 4, h, 2 * h), &Device::Cpu)?)?
            .flatten_all()?
            .to_vec1()?;
        for (i, s) in chunk.iter().enumerate() {
            let pred: Vec<(f64, f64)> = heatmap_to_waypoints(&logits[i * cells..(i + 1) * cells], &cfg.nms)?
                .iter()
                .map(|w| (w.heading_rad, w.distance_m))
                .collect();
            let mut rng = ChaCha8Rng::seed_from_u64(mix(cfg.seed, 0x7261_6e64, (c * 8 + i) as u64));
            let random: Vec<(f64, f64)> =
                (0..pred.len()).map(|_| (rng.random::<f64>() * std::f64::consts::TAU, distance_m)).collect();
            for (sum, p) in [(&mut model_sum, &pred), (&mut random_sum, &random)] {
                let sc = waypoint_scores(p, &s.waypoints)?;
                sum[0] += sc.count_diff;
                sum[1] += sc.chamfer_m;
                sum[2] += sc.hausdorff_m;
            }
        }
    }
    let metrics = |s: [f64; 3]| WaypointMetrics {
        count_diff: Some(s[0] / n as f64),
        chamfer_m: Some(s[1] / n as f64),
        hausdorff_m: Some(s[2] / n as f64),
    };
    Ok((WaypointReport { model: metrics(model_sum), random_baseline: metrics(random_sum) }, n))
}

/// Runs the evaluation described in the module docs. Same world, weights and config ⇒ same report (samples run
/// in parallel; each is a pure function of its index).
pub fn imagine_quality(world: &WorldViews, weights: &ImagineWeights, cfg: &QualityConfig) -> Result<QualityReport> {
    if cfg.samples == 0 {
        return Err(TrainError::Config("imagine quality: samples must be positive".into()));
    }
    let paths = world.data().paths(cfg.split);
    let plan = plan_samples(paths, cfg.samples, cfg.seed);
    if plan.is_empty() {
        return Err(TrainError::Config(format!(
            "imagine quality: split {} has no R2R path of four or more viewpoints",
            cfg.split.name()
        )));
    }
    let houses = plan.iter().map(|&(p, _)| paths[p].scan.as_str()).collect::<std::collections::BTreeSet<_>>().len();
    let per_sample = plan
        .par_iter()
        .enumerate()
        .map(|(i, &(p, t))| evaluate_sample(world, weights, cfg, i, &paths[p], t, i < cfg.examples))
        .collect::<Result<Vec<_>>>()?;
    let distance = mean_neighbour_distance(world.data(), Split::Train)?;
    let (waypoint, waypoint_viewpoints) = evaluate_waypoints(world, &weights.waypoint, cfg, distance)?;
    let method = |m: usize, steps: &[usize]| {
        ImageMetrics::mean(per_sample.iter().flat_map(|s| steps.iter().map(move |&k| &s.scores[k][m])))
    };
    let by_step = (0..2).map(|k| ((k + 1).to_string(), method(0, &[k]))).collect();
    let baselines_by_step =
        (0..2).map(|k| ((k + 1).to_string(), [method(1, &[k]), method(2, &[k]), method(3, &[k])])).collect();
    let hole_fraction_by_step = (0..2)
        .map(|k| {
            let f = per_sample.iter().map(|s| s.hole_fraction[k]).sum::<f64>() / per_sample.len() as f64;
            ((k + 1).to_string(), f)
        })
        .collect();
    let h = weights.height();
    Ok(QualityReport {
        n: per_sample.len(),
        size: [h, 2 * h],
        model: method(0, &[0, 1]),
        projection_baseline: method(1, &[0, 1]),
        copy_baseline: method(2, &[0, 1]),
        no_room_model: method(3, &[0, 1]),
        by_step,
        waypoint,
        baselines_by_step,
        hole_fraction_by_step,
        houses,
        waypoint_viewpoints,
        random_distance_m: distance,
        examples: per_sample.into_iter().flat_map(|s| s.examples).collect(),
    })
}

//! Views and their free targets, rendered on demand from a world: the data of view-encoder pre-training.
//!
//! Views are resampled from a rendered equirectangular panorama (`sali_env::views_from_panorama`), the
//! way views of an imagined panorama are made, so the encoder sees real and imagined views alike. Targets come
//! from the same rays: the semantic histogram from the mpcat40 ids, objects in view from the instance ids (their
//! fine-grained names), the room type from the house's room containing the viewpoint.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use candle_core::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use sali_env::semantics::NUM_CLASSES;
use sali_env::{Frame, House, NUM_VIEWS, PanoramaConfig, Split, ViewConfig, WorldData, views_from_panorama};
use sali_policy::pretrain::IGNORE_INDEX;
use sali_policy::{ViewEncoderConfig, ViewPixels, ViewTargets, views_tensor};

use crate::error::{Result, TrainError};

/// A world opened for view data: its streaming data (graphs, scenes), its houses (rooms, objects) and the
/// object vocabulary of the "objects in view" head.
#[derive(Debug)]
pub struct WorldViews {
    data: WorldData,
    houses: BTreeMap<String, House>,
    /// Per scan: instance id → object class (index into `object_names`).
    instance_class: BTreeMap<String, HashMap<u32, usize>>,
    object_names: Vec<&'static str>,
}

impl WorldViews {
    /// Read a world directory written by `cargo xtask gen-world`.
    pub fn open(dir: &Path) -> Result<Self> {
        let data = WorldData::from_dir(dir)?;
        let mut houses = BTreeMap::new();
        for scan in data.scans() {
            houses.insert(scan.to_owned(), House::load(&dir.join("houses").join(format!("{scan}.json")))?);
        }
        Ok(Self::from_parts(data, houses))
    }

    /// From already loaded parts (the houses of every scan of `data`).
    pub fn from_parts(data: WorldData, houses: BTreeMap<String, House>) -> Self {
        let object_names = sali_env::object_names();
        let index: HashMap<&str, usize> = object_names.iter().enumerate().map(|(i, &n)| (n, i)).collect();
        let instance_class = houses
            .iter()
            .map(|(scan, house)| {
                let map =
                    house.objects.iter().filter_map(|o| index.get(o.name.as_str()).map(|&c| (o.instance, c))).collect();
                (scan.clone(), map)
            })
            .collect();
        Self { data, houses, instance_class, object_names }
    }

    /// The streaming data (graphs, scenes).
    pub fn data(&self) -> &WorldData {
        &self.data
    }

    /// A scan's house.
    pub fn house(&self, scan: &str) -> Result<&House> {
        self.houses.get(scan).ok_or_else(|| TrainError::Env(sali_env::EnvError::UnknownScan { scan: scan.into() }))
    }

    /// Names of the object classes, in head order.
    pub fn object_names(&self) -> &[&'static str] {
        &self.object_names
    }

    /// Every (scan, viewpoint) of the given scans, scans sorted, viewpoints in graph order.
    pub fn viewpoints(&self, scans: &[&str]) -> Result<Vec<(String, String)>> {
        let mut out = Vec::new();
        for &scan in scans {
            let graph = self.data.scan(scan)?.graph();
            out.extend((0..graph.len() as u32).map(|n| (scan.to_owned(), graph.id(n).to_owned())));
        }
        Ok(out)
    }

    /// Room type index (`sali_env::priors::RoomType::index`) at a viewpoint, if it stands in a room.
    pub fn room_type(&self, scan: &str, viewpoint: &str) -> Result<Option<usize>> {
        let p = self.data.position(scan, viewpoint)?;
        Ok(self.house(scan)?.room_at([p[0], p[1]]).map(|r| r.room_type.index()))
    }

    /// The 36 views of a viewpoint, resampled from its panorama.
    pub fn views(&self, scan: &str, viewpoint: &str, cfg: &ViewDataConfig) -> Result<Vec<Frame>> {
        let panorama = self.data.panorama(scan, viewpoint, &cfg.panorama())?;
        Ok(views_from_panorama(&panorama, &cfg.view_config()))
    }

    /// The semantic histogram (fractions of pixels per mpcat40 id) of a view.
    pub fn semantic_histogram(view: &Frame) -> Vec<f32> {
        let mut counts = [0u32; NUM_CLASSES];
        for &s in &view.semantic {
            if let Some(c) = counts.get_mut(s as usize) {
                *c += 1;
            }
        }
        let total = counts.iter().sum::<u32>().max(1) as f32;
        counts.iter().map(|&c| c as f32 / total).collect()
    }

    /// Multi-hot object classes in a view: classes with at least `min_pixels` pixels of one instance.
    pub fn objects_in_view(&self, scan: &str, view: &Frame, min_pixels: usize) -> Result<Vec<f32>> {
        let classes = self
            .instance_class
            .get(scan)
            .ok_or_else(|| TrainError::Env(sali_env::EnvError::UnknownScan { scan: scan.into() }))?;
        let mut counts: HashMap<u32, usize> = HashMap::new();
        for &i in view.instance.iter().filter(|&&i| i != 0) {
            *counts.entry(i).or_default() += 1;
        }
        let mut hot = vec![0.0f32; self.object_names.len()];
        for (inst, n) in counts {
            if n >= min_pixels
                && let Some(&c) = classes.get(&inst)
            {
                hot[c] = 1.0;
            }
        }
        Ok(hot)
    }
}

/// How views are rendered and batched.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ViewDataConfig {
    /// Rows of the panorama the views are resampled from (128: ~1.4° per pixel, as imagined panoramas).
    pub panorama_height: usize,
    /// View width, height (the encoder's input), pixels.
    pub view_size: [usize; 2],
    /// Vertical field of view of a view, degrees (60 as Matterport / DUET).
    pub vfov_degrees: f64,
    /// Viewpoints rendered per training batch.
    pub viewpoints_per_batch: usize,
    /// Views drawn (without replacement) from each of those viewpoints' 36.
    pub views_per_viewpoint: usize,
    /// Least pixels of an instance for its class to count as "in view".
    pub min_object_pixels: usize,
}

impl ViewDataConfig {
    /// The data of an encoder config: views at its input size from a 128-row panorama.
    pub fn for_encoder(encoder: &ViewEncoderConfig) -> Self {
        Self {
            panorama_height: 128,
            view_size: [encoder.width, encoder.height],
            vfov_degrees: 60.0,
            viewpoints_per_batch: 4,
            views_per_viewpoint: 12,
            min_object_pixels: 4,
        }
    }

    /// The panorama's settings.
    pub fn panorama(&self) -> PanoramaConfig {
        PanoramaConfig { height: self.panorama_height }
    }

    /// The views' camera settings.
    pub fn view_config(&self) -> ViewConfig {
        ViewConfig { width: self.view_size[0], height: self.view_size[1], vfov_degrees: self.vfov_degrees }
    }

    pub(crate) fn validate(&self, encoder: &ViewEncoderConfig) -> Result<()> {
        let bad = |m: String| Err(TrainError::Config(m));
        if self.view_size != [encoder.width, encoder.height] {
            return bad(format!(
                "view size {:?} is not the encoder's {}x{}",
                self.view_size, encoder.width, encoder.height
            ));
        }
        if self.viewpoints_per_batch == 0 || self.views_per_viewpoint == 0 || self.views_per_viewpoint > NUM_VIEWS {
            return bad(format!(
                "batch of {} viewpoints x {} views is empty or draws more than 36 views",
                self.viewpoints_per_batch, self.views_per_viewpoint
            ));
        }
        if self.panorama_height == 0 || self.panorama_height > 2048 {
            return bad(format!("panorama height {} is not in 1..=2048", self.panorama_height));
        }
        Ok(())
    }
}

/// A batch of views with their targets, ready for the encoder.
#[derive(Debug, Clone)]
pub struct ViewBatch {
    /// `[B, 4, H, W]`.
    pub inputs: Tensor,
    /// Targets of the heads.
    pub targets: ViewTargets,
}

impl ViewBatch {
    /// Views in the batch.
    pub fn len(&self) -> usize {
        self.targets.room.len()
    }

    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.targets.room.is_empty()
    }
}

/// Build the batch of the chosen views of some viewpoints (rendered in parallel).
fn assemble(
    world: &WorldViews,
    picks: &[((String, String), Vec<usize>)],
    data: &ViewDataConfig,
    encoder: &ViewEncoderConfig,
    device: &Device,
) -> Result<ViewBatch> {
    let rendered: Vec<(Vec<Frame>, Option<usize>)> = picks
        .par_iter()
        .map(|((scan, vp), _)| Ok((world.views(scan, vp, data)?, world.room_type(scan, vp)?)))
        .collect::<Result<_>>()?;
    let (mut pixels, mut objects, mut semantics, mut room) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (((scan, _), indices), (views, room_type)) in picks.iter().zip(&rendered) {
        for &i in indices {
            let v = &views[i];
            pixels.push((ViewPixels { height: v.height, width: v.width, rgb: &v.rgb, depth: &v.depth }, None));
            objects.extend(world.objects_in_view(scan, v, data.min_object_pixels)?);
            semantics.extend(WorldViews::semantic_histogram(v));
            room.push(room_type.map_or(IGNORE_INDEX, |r| r as i64));
        }
    }
    let b = room.len();
    let inputs = views_tensor(&pixels, encoder, device)?;
    let objects = Tensor::from_vec(objects, (b, world.object_names.len()), device)?;
    let semantics = Tensor::from_vec(semantics, (b, NUM_CLASSES), device)?;
    Ok(ViewBatch { inputs, targets: ViewTargets { objects, semantics, room } })
}

/// Seeded batches of one split's views: batch `s` is drawn from its own ChaCha8 stream seeded by `(seed, s)`, so
/// the same seed gives the same batches whatever the thread count.
#[derive(Debug)]
pub struct ViewBatches<'a> {
    world: &'a WorldViews,
    viewpoints: Vec<(String, String)>,
    data: ViewDataConfig,
    encoder: ViewEncoderConfig,
    seed: u64,
    device: Device,
}

impl<'a> ViewBatches<'a> {
    /// Batches over the houses of `split` (those its R2R file names).
    pub fn new(
        world: &'a WorldViews,
        split: Split,
        data: ViewDataConfig,
        encoder: ViewEncoderConfig,
        seed: u64,
        device: &Device,
    ) -> Result<Self> {
        data.validate(&encoder)?;
        encoder.validate()?;
        if world.object_names.len() != encoder.num_object_classes || encoder.num_semantic_classes != NUM_CLASSES {
            return Err(TrainError::Config(format!(
                "encoder heads ({} objects, {} semantic classes) do not fit the world ({} objects, {NUM_CLASSES} classes)",
                encoder.num_object_classes,
                encoder.num_semantic_classes,
                world.object_names.len()
            )));
        }
        let scans = world.data.split_scans(split);
        let viewpoints = world.viewpoints(&scans)?;
        if viewpoints.is_empty() {
            return Err(TrainError::Config(format!("split {} has no viewpoints", split.name())));
        }
        Ok(Self { world, viewpoints, data, encoder, seed, device: device.clone() })
    }

    /// Viewpoints the batches draw from.
    pub fn viewpoints(&self) -> &[(String, String)] {
        &self.viewpoints
    }

    /// Batch `step`: `viewpoints_per_batch` viewpoints drawn with replacement, and from each
    /// `views_per_viewpoint` distinct views.
    pub fn batch(&self, step: u64) -> Result<ViewBatch> {
        use rand::RngExt;
        let mut rng = ChaCha8Rng::seed_from_u64(mix(self.seed, step));
        let picks: Vec<((String, String), Vec<usize>)> = (0..self.data.viewpoints_per_batch)
            .map(|_| {
                let vp = self.viewpoints[rng.random_range(0..self.viewpoints.len())].clone();
                let mut views = rand::seq::index::sample(&mut rng, NUM_VIEWS, self.data.views_per_viewpoint).into_vec();
                views.sort_unstable();
                (vp, views)
            })
            .collect();
        assemble(self.world, &picks, &self.data, &self.encoder, &self.device)
    }

    /// A fixed evaluation set: up to `max_viewpoints` viewpoints (a seeded choice, in viewpoint order) with all 36
    /// views each, in batches of at most `batch_viewpoints` viewpoints.
    pub fn fixed_set(&self, max_viewpoints: usize, batch_viewpoints: usize) -> Result<Vec<ViewBatch>> {
        let mut rng = ChaCha8Rng::seed_from_u64(mix(self.seed, u64::MAX));
        let n = self.viewpoints.len();
        let mut chosen = rand::seq::index::sample(&mut rng, n, max_viewpoints.min(n)).into_vec();
        chosen.sort_unstable();
        let all: Vec<usize> = (0..NUM_VIEWS).collect();
        chosen
            .chunks(batch_viewpoints.max(1))
            .map(|chunk| {
                let picks: Vec<_> = chunk.iter().map(|&i| (self.viewpoints[i].clone(), all.clone())).collect();
                assemble(self.world, &picks, &self.data, &self.encoder, &self.device)
            })
            .collect()
    }
}

/// SplitMix64 of two words: the seed of one batch's stream.
pub(crate) fn mix(seed: u64, a: u64) -> u64 {
    let mut z = seed ^ a.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

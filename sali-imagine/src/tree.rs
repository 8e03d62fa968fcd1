//! The recurrent imagination tree (SALI §3.2, DESIGN §4.5): from the last K real frames, imagine a panorama
//! at each navigable neighbour, let the waypoint model propose where to go next from each imagined panorama,
//! and imagine there too, up to M steps. Merging imagined nodes into the memory is the graph's job.

use std::sync::Arc;

use candle_core::{Device, Tensor};
use nalgebra::Point3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sali_projector::{Channel, FrameKind, History, PanoFrame, PanoPose, PanoSize, Splatter, Threads};
use serde::{Deserialize, Serialize};

use crate::error::{ImagineError, Result};
use crate::inpaint::{DEPTH_SCALE_M, Inpainter, Structure, structure_input};
use crate::room::{ObjectWeights, RoomTypeModel, argmax_classes, refine};
use crate::spade::{Conditioning, SpadeGenerator};
use crate::waypoint::{NmsConfig, WaypointModel, heatmap_to_waypoints};

/// Where the next imagination positions come from (paper Table 4's waypoint ablation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum WaypointSource {
    /// The waypoint model on each imagined RGB-D panorama, CWP's post-processing.
    Model(NmsConfig),
    /// `count` uniformly random directions at `mean_distance_m` (the training set's mean waypoint distance).
    Random { count: usize, mean_distance_m: f64 },
}

/// Whether imagined semantics are refined by the room-type model (paper Table 4's room ablation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RoomRefinement {
    On,
    Off,
}

/// The tree's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TreeConfig {
    /// Imagination steps M (0 = reality only; the paper's best is 2).
    pub steps: usize,
    /// Real history frames K (the last K are used; the paper uses 2).
    pub history: usize,
    /// At most this many new nodes per step after the first (step 1 imagines every navigable neighbour); the
    /// most probable waypoints are kept first.
    pub per_step_cap: usize,
    pub room: RoomRefinement,
    pub waypoints: WaypointSource,
    pub seed: u64,
}

impl Default for TreeConfig {
    fn default() -> Self {
        Self {
            steps: 2,
            history: 2,
            per_step_cap: 4,
            room: RoomRefinement::On,
            waypoints: WaypointSource::Model(NmsConfig::default()),
            seed: 0,
        }
    }
}

/// The models the tree runs. `room` and `waypoint` may be absent when the config switches them off.
#[derive(Debug)]
pub struct ImaginationModels {
    pub inpaint: Inpainter,
    pub room: Option<(RoomTypeModel, ObjectWeights)>,
    pub spade: SpadeGenerator,
    pub waypoint: Option<WaypointModel>,
}

/// One imagined panorama (row-major H × 2H, world-aligned: heading 0 at the centre column).
#[derive(Debug, Clone, PartialEq)]
pub struct ImaginedPano {
    pub height: usize,
    /// Interleaved RGB bytes.
    pub rgb: Vec<u8>,
    pub depth_m: Vec<f32>,
    pub semantics: Vec<u8>,
    /// Pixels a history point reached (the rest are the holes imagination filled).
    pub guidance_valid: Vec<bool>,
    /// The room type predicted, when refinement is on.
    pub room: Option<usize>,
}

/// One node of the tree.
#[derive(Debug, Clone, PartialEq)]
pub struct ImaginedNode {
    pub position: Point3<f64>,
    /// Index of the parent in the returned list; `None` = the agent's current node.
    pub parent: Option<usize>,
    /// Imagination step, 1-based.
    pub step: usize,
    /// For step-1 nodes, the index of the navigable neighbour imagined.
    pub neighbour: Option<usize>,
    pub panorama: ImaginedPano,
}

/// The recurrent imagination tree.
#[derive(Debug)]
pub struct ImaginationTree {
    models: ImaginationModels,
    cfg: TreeConfig,
    size: PanoSize,
}

fn mix(seed: u64, i: u64) -> u64 {
    // splitmix64 of the pair, so node seeds are independent streams.
    let mut z = seed ^ i.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl ImaginationTree {
    /// Checks that the models agree on size and classes and that switched-on parts are present.
    pub fn new(models: ImaginationModels, cfg: TreeConfig) -> Result<Self> {
        let bad = |field, reason: String| Err(ImagineError::Config { model: "tree", field, reason });
        let ic = models.inpaint.config();
        let h = ic.height;
        if models.spade.config().height != h || models.spade.config().classes != ic.classes {
            return bad("spade", format!("height/classes differ from inpaint ({h}, {})", ic.classes));
        }
        if cfg.room == RoomRefinement::On {
            match &models.room {
                None => return bad("room", "refinement on but no room model".into()),
                Some((m, w)) => {
                    if m.config().height != h || m.config().classes != ic.classes || w.classes() != ic.classes {
                        return bad("room", "height/classes differ from inpaint".into());
                    }
                    if w.rooms() != m.config().rooms {
                        return bad("room", format!("{} weight rows for {} rooms", w.rooms(), m.config().rooms));
                    }
                }
            }
        }
        if let WaypointSource::Model(_) = cfg.waypoints {
            match &models.waypoint {
                None => return bad("waypoint", "waypoint model on but absent".into()),
                Some(m) if m.config().height != h => return bad("waypoint", "height differs from inpaint".into()),
                Some(_) => {}
            }
        }
        if cfg.history == 0 {
            return bad("history", "K must be ≥ 1".into());
        }
        let size = PanoSize::new(h)?;
        Ok(Self { models, cfg, size })
    }

    pub fn config(&self) -> &TreeConfig {
        &self.cfg
    }

    /// Imagines from `history` (real frames, oldest first, each with an RGB channel, at the models' size) at
    /// `neighbours` (navigable positions, world frame) and onwards for M steps. Returns the nodes in creation
    /// order (parents before children). Same inputs and seed ⇒ same output.
    pub fn imagine(&self, history: &[PanoFrame], neighbours: &[Point3<f64>]) -> Result<Vec<ImaginedNode>> {
        if self.cfg.steps == 0 {
            return Ok(Vec::new());
        }
        let real = self.real_frames(history)?;
        let mut splatter = Splatter::new(self.size);
        let mut nodes: Vec<ImaginedNode> = Vec::new();
        let mut frames: Vec<Arc<PanoFrame>> = Vec::new();
        let mut frontier = Vec::new();
        for (j, p) in neighbours.iter().enumerate() {
            let (pano, frame) =
                self.imagine_at(&real, None, *p, mix(self.cfg.seed, nodes.len() as u64), &mut splatter)?;
            frontier.push(nodes.len());
            frames.push(frame);
            nodes.push(ImaginedNode { position: *p, parent: None, step: 1, neighbour: Some(j), panorama: pano });
        }
        for step in 2..=self.cfg.steps {
            let mut proposals: Vec<(f64, usize, Point3<f64>)> = Vec::new();
            for &parent in &frontier {
                for (score, p) in self.next_positions(&nodes[parent], parent)? {
                    proposals.push((score, parent, p));
                }
            }
            // Most probable first; the sort is stable, so ties keep creation order.
            proposals.sort_by(|a, b| b.0.total_cmp(&a.0));
            proposals.truncate(self.cfg.per_step_cap);
            let mut next = Vec::new();
            for (_, parent, p) in proposals {
                let seed = mix(self.cfg.seed, nodes.len() as u64);
                let (pano, frame) = self.imagine_at(&real, Some(&frames[parent]), p, seed, &mut splatter)?;
                next.push(nodes.len());
                frames.push(frame);
                nodes.push(ImaginedNode { position: p, parent: Some(parent), step, neighbour: None, panorama: pano });
            }
            frontier = next;
        }
        Ok(nodes)
    }

    /// Imagines along a given chain: node 0 at `positions[0]` from the last K real frames of `history`, node i at
    /// `positions[i]` from them plus node i − 1's imagined frame (imagined pixels fill only where no real point
    /// lands) — the recurrence of [`Self::imagine`] with the positions given instead of proposed, as quality
    /// evaluation along a path needs. Node i has step i + 1 and parent i − 1; the config's `steps`, cap and
    /// waypoint source are not read. Node i's noise seed is the one [`Self::imagine`] gives its i-th created node,
    /// so a one-neighbour tree whose step-2 proposal is `positions[1]` yields the same nodes.
    pub fn imagine_chain(&self, history: &[PanoFrame], positions: &[Point3<f64>]) -> Result<Vec<ImaginedNode>> {
        let real = self.real_frames(history)?;
        let mut splatter = Splatter::new(self.size);
        let mut nodes: Vec<ImaginedNode> = Vec::with_capacity(positions.len());
        let mut parent: Option<Arc<PanoFrame>> = None;
        for (i, p) in positions.iter().enumerate() {
            let seed = mix(self.cfg.seed, i as u64);
            let (pano, frame) = self.imagine_at(&real, parent.as_ref(), *p, seed, &mut splatter)?;
            parent = Some(frame);
            nodes.push(ImaginedNode {
                position: *p,
                parent: i.checked_sub(1),
                step: i + 1,
                neighbour: None,
                panorama: pano,
            });
        }
        Ok(nodes)
    }

    /// The last K frames of `history`, validated (an empty history is an error).
    fn real_frames(&self, history: &[PanoFrame]) -> Result<Vec<Arc<PanoFrame>>> {
        if history.is_empty() {
            return Err(ImagineError::History { frame: 0, reason: "empty history".into() });
        }
        let start = history.len().saturating_sub(self.cfg.history);
        history[start..].iter().enumerate().map(|(i, f)| Ok(Arc::new(self.check_frame(start + i, f)?))).collect()
    }

    /// Validates a real frame and keeps only its RGB channel (imagined frames carry RGB alone, and a history
    /// holds frames of one channel layout).
    fn check_frame(&self, index: usize, f: &PanoFrame) -> Result<PanoFrame> {
        let reason = |r: String| Err(ImagineError::History { frame: index, reason: r });
        if f.size() != self.size {
            return reason(format!("height {} (models: {})", f.size().height(), self.size.height()));
        }
        if let Some((i, d)) = f.depth_m().iter().enumerate().find(|(_, d)| !d.is_finite() || **d < 0.0) {
            return reason(format!("depth {d} at pixel {i}"));
        }
        let Some(rgb) = f.channels().iter().find(|c| c.name == sali_projector::RGB && c.components == 3) else {
            return reason("no RGB channel".into());
        };
        Ok(PanoFrame::new(f.size(), *f.pose(), f.depth_m().to_vec(), f.semantic().to_vec())?
            .with_channel(rgb.clone())?)
    }

    /// Next positions proposed from an imagined node, with a score (waypoint probability; random: 0).
    fn next_positions(&self, node: &ImaginedNode, index: usize) -> Result<Vec<(f64, Point3<f64>)>> {
        let origin = [node.position.x, node.position.y, node.position.z];
        let to_point = |p: [f64; 3]| Point3::new(p[0], p[1], p[2]);
        match self.cfg.waypoints {
            WaypointSource::Model(nms) => {
                let model = self.models.waypoint.as_ref().expect("checked in new");
                let rgbd = rgbd_tensor(&node.panorama, &Device::Cpu)?;
                let logits = model.forward(&rgbd)?.flatten_all()?.to_vec1::<f32>()?;
                Ok(heatmap_to_waypoints(&logits, &nms)?
                    .into_iter()
                    .map(|w| (w.prob, to_point(w.position(origin, 0.0))))
                    .collect())
            }
            WaypointSource::Random { count, mean_distance_m } => {
                let mut rng = ChaCha8Rng::seed_from_u64(mix(self.cfg.seed ^ 0x5EED, index as u64));
                Ok((0..count)
                    .map(|_| {
                        let th = rng.random::<f64>() * std::f64::consts::TAU;
                        let p =
                            [origin[0] + mean_distance_m * th.sin(), origin[1] + mean_distance_m * th.cos(), origin[2]];
                        (0.0, to_point(p))
                    })
                    .collect())
            }
        }
    }

    fn imagine_at(
        &self,
        real: &[Arc<PanoFrame>],
        parent: Option<&Arc<PanoFrame>>,
        position: Point3<f64>,
        seed: u64,
        splatter: &mut Splatter,
    ) -> Result<(ImaginedPano, Arc<PanoFrame>)> {
        let dev = Device::Cpu;
        let mut history = History::new(real.len() + 1);
        for f in real {
            history.push_frame(FrameKind::Real, Arc::clone(f))?;
        }
        if let Some(p) = parent {
            history.push_frame(FrameKind::Imagined, Arc::clone(p))?;
        }
        let pose = PanoPose::world_aligned(position)?;
        let guidance = history.render(&pose, splatter, Threads::Single)?;
        let structure = Structure::from_guidance(&guidance)?;
        let icfg = self.models.inpaint.config();
        let out = self.models.inpaint.forward(&structure_input(&[structure], icfg, seed, &dev)?)?;
        let mut probs = candle_nn::ops::softmax(&out.logits, 1)?;
        let mut room = None;
        if let (RoomRefinement::On, Some((model, w))) = (self.cfg.room, &self.models.room) {
            let r = model.forward(&probs, &out.depth)?.argmax(1)?.to_vec1::<u32>()?[0] as usize;
            probs = refine(&probs, &[r], w)?;
            room = Some(r);
        }
        let semantics = argmax_classes(&probs)?.remove(0);
        let (h, w) = (self.size.height(), self.size.width());
        let n = h * w;
        let rgb_in = guidance.rgb().map(<[u8]>::to_vec).unwrap_or_else(|| vec![0; 3 * n]);
        let mut planar = vec![0f32; 3 * n];
        for i in 0..n {
            for c in 0..3 {
                planar[c * n + i] = rgb_in[3 * i + c] as f32 / 255.0;
            }
        }
        let mask: Vec<f32> = guidance.valid().iter().map(|&v| if v { 1.0 } else { 0.0 }).collect();
        let cond = Conditioning::from_semantics(
            std::slice::from_ref(&semantics),
            &out.depth,
            Tensor::from_vec(planar, (1, 3, h, w), &dev)?,
            Tensor::from_vec(mask, (1, 1, h, w), &dev)?,
            icfg.classes,
        )?;
        let rgb_out = self.models.spade.forward(&cond)?.squeeze(0)?.flatten_all()?.to_vec1::<f32>()?;
        let mut rgb = vec![0u8; 3 * n];
        for i in 0..n {
            for c in 0..3 {
                rgb[3 * i + c] = (rgb_out[c * n + i].clamp(0.0, 1.0) * 255.0).round() as u8;
            }
        }
        let depth_m: Vec<f32> = out.depth.flatten_all()?.to_vec1::<f32>()?.iter().map(|d| d * DEPTH_SCALE_M).collect();
        let frame = PanoFrame::new(self.size, pose, depth_m.clone(), semantics.clone())?
            .with_channel(Channel::rgb(rgb.clone()))?;
        let pano = ImaginedPano { height: h, rgb, depth_m, semantics, guidance_valid: guidance.valid().to_vec(), room };
        Ok((pano, Arc::new(frame)))
    }
}

/// RGB in [0, 1] ⊕ depth / 10 m of a panorama, [1, 4, H, 2H]: the waypoint model's input.
pub fn rgbd_tensor(p: &ImaginedPano, device: &Device) -> Result<Tensor> {
    let n = p.height * 2 * p.height;
    if p.rgb.len() != 3 * n || p.depth_m.len() != n {
        return Err(ImagineError::LengthMismatch {
            what: "rgbd panorama",
            left: p.rgb.len() + p.depth_m.len(),
            right: 4 * n,
        });
    }
    let mut data = vec![0f32; 4 * n];
    for i in 0..n {
        for c in 0..3 {
            data[c * n + i] = p.rgb[3 * i + c] as f32 / 255.0;
        }
        data[3 * n + i] = (p.depth_m[i] / DEPTH_SCALE_M).clamp(0.0, 1.0);
    }
    Ok(Tensor::from_vec(data, (1, 4, p.height, 2 * p.height), device)?)
}

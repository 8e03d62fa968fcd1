//! DUET's pre-training inputs (TRAINING_SPEC §1.2–1.7) built from a world's annotated paths, its feature file
//! and the WordPiece vocabulary: one sample is a teacher-forced path prefix with its panoramas and global map,
//! and each task adds its labels (MLM masking, MRC masking, the SAP target, the OG target).

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap, HashSet};
use std::path::Path;
use std::sync::Arc;

use candle_core::{DType, Device, Tensor};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sali_agent::{Episode, TaskKind, load_episodes};
use sali_env::{NUM_VIEWS, heading_between, nearest_view, view_angles};
use sali_eval::{Connectivity, ScanGraph};
use sali_graph::{STOP_POS_FTS, pos_fts_row};
use sali_policy::BertTokenizer;
use sali_policy::FeatureFile;
use sali_policy::pretrain::{IGNORE_INDEX, PretrainBatch, Task, TaskLabels};
use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainError, io_err};
use crate::view_data::mix;

/// How samples are drawn and masked (DUET's values by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyDataConfig {
    /// R2R (MLM, MRC, SAP) or REVERIE (objects, OG too).
    pub task: TaskKind,
    /// Samples per batch.
    pub batch_size: usize,
    /// DUET's `TRAIN_MAX_STEP`: a longer REVERIE input path is cut to its first `max_steps` nodes + the end.
    pub max_steps: usize,
    /// Objects kept per viewpoint (REVERIE, DUET's `max_objects`).
    pub max_objects: usize,
    /// Instruction tokens kept (`max_txt_len`).
    pub max_txt_len: usize,
    /// MLM: probability that a token is chosen (then 80 % `[MASK]`, 10 % random, 10 % kept).
    pub mlm_mask_prob: f64,
    /// MRC: probability that a view token of the current node is masked.
    pub mrc_mask_prob: f64,
    /// R2R MRC and SAP, and REVERIE SAP: probability that the end node is the goal (`end_vp_pos_ratio`).
    pub end_pos_ratio: f64,
    /// REVERIE SAP: `end_pos_ratio + this` is the cumulative probability of a gt-path node that is no goal.
    pub neg_in_gt_path_ratio: f64,
}

impl PolicyDataConfig {
    /// DUET's sampling rules for `task`, batches of `batch_size`.
    pub fn new(task: TaskKind, batch_size: usize) -> Self {
        Self {
            task,
            batch_size,
            max_steps: 20,
            max_objects: 20,
            max_txt_len: 200,
            mlm_mask_prob: 0.15,
            mrc_mask_prob: 0.15,
            end_pos_ratio: 0.2,
            neg_in_gt_path_ratio: 0.4,
        }
    }

    /// The tasks DUET pre-trains with on this dataset.
    pub fn tasks(&self) -> Vec<Task> {
        match self.task {
            TaskKind::R2r => vec![Task::Mlm, Task::Mrc, Task::Sap],
            TaskKind::Reverie => vec![Task::Mlm, Task::Mrc, Task::Sap, Task::Og],
        }
    }
}

/// The ids MLM needs from a `vocab.txt`: `[MASK]` and the range of ordinary tokens random replacements draw
/// from (DUET's `[1996, 29611)` is bert-base's; here the first non-`[…]` token to the end).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MlmVocab {
    /// `[MASK]`.
    pub mask_id: u32,
    /// Random replacements are drawn from `random_range.0 .. random_range.1`.
    pub random_range: (u32, u32),
}

impl MlmVocab {
    /// Read the ids from a `vocab.txt` (id = line number).
    pub fn from_vocab_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
        let lines: Vec<&str> = text.lines().map(str::trim_end).collect();
        let bad = |m: &str| TrainError::Config(format!("{}: {m}", path.display()));
        let mask_id = lines.iter().position(|t| *t == "[MASK]").ok_or_else(|| bad("no [MASK] token"))?;
        let first =
            lines.iter().position(|t| !t.is_empty() && !is_special(t)).ok_or_else(|| bad("no ordinary token"))?;
        Ok(Self { mask_id: mask_id as u32, random_range: (first as u32, lines.len() as u32) })
    }
}

/// `[PAD]`, `[CLS]`, `[unused0]`, …
fn is_special(token: &str) -> bool {
    token.starts_with('[') && token.ends_with(']')
}

/// All-pairs shortest paths of one scan (DUET's pre-training uses true graph distances).
#[derive(Debug, Clone)]
struct ScanPaths {
    graph: ScanGraph,
    dist: Vec<Vec<f64>>,
    /// `pred[s][t]`: the node before `t` on the shortest path from `s` (`u32::MAX` at `s` or unreachable).
    pred: Vec<Vec<u32>>,
}

#[derive(PartialEq)]
struct Frontier(f64, u32);
impl Eq for Frontier {}
impl PartialOrd for Frontier {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Frontier {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on distance, then on node index, so ties resolve the same way every run.
        other.0.total_cmp(&self.0).then_with(|| other.1.cmp(&self.1))
    }
}

impl ScanPaths {
    fn new(graph: ScanGraph) -> Self {
        let n = graph.len();
        let mut dist = vec![vec![f64::INFINITY; n]; n];
        let mut pred = vec![vec![u32::MAX; n]; n];
        for s in 0..n {
            let (d, p) = (&mut dist[s], &mut pred[s]);
            d[s] = 0.0;
            let mut heap = BinaryHeap::from([Frontier(0.0, s as u32)]);
            while let Some(Frontier(du, u)) = heap.pop() {
                if du > d[u as usize] {
                    continue;
                }
                for &(v, w) in graph.neighbors(u) {
                    let alt = du + w;
                    if alt < d[v as usize] {
                        d[v as usize] = alt;
                        p[v as usize] = u;
                        heap.push(Frontier(alt, v));
                    }
                }
            }
        }
        Self { graph, dist, pred }
    }

    /// Nodes of the shortest path `s → t` (both included), `None` when unreachable.
    fn path(&self, s: u32, t: u32) -> Option<Vec<u32>> {
        let mut out = vec![t];
        let mut cur = t;
        while cur != s {
            cur = self.pred[s as usize][cur as usize];
            if cur == u32::MAX {
                return None;
            }
            out.push(cur);
        }
        out.reverse();
        Some(out)
    }

    fn hops(&self, s: u32, t: u32) -> usize {
        self.path(s, t).map_or(0, |p| p.len() - 1)
    }

    fn node(&self, scan: &str, vp: &str) -> Result<u32> {
        self.graph.index_of(vp).ok_or_else(|| TrainError::Config(format!("{scan}/{vp}: not in the navigation graph")))
    }
}

/// One panorama as DUET's `get_traj_pano_fts` lays it out in pre-training: candidates first (the feature of the
/// view each is seen in, its own direction), then the other views, then objects; angles in the world frame.
#[derive(Debug, Clone)]
struct Pano {
    vp: String,
    cands: Vec<u32>,
    cand_ids: Vec<String>,
    /// Discrete view of each candidate.
    cand_views: Vec<usize>,
    view_fts: Vec<f32>,
    /// The view each view token shows (its MRC target).
    view_ix: Vec<usize>,
    obj_fts: Vec<f32>,
    obj_ids: Vec<String>,
    loc: Vec<[f32; 7]>,
    nav: Vec<i64>,
}

impl Pano {
    fn view_len(&self) -> usize {
        self.view_ix.len()
    }
    fn len(&self) -> usize {
        self.nav.len()
    }
}

fn loc_row(heading: f64, elevation: f64, boxes: [f32; 3]) -> [f32; 7] {
    let (h, e) = (heading as f32, elevation as f32);
    [h.sin(), h.cos(), e.sin(), e.cos(), boxes[0], boxes[1], boxes[2]]
}

/// Where a sample's input path ends (DUET's `end_vp_type`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum EndVp {
    Pos,
    NegInGtPath,
    NegOthers,
}

/// One sample before collation.
struct Sample {
    txt: Vec<i64>,
    txt_labels: Vec<i64>,
    path: Vec<u32>,
    panos: Vec<Pano>,
    gmap: Vec<Option<u32>>,
    gmap_ids: Vec<Option<String>>,
    gmap_step_ids: Vec<i64>,
    gmap_visited: Vec<bool>,
    gmap_pos: Vec<[f32; 7]>,
    gmap_dists: Vec<Vec<f32>>,
    vp_pos: Vec<[f32; 14]>,
    sap: (i64, i64),
    og: i64,
    mrc_masks: Vec<bool>,
    mrc_probs: Vec<f32>,
}

/// The pre-training samples of one split: its episodes, their scans' shortest paths, the feature file.
pub struct PolicyData {
    cfg: PolicyDataConfig,
    split: String,
    episodes: Vec<Episode>,
    tokens: Vec<Vec<u32>>,
    /// REVERIE: the nodes from which each episode's target object is visible (in the feature file).
    pos_vps: Vec<Vec<u32>>,
    scans: HashMap<String, ScanPaths>,
    features: Arc<FeatureFile>,
    vocab: MlmVocab,
    semantic_classes: usize,
    seed: u64,
}

impl std::fmt::Debug for PolicyData {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyData").field("split", &self.split).field("episodes", &self.episodes.len()).finish()
    }
}

impl PolicyData {
    /// The episodes of `split` of the world in `world` (`connectivity/`, `r2r/` or `reverie/`), with `features`
    /// (a feature file of that world holding view semantics, the MRC target) and the tokenizer's `vocab.txt`.
    ///
    /// Typed errors: a split without episodes, an episode whose scan, path or viewpoints the graph or the feature
    /// file lacks, a feature file without semantic histograms, a config that cannot draw a batch.
    pub fn open(
        world: &Path,
        split: &str,
        features: Arc<FeatureFile>,
        vocab_path: &Path,
        cfg: PolicyDataConfig,
        seed: u64,
    ) -> Result<Self> {
        if cfg.batch_size == 0 || cfg.max_steps == 0 || cfg.max_txt_len < 2 {
            return Err(TrainError::Config("batch_size, max_steps must be positive, max_txt_len >= 2".into()));
        }
        for (name, p) in [("mlm_mask_prob", cfg.mlm_mask_prob), ("mrc_mask_prob", cfg.mrc_mask_prob)] {
            if !(0.0..=1.0).contains(&p) {
                return Err(TrainError::Config(format!("{name} {p} is not a probability")));
            }
        }
        if !(cfg.end_pos_ratio >= 0.0
            && cfg.neg_in_gt_path_ratio >= 0.0
            && cfg.end_pos_ratio + cfg.neg_in_gt_path_ratio <= 1.0)
        {
            return Err(TrainError::Config("end_pos_ratio + neg_in_gt_path_ratio must lie in [0, 1]".into()));
        }
        let episodes = load_episodes(world, cfg.task, split)?;
        let tokenizer = BertTokenizer::from_vocab_file(vocab_path, cfg.max_txt_len)?;
        let vocab = MlmVocab::from_vocab_file(vocab_path)?;
        let connectivity = Connectivity::load_all(&world.join("connectivity"))?;
        let mut scans = HashMap::new();
        for ep in &episodes {
            if !scans.contains_key(&ep.scan) {
                let graph = connectivity.graph(&ep.scan).map_err(|_| {
                    TrainError::Config(format!("{}: scan {} has no connectivity", ep.instr_id, ep.scan))
                })?;
                scans.insert(ep.scan.clone(), ScanPaths::new(graph.clone()));
            }
        }
        // Every viewpoint a sample can reach must have features (REVERIE's negatives are any house node).
        let mut semantic_classes = None;
        for (scan, paths) in &scans {
            for n in 0..paths.graph.len() as u32 {
                let vp = paths.graph.id(n);
                if !features.contains(scan, vp) {
                    return Err(TrainError::Config(format!("feature file has no row for {scan}/{vp}")));
                }
            }
            if semantic_classes.is_none() {
                let sem = features
                    .view_semantics(scan, paths.graph.id(0))?
                    .ok_or_else(|| TrainError::Config("feature file has no view semantics (the MRC target)".into()))?;
                semantic_classes = Some(sem.dim(1)?);
            }
        }
        let tokens = episodes.iter().map(|e| tokenizer.encode(&e.instruction)).collect::<sali_policy::Result<_>>()?;
        let mut pos_vps = Vec::with_capacity(episodes.len());
        // Per scan, the object ids each node's panorama holds (read once; REVERIE only).
        let mut objects_at: HashMap<String, Vec<Vec<String>>> = HashMap::new();
        for ep in &episodes {
            let paths = &scans[&ep.scan];
            for vp in &ep.path {
                paths.node(&ep.scan, vp)?;
            }
            if ep.path.is_empty() {
                return Err(TrainError::Config(format!("{}: empty path", ep.instr_id)));
            }
            let mut pos = vec![];
            if let (TaskKind::Reverie, Some(obj)) = (cfg.task, &ep.obj_id) {
                if !objects_at.contains_key(&ep.scan) {
                    let ids = (0..paths.graph.len() as u32)
                        .map(|n| {
                            let mut ids = features.object_features(&ep.scan, paths.graph.id(n))?.ids;
                            ids.truncate(cfg.max_objects);
                            Ok(ids)
                        })
                        .collect::<Result<Vec<_>>>()?;
                    objects_at.insert(ep.scan.clone(), ids);
                }
                let at = &objects_at[&ep.scan];
                pos = (0..at.len() as u32).filter(|&n| at[n as usize].iter().any(|id| id == obj)).collect();
                if pos.is_empty() {
                    // The object's features are missing: the annotated goal stands in for DUET's `pos_vps`.
                    pos.push(paths.node(&ep.scan, ep.path.last().map_or("", String::as_str))?);
                }
            }
            pos_vps.push(pos);
        }
        Ok(Self {
            cfg,
            split: split.to_owned(),
            episodes,
            tokens,
            pos_vps,
            scans,
            features,
            vocab,
            semantic_classes: semantic_classes.unwrap_or(0),
            seed,
        })
    }

    /// The split's episodes.
    pub fn episodes(&self) -> &[Episode] {
        &self.episodes
    }

    /// The split name.
    pub fn split(&self) -> &str {
        &self.split
    }

    /// `D` of the feature file.
    pub fn feature_size(&self) -> usize {
        self.features.feature_size()
    }

    /// Classes of the view semantic histograms (the MRC target's width).
    pub fn semantic_classes(&self) -> usize {
        self.semantic_classes
    }

    /// The sampling configuration.
    pub fn config(&self) -> &PolicyDataConfig {
        &self.cfg
    }

    /// Episodes of the `draw`-th batch of `task`: consecutive items of per-task shuffled epochs (DUET's restarting
    /// shuffled DataLoader, one per task).
    pub fn draw_episodes(&self, task: Task, draw: u64) -> Vec<usize> {
        let n = self.episodes.len() as u64;
        let b = self.cfg.batch_size as u64;
        let mut out = Vec::with_capacity(b as usize);
        let mut cached: Option<(u64, Vec<usize>)> = None;
        for k in draw * b..(draw + 1) * b {
            let (epoch, pos) = (k / n, (k % n) as usize);
            if cached.as_ref().is_none_or(|(e, _)| *e != epoch) {
                let mut rng = ChaCha8Rng::seed_from_u64(mix(mix(self.seed, task_code(task)), epoch));
                let mut perm: Vec<usize> = (0..n as usize).collect();
                for i in (1..perm.len()).rev() {
                    perm.swap(i, rng.random_range(0..=i));
                }
                cached = Some((epoch, perm));
            }
            out.push(cached.as_ref().map_or(0, |(_, p)| p[pos]));
        }
        out
    }

    /// The `draw`-th batch of `task` (same seed ⇒ same batch).
    pub fn batch(&self, task: Task, draw: u64) -> Result<PretrainBatch> {
        let episodes = self.draw_episodes(task, draw);
        let mut rng = ChaCha8Rng::seed_from_u64(mix(mix(self.seed ^ 0x5a5a, task_code(task)), draw));
        self.collate(task, &episodes, &mut rng)
    }

    /// Fixed batches of `task` over `max_episodes` episodes spread evenly over the split, in order (validation),
    /// each sample's random choices seeded by the data seed.
    pub fn fixed_batches(&self, task: Task, max_episodes: usize) -> Result<Vec<PretrainBatch>> {
        let all = crate::policy_finetune::spread_episodes((0..self.episodes.len()).collect(), max_episodes);
        let mut rng = ChaCha8Rng::seed_from_u64(mix(self.seed, u64::MAX - task_code(task)));
        all.chunks(self.cfg.batch_size).map(|chunk| self.collate(task, chunk, &mut rng)).collect()
    }

    fn collate(&self, task: Task, episodes: &[usize], rng: &mut ChaCha8Rng) -> Result<PretrainBatch> {
        if task == Task::Og && self.cfg.task != TaskKind::Reverie {
            return Err(TrainError::Config("OG needs REVERIE episodes (objects)".into()));
        }
        let samples = episodes.iter().map(|&e| self.sample(task, e, rng)).collect::<Result<Vec<_>>>()?;
        collate(task, &samples, self.features.feature_size(), self.semantic_classes, self.cfg.task)
    }

    /// The panorama of `node` (pre-training layout, world frame).
    fn pano(&self, scan: &str, paths: &ScanPaths, node: u32) -> Result<Pano> {
        let vp = paths.graph.id(node);
        let views = self.features.view_features(scan, vp)?.to_vec2::<f32>()?;
        let from = paths.graph.position(node);
        let mut p = Pano {
            vp: vp.to_owned(),
            cands: vec![],
            cand_ids: vec![],
            cand_views: vec![],
            view_fts: vec![],
            view_ix: vec![],
            obj_fts: vec![],
            obj_ids: vec![],
            loc: vec![],
            nav: vec![],
        };
        let mut used = HashSet::new();
        for &(n, _) in paths.graph.neighbors(node) {
            let to = paths.graph.position(n);
            let heading = heading_between(from, to);
            let elevation = (to[2] - from[2]).atan2((to[0] - from[0]).hypot(to[1] - from[1]));
            let view = nearest_view(heading, elevation);
            used.insert(view);
            p.cands.push(n);
            p.cand_ids.push(paths.graph.id(n).to_owned());
            p.cand_views.push(view);
            p.view_fts.extend_from_slice(&views[view]);
            p.view_ix.push(view);
            p.loc.push(loc_row(heading, elevation, [1.0; 3]));
            p.nav.push(1);
        }
        for (ix, row) in views.iter().enumerate().take(NUM_VIEWS) {
            if used.contains(&ix) {
                continue;
            }
            let (h, e) = view_angles(ix);
            p.view_fts.extend_from_slice(row);
            p.view_ix.push(ix);
            p.loc.push(loc_row(h, e, [1.0; 3]));
            p.nav.push(0);
        }
        if self.cfg.task == TaskKind::Reverie {
            let objects = self.features.object_features(scan, vp)?;
            let k = objects.len().min(self.cfg.max_objects);
            if k > 0 {
                let fts = objects.features.narrow(0, 0, k)?.to_vec2::<f32>()?;
                let loc = objects.loc_fts(0.0, 0.0, &Device::Cpu)?.narrow(0, 0, k)?.to_vec2::<f32>()?;
                for (f, l) in fts.iter().zip(&loc) {
                    p.obj_fts.extend_from_slice(f);
                    let mut row = [0f32; 7];
                    row.copy_from_slice(l);
                    p.loc.push(row);
                    p.nav.push(2);
                }
                p.obj_ids = objects.ids[..k].to_vec();
            }
        }
        Ok(p)
    }

    fn end_type(&self, task: Task, rng: &mut ChaCha8Rng) -> EndVp {
        let sap_mix = |rng: &mut ChaCha8Rng| {
            let r: f64 = rng.random();
            if r < self.cfg.end_pos_ratio {
                EndVp::Pos
            } else if r < self.cfg.end_pos_ratio + self.cfg.neg_in_gt_path_ratio {
                EndVp::NegInGtPath
            } else {
                EndVp::NegOthers
            }
        };
        match (task, self.cfg.task) {
            (Task::Mlm | Task::Og, _) | (Task::Mrc, TaskKind::Reverie) => EndVp::Pos,
            (Task::Mrc, TaskKind::R2r) => {
                if rng.random::<f64>() < self.cfg.end_pos_ratio {
                    EndVp::Pos
                } else {
                    EndVp::NegInGtPath
                }
            }
            (Task::Sap, _) => sap_mix(rng),
        }
    }

    /// The input path of episode `e` ending as `end` says, and (R2R) the index it ends at on the annotated path.
    fn input_path(&self, e: usize, end: EndVp, rng: &mut ChaCha8Rng) -> Result<(Vec<u32>, Option<usize>)> {
        let ep = &self.episodes[e];
        let paths = &self.scans[&ep.scan];
        let gt: Vec<u32> = ep.path.iter().map(|v| paths.node(&ep.scan, v)).collect::<Result<_>>()?;
        match self.cfg.task {
            TaskKind::R2r => {
                // R2R: both negatives are a uniform node of path[..len-1].
                let end_idx =
                    if end == EndVp::Pos || gt.len() == 1 { gt.len() - 1 } else { rng.random_range(0..gt.len() - 1) };
                Ok((gt[..=end_idx].to_vec(), Some(end_idx)))
            }
            TaskKind::Reverie => {
                let pos = &self.pos_vps[e];
                let pick = |v: &[u32], rng: &mut ChaCha8Rng| v[rng.random_range(0..v.len())];
                let neg_gt: Vec<u32> = gt.iter().copied().filter(|n| !pos.contains(n)).collect();
                let end_vp = match end {
                    EndVp::NegInGtPath if !neg_gt.is_empty() => pick(&neg_gt, rng),
                    EndVp::NegOthers => {
                        let others: Vec<u32> =
                            (0..paths.graph.len() as u32).filter(|n| !pos.contains(n) && !gt.contains(n)).collect();
                        if others.is_empty() { pick(pos, rng) } else { pick(&others, rng) }
                    }
                    _ => pick(pos, rng),
                };
                let mut path = paths.path(gt[0], end_vp).ok_or_else(|| {
                    TrainError::Config(format!(
                        "{}: {} unreachable from the start",
                        ep.instr_id,
                        paths.graph.id(end_vp)
                    ))
                })?;
                if path.len() > self.cfg.max_steps {
                    path.truncate(self.cfg.max_steps);
                    path.push(end_vp);
                }
                Ok((path, None))
            }
        }
    }

    fn sample(&self, task: Task, e: usize, rng: &mut ChaCha8Rng) -> Result<Sample> {
        let ep = &self.episodes[e];
        let paths = &self.scans[&ep.scan];
        let end = self.end_type(task, rng);
        let (path, end_idx) = self.input_path(e, end, rng)?;
        let panos: Vec<Pano> = path.iter().map(|&n| self.pano(&ep.scan, paths, n)).collect::<Result<_>>()?;
        let cur = *path.last().unwrap_or(&0);
        // `get_cur_angle`: the start heading on a one-node path, else the view the last hop was seen in.
        let (cur_heading, cur_elevation) = if path.len() < 2 {
            (ep.heading, 0.0)
        } else {
            let prev = &panos[panos.len() - 2];
            match prev.cands.iter().position(|&c| c == cur) {
                Some(k) => view_angles(prev.cand_views[k]),
                None => {
                    // A path cut to `max_steps` + the end jumps to the end: face the view towards it.
                    let (from, to) = (paths.graph.position(path[path.len() - 2]), paths.graph.position(cur));
                    let elevation = (to[2] - from[2]).atan2((to[0] - from[0]).hypot(to[1] - from[1]));
                    view_angles(nearest_view(heading_between(from, to), elevation))
                }
            }
        };
        // `get_gmap_inputs`: [None] + visited (path order, step id = last visit + 1) + unvisited (first seen).
        let mut visited: Vec<(u32, i64)> = vec![];
        let mut unvisited: Vec<u32> = vec![];
        for (t, (&vp, pano)) in path.iter().zip(&panos).enumerate() {
            match visited.iter_mut().find(|(v, _)| *v == vp) {
                Some(slot) => slot.1 = t as i64 + 1,
                None => visited.push((vp, t as i64 + 1)),
            }
            unvisited.retain(|&u| u != vp);
            for &c in &pano.cands {
                if !visited.iter().any(|(v, _)| *v == c) && !unvisited.contains(&c) {
                    unvisited.push(c);
                }
            }
        }
        let mut gmap: Vec<Option<u32>> = vec![None];
        gmap.extend(visited.iter().map(|(v, _)| Some(*v)));
        gmap.extend(unvisited.iter().map(|&u| Some(u)));
        let mut gmap_step_ids = vec![0i64];
        gmap_step_ids.extend(visited.iter().map(|(_, s)| *s));
        gmap_step_ids.extend(std::iter::repeat_n(0, unvisited.len()));
        let mut gmap_visited = vec![false];
        gmap_visited.extend(std::iter::repeat_n(true, visited.len()));
        gmap_visited.extend(std::iter::repeat_n(false, unvisited.len()));
        let pos_of = |n: u32| {
            pos_fts_row(
                paths.graph.position(cur),
                paths.graph.position(n),
                cur_heading,
                cur_elevation,
                paths.dist[cur as usize][n as usize],
                paths.hops(cur, n),
            )
        };
        let gmap_pos: Vec<[f32; 7]> = gmap.iter().map(|g| g.map_or(STOP_POS_FTS, pos_of)).collect();
        let gmap_dists: Vec<Vec<f32>> = gmap
            .iter()
            .map(|a| {
                gmap.iter()
                    .map(|b| match (a, b) {
                        (Some(a), Some(b)) => paths.dist[*a as usize][*b as usize] as f32,
                        _ => 0.0,
                    })
                    .collect()
            })
            .collect();
        let last = &panos[panos.len() - 1];
        // `get_vp_pos_fts`: [:7] the start seen from here on every slot, [7:] each candidate.
        let start_pos = pos_of(path[0]);
        let mut vp_pos = vec![[0f32; 14]; 1 + last.len()];
        for (j, row) in vp_pos.iter_mut().enumerate() {
            row[..7].copy_from_slice(&start_pos);
            if j >= 1 && j <= last.cands.len() {
                row[7..].copy_from_slice(&pos_of(last.cands[j - 1]));
            }
        }

        let mut sample = Sample {
            txt: self.tokens[e].iter().map(|&t| i64::from(t)).collect(),
            txt_labels: vec![],
            path,
            panos,
            gmap_ids: gmap.iter().map(|g| g.map(|n| paths.graph.id(n).to_owned())).collect(),
            gmap,
            gmap_step_ids,
            gmap_visited,
            gmap_pos,
            gmap_dists,
            vp_pos,
            sap: (IGNORE_INDEX, IGNORE_INDEX),
            og: IGNORE_INDEX,
            mrc_masks: vec![],
            mrc_probs: vec![],
        };
        match task {
            Task::Mlm => self.mask_words(&mut sample, rng),
            Task::Mrc => self.mask_views(&ep.scan, paths, &mut sample, rng)?,
            Task::Sap => sample.sap = self.sap_labels(e, &sample, end_idx),
            Task::Og => {
                let ids = &sample.panos[sample.panos.len() - 1].obj_ids;
                sample.og =
                    ep.obj_id.as_ref().and_then(|o| ids.iter().position(|i| i == o)).map_or(IGNORE_INDEX, |k| k as i64);
            }
        }
        Ok(sample)
    }

    /// DUET's `random_word`: every token (`[CLS]`/`[SEP]` too) chosen with p; 80 % `[MASK]`, 10 % random, 10 %
    /// kept; labels -1 elsewhere; if none is chosen, token 0 is masked.
    fn mask_words(&self, s: &mut Sample, rng: &mut ChaCha8Rng) {
        let (lo, hi) = self.vocab.random_range;
        let mask = i64::from(self.vocab.mask_id);
        s.txt_labels = vec![-1; s.txt.len()];
        for (tok, label) in s.txt.iter_mut().zip(s.txt_labels.iter_mut()) {
            let p: f64 = rng.random();
            if p < self.cfg.mlm_mask_prob {
                let p = p / self.cfg.mlm_mask_prob;
                *label = *tok;
                if p < 0.8 {
                    *tok = mask;
                } else if p < 0.9 {
                    *tok = i64::from(rng.random_range(lo..hi));
                }
            }
        }
        if s.txt_labels.iter().all(|&l| l == -1) && !s.txt.is_empty() {
            s.txt_labels[0] = s.txt[0];
            s.txt[0] = mask;
        }
    }

    /// MRC on the current node's view tokens: each masked with p (at least one), its input feature zeroed; the
    /// target is the normalised semantic histogram of the view the token shows.
    fn mask_views(&self, scan: &str, paths: &ScanPaths, s: &mut Sample, rng: &mut ChaCha8Rng) -> Result<()> {
        let cur = *s.path.last().unwrap_or(&0);
        let sem = self.features.view_semantics(scan, paths.graph.id(cur))?.ok_or_else(|| {
            TrainError::Config(format!("{scan}/{}: no view semantics (the MRC target)", paths.graph.id(cur)))
        })?;
        let sem = sem.to_vec2::<f32>()?;
        let last = s.panos.len() - 1;
        let pano = &mut s.panos[last];
        let n = pano.view_len();
        let mut masks: Vec<bool> = (0..n).map(|_| rng.random::<f64>() < self.cfg.mrc_mask_prob).collect();
        if !masks.iter().any(|&m| m) && n > 0 {
            masks[rng.random_range(0..n)] = true;
        }
        let d = self.features.feature_size();
        for (j, &m) in masks.iter().enumerate() {
            if m {
                pano.view_fts[j * d..(j + 1) * d].fill(0.0);
            }
        }
        for &ix in &pano.view_ix {
            let row = &sem[ix];
            let total: f32 = row.iter().sum();
            // An empty histogram stays all-zero: its KL term is then 0 (DUET's targets always sum to 1).
            s.mrc_probs.extend(row.iter().map(|&v| if total > 0.0 { v / total } else { 0.0 }));
        }
        s.mrc_masks = masks;
        Ok(())
    }

    /// SAP's (global, local) labels: R2R the next node of the annotated path (0 at its end); REVERIE stop at a node
    /// seeing the object, else the unvisited map node (the candidate, for local) on the shortest way to one.
    fn sap_labels(&self, e: usize, s: &Sample, end_idx: Option<usize>) -> (i64, i64) {
        let ep = &self.episodes[e];
        let paths = &self.scans[&ep.scan];
        let cur = *s.path.last().unwrap_or(&0);
        let cands = &s.panos[s.panos.len() - 1].cands;
        let gmap_index = |n: u32| s.gmap.iter().position(|g| *g == Some(n)).map_or(IGNORE_INDEX, |k| k as i64);
        let cand_index = |n: u32| cands.iter().position(|&c| c == n).map_or(IGNORE_INDEX, |k| k as i64 + 1);
        match (self.cfg.task, end_idx) {
            (TaskKind::R2r, Some(end_idx)) => {
                if end_idx + 1 >= ep.path.len() {
                    return (0, 0);
                }
                match paths.graph.index_of(&ep.path[end_idx + 1]) {
                    Some(next) => (gmap_index(next), cand_index(next)),
                    None => (IGNORE_INDEX, IGNORE_INDEX),
                }
            }
            _ => {
                let pos = &self.pos_vps[e];
                if pos.contains(&cur) {
                    return (0, 0);
                }
                let cost = |v: u32| {
                    let d = &paths.dist;
                    pos.iter()
                        .map(|&p| d[cur as usize][v as usize] + d[v as usize][p as usize])
                        .fold(f64::INFINITY, f64::min)
                };
                let argmin = |items: &mut dyn Iterator<Item = (usize, u32)>| {
                    let mut best: Option<(usize, f64)> = None;
                    for (k, v) in items {
                        let c = cost(v);
                        if best.is_none_or(|(_, b)| c < b) {
                            best = Some((k, c));
                        }
                    }
                    best.map_or(IGNORE_INDEX, |(k, _)| k as i64)
                };
                let global = argmin(
                    &mut s
                        .gmap
                        .iter()
                        .enumerate()
                        .skip(1)
                        .filter(|(k, _)| !s.gmap_visited[*k])
                        .filter_map(|(k, g)| g.map(|g| (k, g))),
                );
                let local = argmin(&mut cands.iter().copied().enumerate());
                (global, if local == IGNORE_INDEX { local } else { local + 1 })
            }
        }
    }
}

fn task_code(task: Task) -> u64 {
    match task {
        Task::Mlm => 1,
        Task::Mrc => 2,
        Task::Sap => 3,
        Task::Og => 4,
    }
}

/// DUET's collate: pad and stack the samples' inputs under `PretrainBatch`'s names.
fn collate(task: Task, samples: &[Sample], d: usize, classes: usize, kind: TaskKind) -> Result<PretrainBatch> {
    let dev = Device::Cpu;
    let b = samples.len();
    let with_objects = kind == TaskKind::Reverie;
    let lt = samples.iter().map(|s| s.txt.len()).max().unwrap_or(0);
    let panos: Vec<&Pano> = samples.iter().flat_map(|s| &s.panos).collect();
    let n = panos.len();
    let lview = panos.iter().map(|p| p.view_len()).max().unwrap_or(0);
    let lobj = panos.iter().map(|p| p.obj_ids.len()).max().unwrap_or(0).max(1);
    let lp = panos.iter().map(|p| p.len()).max().unwrap_or(0);
    let lg = samples.iter().map(|s| s.gmap.len()).max().unwrap_or(0);
    let lvp = samples.iter().map(|s| s.vp_pos.len()).max().unwrap_or(0);

    let mut txt = vec![0i64; b * lt];
    for (i, s) in samples.iter().enumerate() {
        txt[i * lt..][..s.txt.len()].copy_from_slice(&s.txt);
    }
    let (mut view_fts, mut obj_fts) = (vec![0f32; n * lview * d], vec![0f32; n * lobj * d]);
    let (mut loc, mut nav) = (vec![0f32; n * lp * 7], vec![0i64; n * lp]);
    for (r, p) in panos.iter().enumerate() {
        view_fts[r * lview * d..][..p.view_fts.len()].copy_from_slice(&p.view_fts);
        obj_fts[r * lobj * d..][..p.obj_fts.len()].copy_from_slice(&p.obj_fts);
        for (j, row) in p.loc.iter().enumerate() {
            loc[(r * lp + j) * 7..][..7].copy_from_slice(row);
        }
        nav[r * lp..][..p.nav.len()].copy_from_slice(&p.nav);
    }
    let (mut step_ids, mut pos, mut dists) = (vec![0i64; b * lg], vec![0f32; b * lg * 7], vec![0f32; b * lg * lg]);
    let mut vp_pos = vec![0f32; b * lvp * 14];
    for (i, s) in samples.iter().enumerate() {
        step_ids[i * lg..][..s.gmap_step_ids.len()].copy_from_slice(&s.gmap_step_ids);
        for (k, row) in s.gmap_pos.iter().enumerate() {
            pos[(i * lg + k) * 7..][..7].copy_from_slice(row);
        }
        for (k, row) in s.gmap_dists.iter().enumerate() {
            dists[(i * lg + k) * lg..][..row.len()].copy_from_slice(row);
        }
        for (j, row) in s.vp_pos.iter().enumerate() {
            vp_pos[(i * lvp + j) * 14..][..14].copy_from_slice(row);
        }
    }
    let labels = match task {
        Task::Mlm => TaskLabels::Mlm {
            txt_labels: samples
                .iter()
                .map(|s| (0..lt).map(|j| s.txt_labels.get(j).copied().unwrap_or(-1)).collect())
                .collect(),
        },
        Task::Mrc => {
            let lm = samples.iter().map(|s| s.mrc_masks.len()).max().unwrap_or(0);
            let mut probs = vec![0f32; b * lm * classes];
            for (i, s) in samples.iter().enumerate() {
                probs[i * lm * classes..][..s.mrc_probs.len()].copy_from_slice(&s.mrc_probs);
            }
            TaskLabels::Mrc {
                vp_view_mrc_masks: samples
                    .iter()
                    .map(|s| (0..lm).map(|j| s.mrc_masks.get(j).copied().unwrap_or(false)).collect())
                    .collect(),
                vp_view_probs: Tensor::from_vec(probs, (b, lm, classes), &dev)?,
                // Objects carry no class target in our feature files: REVERIE's MRC masks views only.
                vp_obj_mrc_masks: None,
                vp_obj_probs: None,
            }
        }
        Task::Sap => TaskLabels::Sap {
            global_act_labels: samples.iter().map(|s| s.sap.0).collect(),
            local_act_labels: samples.iter().map(|s| s.sap.1).collect(),
        },
        Task::Og => TaskLabels::Og { obj_labels: samples.iter().map(|s| s.og).collect() },
    };
    Ok(PretrainBatch {
        txt_ids: Tensor::from_vec(txt, (b, lt), &dev)?,
        txt_lens: samples.iter().map(|s| s.txt.len()).collect(),
        traj_view_img_fts: Tensor::from_vec(view_fts, (n, lview, d), &dev)?,
        traj_obj_img_fts: if with_objects { Some(Tensor::from_vec(obj_fts, (n, lobj, d), &dev)?) } else { None },
        traj_loc_fts: Tensor::from_vec(loc, (n, lp, 7), &dev)?,
        traj_nav_types: Tensor::from_vec(nav, (n, lp), &dev)?,
        traj_step_lens: samples.iter().map(|s| s.panos.len()).collect(),
        traj_vp_view_lens: panos.iter().map(|p| p.view_len()).collect(),
        traj_vp_obj_lens: if with_objects { Some(panos.iter().map(|p| p.obj_ids.len()).collect()) } else { None },
        traj_vpids: samples.iter().map(|s| s.panos.iter().map(|p| p.vp.clone()).collect()).collect(),
        traj_cand_vpids: samples.iter().map(|s| s.panos.iter().map(|p| p.cand_ids.clone()).collect()).collect(),
        gmap_vpids: samples.iter().map(|s| s.gmap_ids.clone()).collect(),
        gmap_lens: samples.iter().map(|s| s.gmap.len()).collect(),
        gmap_step_ids: Tensor::from_vec(step_ids, (b, lg), &dev)?,
        gmap_pos_fts: Tensor::from_vec(pos, (b, lg, 7), &dev)?,
        gmap_pair_dists: Tensor::from_vec(dists, (b, lg, lg), &dev)?.to_dtype(DType::F32)?,
        gmap_visited_masks: samples
            .iter()
            .map(|s| (0..lg).map(|k| s.gmap_visited.get(k).copied().unwrap_or(false)).collect())
            .collect(),
        vp_pos_fts: Tensor::from_vec(vp_pos, (b, lvp, 14), &dev)?,
        labels,
    })
}

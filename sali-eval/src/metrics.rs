//! Scoring: per-item metrics and their means, under the official and DUET protocols.
//!
//! The two protocols differ in which ids they score, in how TL and SPL are computed and in what they refuse; see
//! [`Protocol`] and the crate docs. Both report nDTW, SDTW and CLS with DUET's definitions (`eval_utils.py`).

use std::sync::Arc;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::annotations::{Annotations, Instruction, ObjectVisibility, Task};
use crate::connectivity::{Connectivity, DijkstraWork, NodeIndex, ScanGraph};
use crate::error::{EvalError, Result};
use crate::numpy;
use crate::submission::{Prediction, Submission};
use rustc_hash::{FxHashMap, FxHashSet};

/// Success radius in metres; every comparison with it is strict (`<`).
pub const ERROR_MARGIN: f64 = 3.0;

/// Which evaluator to reproduce.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    /// Matterport3DSimulator `tasks/R2R/eval.py` (R2R) and REVERIE `eval_release.py`.
    ///
    /// Scores the expected ids (R2R: `{path_id}_{0,1,2}`), first duplicate wins, extra ids are ignored, a missing id
    /// aborts. TL is summed left to right; SPL divides by the graph distance start → goal. R2R refuses steps between
    /// viewpoints without an edge (unless `allow_jumps`); REVERIE's evaluator never checks adjacency.
    #[default]
    Official,
    /// VLN-DUET `eval_metrics` (`map_nav_src/{r2r,reverie}/env.py`).
    ///
    /// Scores every submitted item (duplicates counted, missing ids skipped, unknown ids refused). TL is numpy's sum
    /// of graph distances between consecutive viewpoints (jumps allowed); SPL divides by the annotated path length,
    /// floored at 0.01.
    Duet,
}

impl Protocol {
    /// Every protocol.
    pub const ALL: [Protocol; 2] = [Protocol::Official, Protocol::Duet];

    /// The lower-case name (`--protocol`, JSON).
    pub fn name(self) -> &'static str {
        match self {
            Protocol::Official => "official",
            Protocol::Duet => "duet",
        }
    }
}

impl std::str::FromStr for Protocol {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Protocol::ALL.into_iter().find(|p| p.name() == s).ok_or_else(|| format!("unknown protocol {s:?}"))
    }
}

/// Options of one evaluation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EvalConfig {
    /// The evaluator to reproduce.
    pub protocol: Protocol,
    /// Under the official R2R protocol, charge the graph distance for steps between non-adjacent viewpoints instead of
    /// refusing them (DUET always does).
    pub allow_jumps: bool,
}

/// Scores of one instruction. Rates are 0 or 1; lengths in metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ItemScore {
    /// Instruction id.
    pub instr_id: String,
    /// Scan id.
    pub scan: String,
    /// Graph distance from the final viewpoint to the goal (the annotated path's end).
    pub nav_error: f64,
    /// Graph distance to the goal from the trajectory viewpoint nearest to it.
    pub oracle_error: f64,
    /// Length walked (TL): graph distances between consecutive viewpoints, summed as the protocol does.
    pub trajectory_length: f64,
    /// Graph distance start → goal (the official SPL denominator).
    pub shortest_path_length: f64,
    /// Length of the annotated path (DUET's SPL denominator).
    pub gt_length: f64,
    /// R2R: `nav_error < 3`; REVERIE: the target is visible from the final viewpoint.
    pub success: f64,
    /// R2R: `oracle_error < 3`; REVERIE: the target is visible from some trajectory viewpoint.
    pub oracle_success: f64,
    /// Success weighted by path length, with the protocol's denominator.
    pub spl: f64,
    /// Dynamic time warping cost against the annotated path.
    pub dtw: f64,
    /// `exp(-dtw / (3 |R|))`.
    pub ndtw: f64,
    /// `success * ndtw`.
    pub sdtw: f64,
    /// Coverage weighted by length score.
    pub cls: f64,
    /// Viewpoints in the trajectory minus one.
    pub steps: f64,
    /// Agent decisions minus one (DUET segments).
    pub action_steps: f64,
    /// REVERIE: the predicted object is the target.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rgs: Option<f64>,
    /// REVERIE: `rgs` weighted by path length.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rgspl: Option<f64>,
}

/// Means over the scored items. Rates are fractions in [0, 1] under both protocols.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Items scored.
    pub n: usize,
    /// Trajectory length (TL), metres.
    pub tl: f64,
    /// Navigation error (NE), metres.
    pub ne: f64,
    /// Oracle navigation error, metres.
    pub oracle_error: f64,
    /// Success rate (SR).
    pub sr: f64,
    /// Oracle success rate (OSR).
    pub osr: f64,
    /// Success weighted by path length (SPL).
    pub spl: f64,
    /// Normalised dynamic time warping.
    pub ndtw: f64,
    /// Success weighted nDTW.
    pub sdtw: f64,
    /// Coverage weighted by length score.
    pub cls: f64,
    /// REVERIE remote grounding success.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rgs: Option<f64>,
    /// REVERIE RGS weighted by path length.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rgspl: Option<f64>,
    /// Mean viewpoints per trajectory minus one.
    pub steps: f64,
    /// Mean agent decisions minus one.
    pub action_steps: f64,
}

/// Something the evaluator tolerated, as the reproduced evaluator does, but a user should know.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Warning {
    /// An id submitted more than once: the official protocol keeps the first, DUET counts each.
    Duplicate { instr_id: String, protocol: Protocol },
    /// A submitted id the official evaluator does not expect (ignored).
    Extra { instr_id: String },
    /// An id DUET could score that the submission lacks (skipped).
    Missing { instr_id: String },
}

impl std::fmt::Display for Warning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Warning::Duplicate { instr_id, protocol: Protocol::Official } => {
                write!(f, "instruction {instr_id} submitted more than once: the first occurrence is scored")
            }
            Warning::Duplicate { instr_id, protocol: Protocol::Duet } => {
                write!(f, "instruction {instr_id} submitted more than once: every occurrence is scored (DUET)")
            }
            Warning::Extra { instr_id } => {
                write!(f, "instruction {instr_id} is not expected: ignored")
            }
            Warning::Missing { instr_id } => write!(f, "instruction {instr_id} has no trajectory: skipped (DUET)"),
        }
    }
}

/// The outcome of one evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Task of the annotations.
    pub task: Task,
    /// Protocol used.
    pub protocol: Protocol,
    /// Means.
    pub summary: Summary,
    /// Per-item scores in scoring order (submission order).
    pub items: Vec<ItemScore>,
    /// Tolerated irregularities.
    pub warnings: Vec<Warning>,
}

/// Scores submissions against annotations on navigation graphs.
#[derive(Debug, Clone, Copy)]
pub struct Evaluator<'a> {
    connectivity: &'a Connectivity,
    annotations: &'a Annotations,
    visibility: Option<&'a ObjectVisibility>,
}

/// A selected item whose ids all resolved; its viewpoints are node indices in [`Selection::nodes`].
struct Resolved<'a> {
    prediction: &'a Prediction,
    gt: &'a Instruction,
    /// Index of its scan in [`Selection::graphs`].
    scan: u32,
    /// `nodes[path.0..path.1]`: the trajectory.
    path: (u32, u32),
    /// `nodes[reference.0..reference.1]`: the annotated path (shared by the instructions of one episode).
    reference: (u32, u32),
}

/// The resolved items with the node indices of their trajectories and annotated paths in one list, so that
/// resolving allocates per scan and per episode, not per item.
#[derive(Default)]
struct Selection<'a> {
    items: Vec<Resolved<'a>>,
    graphs: Vec<&'a ScanGraph>,
    nodes: Vec<NodeIndex>,
    /// Scan id -> index in `graphs`.
    scan_index: FxHashMap<&'a str, u32>,
    /// Annotated path (by the address of the episode's shared `Arc`) -> its scan and node range.
    references: FxHashMap<usize, (u32, (u32, u32))>,
}

impl Selection<'_> {
    fn path(&self, r: &Resolved<'_>) -> &[NodeIndex] {
        &self.nodes[r.path.0 as usize..r.path.1 as usize]
    }

    fn reference(&self, r: &Resolved<'_>) -> &[NodeIndex] {
        &self.nodes[r.reference.0 as usize..r.reference.1 as usize]
    }
}

/// Distances from the sources an evaluation needs in one scan: `d[a][b]` is `rows[row_of[a] * n + b]`, with
/// `row_of[a] == u32::MAX` when `a` is not a source.
struct Distances {
    n: usize,
    row_of: Vec<u32>,
    rows: Vec<f64>,
}

impl Distances {
    fn d(&self, a: NodeIndex, b: NodeIndex) -> f64 {
        self.rows[self.row_of[a as usize] as usize * self.n + b as usize]
    }
}

/// Per-thread buffers of item scoring.
#[derive(Default)]
struct Scratch {
    steps: Vec<f64>,
    gt_steps: Vec<f64>,
    prev: Vec<f64>,
    cur: Vec<f64>,
    per_node: Vec<f64>,
}

impl<'a> Evaluator<'a> {
    /// An evaluator for R2R annotations, or for REVERIE ones with their object visibility.
    pub fn new(
        connectivity: &'a Connectivity,
        annotations: &'a Annotations,
        visibility: Option<&'a ObjectVisibility>,
    ) -> Self {
        Self { connectivity, annotations, visibility }
    }

    /// Score `submission`.
    pub fn evaluate(&self, submission: &Submission, config: &EvalConfig) -> Result<Report> {
        let task = self.annotations.task();
        if task == Task::Reverie && self.visibility.is_none() {
            return Err(EvalError::Format {
                path: "BBoxes.json".into(),
                message: "REVERIE scoring needs the object visibility file (--bboxes)".into(),
            });
        }
        let mut warnings = Vec::new();
        let mut sel = Selection::default();
        sel.items.reserve(submission.predictions.len());
        sel.nodes.reserve(16 * submission.predictions.len());
        match config.protocol {
            Protocol::Official => {
                let ids = self.annotations.official_ids();
                let mut expected = FxHashSet::with_capacity_and_hasher(ids.len(), Default::default());
                expected.extend(ids.iter().map(String::as_str));
                let mut remaining = expected.clone();
                for p in &submission.predictions {
                    if remaining.remove(p.instr_id.as_str()) {
                        self.resolve(p, config, &mut sel)?;
                    } else if expected.contains(p.instr_id.as_str()) {
                        warnings.push(Warning::Duplicate { instr_id: p.instr_id.clone(), protocol: config.protocol });
                    } else {
                        warnings.push(Warning::Extra { instr_id: p.instr_id.clone() });
                    }
                }
                if !remaining.is_empty() {
                    let missing: Vec<String> = self
                        .annotations
                        .official_ids()
                        .iter()
                        .filter(|id| remaining.contains(id.as_str()))
                        .cloned()
                        .collect();
                    return Err(EvalError::MissingInstructions {
                        count: missing.len(),
                        first: missing.into_iter().take(5).collect(),
                    });
                }
            }
            Protocol::Duet => {
                let scorable: FxHashSet<&str> = self.annotations.duet_ids().iter().map(String::as_str).collect();
                let mut seen = FxHashSet::default();
                for p in &submission.predictions {
                    if !scorable.contains(p.instr_id.as_str()) {
                        return Err(EvalError::UnknownInstruction { instr_id: p.instr_id.clone() });
                    }
                    if !seen.insert(p.instr_id.as_str()) {
                        warnings.push(Warning::Duplicate { instr_id: p.instr_id.clone(), protocol: config.protocol });
                    }
                    self.resolve(p, config, &mut sel)?;
                }
                for id in self.annotations.duet_ids() {
                    if !seen.contains(id.as_str()) {
                        warnings.push(Warning::Missing { instr_id: id.clone() });
                    }
                }
            }
        }
        if sel.items.is_empty() {
            return Err(EvalError::NothingToScore);
        }
        let distances = distances(&sel);
        let items = sel
            .items
            .par_iter()
            .map_init(Scratch::default, |scratch, r| {
                self.score_item(r, &sel, &distances[r.scan as usize], config.protocol, scratch)
            })
            .collect::<Result<Vec<_>>>()?;
        let summary = summarize(task, config.protocol, &items);
        Ok(Report { task, protocol: config.protocol, summary, items, warnings })
    }

    /// Check one item as the evaluators do, in their order: start, known viewpoints, then adjacency; append it to
    /// `sel`.
    fn resolve<'p>(&self, p: &'p Prediction, config: &EvalConfig, sel: &mut Selection<'p>) -> Result<()>
    where
        'a: 'p,
    {
        let task = self.annotations.task();
        let instr_id = &p.instr_id;
        if task == Task::Reverie && config.protocol == Protocol::Official && p.pred_obj_id.is_none() {
            return Err(EvalError::MissingObjectPrediction { instr_id: instr_id.clone() });
        }
        let gt = self
            .annotations
            .get(instr_id)
            .ok_or_else(|| EvalError::UnknownInstruction { instr_id: instr_id.clone() })?;
        // The episode's annotated path, when an earlier instruction of it resolved it already.
        let episode = Arc::as_ptr(&gt.path).cast::<String>() as usize;
        let known = sel.references.get(&episode).copied();
        let scan = match known {
            Some((scan, _)) => scan,
            None => match sel.scan_index.get(&*gt.scan) {
                Some(&scan) => scan,
                None => {
                    let graph = self.connectivity.graph(&gt.scan)?;
                    let scan = sel.graphs.len() as u32;
                    sel.graphs.push(graph);
                    sel.scan_index.insert(&gt.scan, scan);
                    scan
                }
            },
        };
        let graph = sel.graphs[scan as usize];
        let Some(first) = p.path.first() else {
            return Err(EvalError::EmptyTrajectory { instr_id: instr_id.clone() });
        };
        if *first != gt.path[0] {
            return Err(EvalError::StartMismatch {
                instr_id: instr_id.clone(),
                expected: gt.path[0].clone(),
                found: first.clone(),
            });
        }
        let lookup = |vp: &String| {
            graph.index_of(vp).ok_or_else(|| EvalError::UnknownViewpoint {
                instr_id: instr_id.clone(),
                scan: gt.scan.to_string(),
                viewpoint: vp.clone(),
            })
        };
        let reference = match known {
            Some((_, range)) => range,
            None => {
                let start = sel.nodes.len() as u32;
                for vp in gt.path.iter() {
                    let node = lookup(vp)?;
                    sel.nodes.push(node);
                }
                let range = (start, sel.nodes.len() as u32);
                sel.references.insert(episode, (scan, range));
                range
            }
        };
        let start = sel.nodes.len();
        for vp in &p.path {
            match lookup(vp) {
                Ok(node) => sel.nodes.push(node),
                Err(e) => {
                    sel.nodes.truncate(start);
                    return Err(e);
                }
            }
        }
        let path = &sel.nodes[start..];
        if task == Task::R2r && config.protocol == Protocol::Official && !config.allow_jumps {
            for (w, pair) in path.windows(2).enumerate() {
                if pair[0] != pair[1] && !graph.has_edge(pair[0], pair[1]) {
                    return Err(EvalError::NoEdge {
                        instr_id: instr_id.clone(),
                        scan: gt.scan.to_string(),
                        from: p.path[w].clone(),
                        to: p.path[w + 1].clone(),
                    });
                }
            }
        }
        if task == Task::Reverie && config.protocol == Protocol::Duet {
            let obj_id = gt.obj_id.as_deref().unwrap_or_default();
            if self.visibility.is_some_and(|v| v.viewpoints_seeing(&gt.scan, obj_id) == 0) {
                return Err(EvalError::InvisibleObject {
                    instr_id: instr_id.clone(),
                    scan: gt.scan.to_string(),
                    obj_id: obj_id.to_owned(),
                });
            }
        }
        let path = (start as u32, sel.nodes.len() as u32);
        sel.items.push(Resolved { prediction: p, gt, scan, path, reference });
        Ok(())
    }

    fn score_item(
        &self,
        r: &Resolved<'_>,
        sel: &Selection<'_>,
        dist: &Distances,
        protocol: Protocol,
        scratch: &mut Scratch,
    ) -> Result<ItemScore> {
        let task = self.annotations.task();
        let d = |a: NodeIndex, b: NodeIndex| dist.d(a, b);
        let path = sel.path(r);
        let reference = sel.reference(r);
        let start = reference[0];
        let goal = *reference.last().unwrap_or(&start);
        let last = *path.last().unwrap_or(&start);

        let nav_error = d(last, goal);
        // `_get_nearest`: the first strict minimum along the path.
        let mut oracle_error = d(path[0], goal);
        for &n in path {
            let e = d(n, goal);
            if e < oracle_error {
                oracle_error = e;
            }
        }
        let Scratch { steps, gt_steps, prev, cur, per_node } = scratch;
        steps.clear();
        steps.extend(path.windows(2).map(|w| d(w[0], w[1])));
        let trajectory_length = match protocol {
            Protocol::Official => numpy::sum_sequential(steps.iter().copied()),
            Protocol::Duet => numpy::sum(steps),
        };
        gt_steps.clear();
        gt_steps.extend(reference.windows(2).map(|w| d(w[0], w[1])));
        let gt_length = numpy::sum(gt_steps);
        let shortest_path_length = d(start, goal);
        let instr_id = &r.prediction.instr_id;
        for v in [nav_error, trajectory_length, gt_length, shortest_path_length] {
            if !v.is_finite() {
                return Err(EvalError::Unscorable {
                    instr_id: instr_id.clone(),
                    message: format!(
                        "viewpoints of the trajectory or annotated path are not connected in scan {}",
                        r.gt.scan
                    ),
                });
            }
        }

        let (success, oracle_success, rgs) = match task {
            Task::R2r => {
                (f64::from(u8::from(nav_error < ERROR_MARGIN)), f64::from(u8::from(oracle_error < ERROR_MARGIN)), None)
            }
            Task::Reverie => {
                let vis = self.visibility.expect("checked in evaluate");
                let graph = sel.graphs[r.scan as usize];
                let obj = r.gt.obj_id.as_deref().unwrap_or_default();
                let seen = |n: NodeIndex| vis.is_visible(&r.gt.scan, graph.id(n), obj);
                let pred = r.prediction.pred_obj_id.as_deref().unwrap_or("None");
                (
                    f64::from(u8::from(seen(last))),
                    f64::from(u8::from(path.iter().any(|&n| seen(n)))),
                    Some(f64::from(u8::from(pred == obj))),
                )
            }
        };
        let weight = |hit: f64| -> Result<f64> {
            match protocol {
                Protocol::Official => {
                    if hit == 0.0 {
                        return Ok(0.0);
                    }
                    let denom = trajectory_length.max(shortest_path_length);
                    if denom == 0.0 {
                        return Err(EvalError::Unscorable {
                            instr_id: instr_id.clone(),
                            message:
                                "start equals goal and the trajectory has length 0: the official SPL divides by zero"
                                    .into(),
                        });
                    }
                    Ok(shortest_path_length / denom)
                }
                Protocol::Duet => Ok(hit * gt_length / trajectory_length.max(gt_length).max(0.01)),
            }
        };
        let spl = weight(success)?;
        let rgspl = rgs.map(weight).transpose()?;

        let dtw = dtw(&d, path, reference, prev, cur);
        let ndtw = (-dtw / (ERROR_MARGIN * reference.len() as f64)).exp();
        let cls = cls(&d, path, reference, steps, gt_steps, per_node);
        Ok(ItemScore {
            instr_id: instr_id.clone(),
            scan: r.gt.scan.to_string(),
            nav_error,
            oracle_error,
            trajectory_length,
            shortest_path_length,
            gt_length,
            success,
            oracle_success,
            spl,
            dtw,
            ndtw,
            sdtw: success * ndtw,
            cls,
            steps: (path.len() - 1) as f64,
            action_steps: r.prediction.segments as f64 - 1.0,
            rgs,
            rgspl,
        })
    }
}

/// Dijkstra from every viewpoint that is the first index of a lookup (trajectory and reference viewpoints), each
/// stopped once the viewpoints it is looked up against (those of the items it appears in) are settled; scans and
/// sources in parallel, each thread reusing its search buffers. This is far less than the all-pairs tables the Python
/// evaluators build.
fn distances(sel: &Selection<'_>) -> Vec<Distances> {
    let mut by_scan: Vec<Vec<&Resolved<'_>>> = vec![Vec::new(); sel.graphs.len()];
    for r in &sel.items {
        by_scan[r.scan as usize].push(r);
    }
    sel.graphs
        .par_iter()
        .zip(by_scan)
        .map(|(graph, items)| {
            let n = graph.len();
            // The distinct nodes of each item, `item_nodes[item_start[i]..item_start[i + 1]]`.
            let mut item_nodes: Vec<NodeIndex> = Vec::with_capacity(items.len() * 12);
            let mut item_start = Vec::with_capacity(items.len() + 1);
            item_start.push(0u32);
            let mut count = vec![0u32; n + 1];
            for r in &items {
                let at = item_nodes.len();
                item_nodes.extend_from_slice(sel.path(r));
                item_nodes.extend_from_slice(sel.reference(r));
                item_nodes[at..].sort_unstable();
                let mut kept = at;
                for k in at..item_nodes.len() {
                    if k == at || item_nodes[k] != item_nodes[kept - 1] {
                        item_nodes[kept] = item_nodes[k];
                        count[item_nodes[kept] as usize] += 1;
                        kept += 1;
                    }
                }
                item_nodes.truncate(kept);
                item_start.push(kept as u32);
            }
            // Node -> the items it appears in (compressed rows: `items_of[first[v]..first[v + 1]]`).
            let mut first = vec![0u32; n + 1];
            for v in 0..n {
                first[v + 1] = first[v] + count[v];
            }
            let mut fill = first.clone();
            let mut items_of = vec![0u32; item_nodes.len()];
            for i in 0..items.len() {
                for &v in &item_nodes[item_start[i] as usize..item_start[i + 1] as usize] {
                    items_of[fill[v as usize] as usize] = i as u32;
                    fill[v as usize] += 1;
                }
            }
            let sources: Vec<NodeIndex> = (0..n as NodeIndex).filter(|&v| count[v as usize] > 0).collect();
            let mut row_of = vec![u32::MAX; n];
            for (row, &s) in sources.iter().enumerate() {
                row_of[s as usize] = row as u32;
            }
            let mut rows = vec![f64::INFINITY; sources.len() * n];
            rows.par_chunks_mut(n.max(1)).zip(&sources).for_each_init(
                || (DijkstraWork::default(), vec![0u32; n], 0u32),
                |(work, mark, generation), (row, &s)| {
                    // Mark the nodes `s` is looked up against: those of every item it appears in.
                    *generation += 1;
                    let g = *generation;
                    let mut wanted = 0;
                    for &i in &items_of[first[s as usize] as usize..first[s as usize + 1] as usize] {
                        for &v in &item_nodes[item_start[i as usize] as usize..item_start[i as usize + 1] as usize] {
                            if mark[v as usize] != g {
                                mark[v as usize] = g;
                                wanted += 1;
                            }
                        }
                    }
                    graph.dijkstra_into(s, |v| mark[v as usize] == g, wanted, work, row);
                },
            );
            Distances { n, row_of, rows }
        })
        .collect()
}

/// DUET `cal_dtw`: `D[i][j] = d[P_i][R_j] + min(D[i-1][j], D[i][j-1], D[i-1][j-1])`.
fn dtw(
    d: &impl Fn(NodeIndex, NodeIndex) -> f64,
    prediction: &[NodeIndex],
    reference: &[NodeIndex],
    prev: &mut Vec<f64>,
    cur: &mut Vec<f64>,
) -> f64 {
    let m = reference.len();
    prev.clear();
    prev.resize(m + 1, f64::INFINITY);
    prev[0] = 0.0;
    cur.clear();
    cur.resize(m + 1, f64::INFINITY);
    for &p in prediction {
        cur[0] = f64::INFINITY;
        for (j, &r) in reference.iter().enumerate() {
            let best = prev[j + 1].min(cur[j]).min(prev[j]);
            cur[j + 1] = d(p, r) + best;
        }
        std::mem::swap(prev, cur);
    }
    prev[m]
}

/// DUET `cal_cls` (Jain et al. 2019) with graph distances: coverage of the reference times a length score.
fn cls(
    d: &impl Fn(NodeIndex, NodeIndex) -> f64,
    prediction: &[NodeIndex],
    reference: &[NodeIndex],
    prediction_steps: &[f64],
    reference_steps: &[f64],
    per_node: &mut Vec<f64>,
) -> f64 {
    per_node.clear();
    per_node.extend(reference.iter().map(|&u| {
        let nearest = prediction.iter().map(|&v| d(u, v)).fold(f64::INFINITY, f64::min);
        (-nearest / ERROR_MARGIN).exp()
    }));
    let coverage = numpy::mean(per_node);
    let expected = coverage * numpy::sum(reference_steps);
    let score = expected / (expected + (expected - numpy::sum(prediction_steps)).abs());
    coverage * score
}

/// Means of `items` as the protocol's evaluator aggregates them (numpy's pairwise sums; counts for official rates).
pub fn summarize(task: Task, protocol: Protocol, items: &[ItemScore]) -> Summary {
    let n = items.len();
    let col = |f: fn(&ItemScore) -> f64| -> Vec<f64> { items.iter().map(f).collect() };
    let mean = |f: fn(&ItemScore) -> f64| numpy::mean(&col(f));
    // The official evaluators count successes and divide; numpy's mean of 0/1 values is the same number except in the
    // last bit, so follow each evaluator.
    let rate = |f: fn(&ItemScore) -> f64| match protocol {
        Protocol::Official => items.iter().filter(|i| f(i) != 0.0).count() as f64 / n as f64,
        Protocol::Duet => mean(f),
    };
    let reverie = task == Task::Reverie;
    Summary {
        n,
        tl: mean(|i| i.trajectory_length),
        ne: mean(|i| i.nav_error),
        oracle_error: mean(|i| i.oracle_error),
        sr: rate(|i| i.success),
        osr: rate(|i| i.oracle_success),
        spl: mean(|i| i.spl),
        ndtw: mean(|i| i.ndtw),
        sdtw: mean(|i| i.sdtw),
        cls: mean(|i| i.cls),
        rgs: reverie.then(|| rate(|i| i.rgs.unwrap_or(0.0))),
        rgspl: reverie.then(|| mean(|i| i.rgspl.unwrap_or(0.0))),
        steps: mean(|i| i.steps),
        action_steps: mean(|i| i.action_steps),
    }
}

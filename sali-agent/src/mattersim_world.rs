//! DUET's environment on real connectivity (`R2RNavBatch` over the Matterport3D Simulator): observations with
//! MatterSim's candidates ([`sali_env::MatterSimScan`]) and DUET's teleporting moves.
//!
//! After a move along a map path DUET calls `newEpisode(target, (p % 12)·30°, (p // 12 − 1)·30°)`, with `p` the
//! view in which the target was seen from the second-last node of the leg (the current node for a one-hop leg):
//! the agent arrives facing that view, whatever the hops in between. Positions are MatterSim's f32 camera centres
//! (widened exactly), as DUET's map reads them.
//!
//! DUET's candidate buffer (`buffered_state_dict`) lives in the env and persists across batches; on a revisit it
//! rebuilds `heading` as `normalized_heading − base_heading`. The panorama inputs (`crate::panorama_inputs`) always
//! take a candidate's angle as its absolute direction minus the agent's view angle, i.e. the buffered form; on a
//! first visit DUET's double differs from it by at most 4.4e-16 rad before the f32 cast, far below any decision
//! margin (`../shared/reference/duet-real-scans/` README, quirk 8). [`CandidateBuffer`] still records which visits
//! DUET would serve from its buffer ([`MatterSimWorld::observed`]).

use std::collections::HashMap;
use std::path::Path;
use std::sync::{Arc, Mutex};

use sali_env::{DuetCandidate, MatterSimCamera, MatterSimScan};
use sali_graph::{Candidate, Observation};

use crate::episodes::Episode;
use crate::error::{AgentError, Result};
use crate::rollout::{CandidateView, EpisodeWorld, StepObservation};

/// The scans of a run, as MatterSim reads them.
#[derive(Debug, Clone, Default)]
pub struct MatterSimScans {
    scans: HashMap<String, Arc<MatterSimScan>>,
}

impl MatterSimScans {
    /// Read `<dir>/<scan>_connectivity.json` for every scan.
    pub fn load(dir: &Path, scans: &[String]) -> Result<Self> {
        let mut out = HashMap::new();
        for scan in scans {
            if !out.contains_key(scan) {
                out.insert(scan.clone(), Arc::new(MatterSimScan::load(dir, scan)?));
            }
        }
        Ok(Self { scans: out })
    }

    /// The scan `scan`; an unknown one names the episode.
    pub fn get(&self, instr_id: &str, scan: &str) -> Result<&Arc<MatterSimScan>> {
        self.scans.get(scan).ok_or_else(|| AgentError::UnknownScan { instr_id: instr_id.into(), scan: scan.into() })
    }
}

/// DUET's per-env candidate buffer: the sweep result of each (scan, viewpoint) computed once, and whether a visit
/// was the first (fresh `make_candidate`) or served from the buffer. Shared by the batches of one run.
#[derive(Debug, Default)]
pub struct CandidateBuffer {
    lists: Mutex<CandidateLists>,
}

/// (scan, viewpoint index) → its candidates.
type CandidateLists = HashMap<(String, usize), Arc<Vec<DuetCandidate>>>;

impl CandidateBuffer {
    /// The candidates at viewpoint `ix` and whether DUET's buffer already held them.
    fn get(&self, scan: &MatterSimScan, ix: usize) -> (Arc<Vec<DuetCandidate>>, bool) {
        let key = (scan.scan().to_owned(), ix);
        if let Some(hit) = self.lists.lock().ok().and_then(|m| m.get(&key).cloned()) {
            return (hit, true);
        }
        // The list's entries do not depend on the agent's view (only `heading`/`elevation` do, which the loop
        // rebuilds from the normalised angles), so any view computes it.
        let list = Arc::new(scan.duet_candidates(ix, 0));
        if let Ok(mut m) = self.lists.lock() {
            m.insert(key, list.clone());
        }
        (list, false)
    }
}

#[derive(Debug)]
struct Slot {
    scan: Arc<MatterSimScan>,
    ix: usize,
    camera: MatterSimCamera,
    /// DUET's `scanvp_cands`: the `pointId` of each candidate of each observed viewpoint.
    point_ids: HashMap<usize, HashMap<usize, usize>>,
}

/// What the world showed one sample at one step (DUET's `ob` fields, for comparison with DUET's records).
#[derive(Debug, Clone, PartialEq)]
pub struct ObservedStep {
    /// Step.
    pub t: usize,
    /// Sample index in the batch.
    pub sample: usize,
    /// `viewIndex`.
    pub view_index: usize,
    /// The snapped camera heading.
    pub heading: f64,
    /// The snapped camera elevation.
    pub elevation: f64,
    /// The candidates' `pointId`s, in DUET's order.
    pub point_ids: Vec<usize>,
    /// DUET's buffer already held this viewpoint's candidates (`cand_cached`).
    pub cached: bool,
}

/// A batch of episodes on MatterSim's rule, moved as DUET's `make_equiv_action` moves them.
#[derive(Debug)]
pub struct MatterSimWorld<'a> {
    slots: Vec<Slot>,
    buffer: &'a CandidateBuffer,
    log: Vec<ObservedStep>,
}

impl<'a> MatterSimWorld<'a> {
    /// Start `episodes`: `newEpisode(start, heading, 0)`, the heading snapped by MatterSim.
    pub fn new(scans: &MatterSimScans, buffer: &'a CandidateBuffer, episodes: &[Episode]) -> Result<Self> {
        let mut slots = Vec::with_capacity(episodes.len());
        for ep in episodes {
            let scan = scans.get(&ep.instr_id, &ep.scan)?.clone();
            let ix = scan.index_of(&ep.start).map_err(|_| AgentError::UnknownViewpoint {
                instr_id: ep.instr_id.clone(),
                scan: ep.scan.clone(),
                viewpoint: ep.start.clone(),
            })?;
            if !ep.heading.is_finite() {
                return Err(AgentError::NonFinite { what: "start heading", item: ep.instr_id.clone() });
            }
            let camera = MatterSimCamera::snap(ep.heading, 0.0)?;
            slots.push(Slot { scan, ix, camera, point_ids: HashMap::new() });
        }
        Ok(Self { slots, buffer, log: Vec::new() })
    }

    /// Every observation, in order (DUET observes every sample once per step, ended ones too, as the driver does).
    pub fn observed(&self) -> &[ObservedStep] {
        &self.log
    }

    fn slot(&mut self, i: usize) -> Result<&mut Slot> {
        let n = self.slots.len();
        self.slots.get_mut(i).ok_or_else(|| AgentError::Config(format!("sample {i} of a batch of {n}")))
    }
}

fn widen(p: [f32; 3]) -> [f64; 3] {
    [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]
}

impl EpisodeWorld for MatterSimWorld<'_> {
    fn batch(&self) -> usize {
        self.slots.len()
    }

    fn observe(&mut self, t: usize, i: usize) -> Result<StepObservation> {
        let buffer = self.buffer;
        let slot = self.slot(i)?;
        let (list, cached) = buffer.get(&slot.scan, slot.ix);
        slot.point_ids.entry(slot.ix).or_insert_with(|| list.iter().map(|c| (c.ix, c.point_id)).collect());
        let scan = slot.scan.clone();
        let observation = Observation {
            viewpoint: scan.id(slot.ix).to_owned(),
            position_in_world: widen(scan.position_in_world(slot.ix)),
            heading: slot.camera.heading,
            elevation: slot.camera.elevation,
            candidates: list
                .iter()
                .map(|c| Candidate {
                    viewpoint_id: scan.id(c.ix).to_owned(),
                    position_in_world: widen(c.position_in_world),
                })
                .collect(),
        };
        let candidate_views = list
            .iter()
            .map(|c| CandidateView {
                view_index: c.point_id,
                heading: c.normalized_heading,
                elevation: c.normalized_elevation,
            })
            .collect();
        let camera = slot.camera;
        let view_index = camera.view_index;
        self.log.push(ObservedStep {
            t,
            sample: i,
            view_index,
            heading: camera.heading,
            elevation: camera.elevation,
            point_ids: list.iter().map(|c| c.point_id).collect(),
            cached,
        });
        Ok(StepObservation { scan: scan.scan().to_owned(), view_index, observation, candidate_views })
    }

    fn advance(&mut self, _t: usize, i: usize, path: &[String]) -> Result<()> {
        let slot = self.slot(i)?;
        let Some(target) = path.last() else { return Ok(()) };
        let scan = slot.scan.clone();
        let to = scan.index_of(target)?;
        let prev = match path.len() {
            1 => slot.ix,
            n => scan.index_of(&path[n - 2])?,
        };
        let point_id = slot.point_ids.get(&prev).and_then(|m| m.get(&to)).copied().ok_or_else(|| {
            AgentError::Config(format!(
                "{}: {target} is not a candidate of {} (DUET's scanvp_cands)",
                scan.scan(),
                scan.id(prev)
            ))
        })?;
        slot.ix = to;
        slot.camera = MatterSimCamera::duet_view(point_id)?;
        Ok(())
    }
}

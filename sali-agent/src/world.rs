//! The real world side of the loop: one `sali-env` simulator per sample, moved hop by hop along map paths.

use std::sync::Arc;

use sali_env::{Frame, ObservationSource, Simulator, nearest_view, view_angles};
use sali_eval::{Connectivity, ScanGraph};
use sali_graph::{Candidate, Observation};

use crate::episodes::Episode;
use crate::error::{AgentError, Result};
use crate::rollout::{CandidateView, EpisodeWorld, StepObservation};

/// An observation source shared by the batch's simulators; `None` refuses every panorama (features-only runs).
#[derive(Clone)]
pub struct SharedSource(pub Option<Arc<dyn ObservationSource>>);

impl std::fmt::Debug for SharedSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SharedSource(..)")
    }
}

impl SharedSource {
    fn source(&self, scan: &str, viewpoint: &str) -> sali_env::Result<&Arc<dyn ObservationSource>> {
        self.0.as_ref().ok_or_else(|| {
            sali_env::EnvError::config(format!(
                "{scan}/{viewpoint}: this run has precomputed features only, no panoramas (no observation source)"
            ))
        })
    }
}

impl ObservationSource for SharedSource {
    fn panorama(&self, scan: &str, viewpoint: &str) -> sali_env::Result<Arc<Frame>> {
        self.source(scan, viewpoint)?.panorama(scan, viewpoint)
    }

    fn views(&self, scan: &str, viewpoint: &str) -> sali_env::Result<Arc<Vec<Frame>>> {
        self.source(scan, viewpoint)?.views(scan, viewpoint)
    }
}

#[derive(Debug)]
struct Slot {
    sim: Simulator<SharedSource>,
    graph: ScanGraph,
    /// DUET's discretised camera: view index, heading and elevation the agent arrived with.
    view_index: usize,
    heading: f64,
    elevation: f64,
}

/// A batch of episodes on `sali-env` simulators (procedural or real Matterport connectivity).
///
/// The camera follows DUET's `make_equiv_action`: an episode starts at the annotated heading and elevation 0
/// (view index = the nearest discrete view); after a move the agent faces the discrete view in which the
/// last hop's target was seen from the node before it.
#[derive(Debug)]
pub struct SimWorld {
    slots: Vec<Slot>,
}

impl SimWorld {
    /// Start `episodes` over `connectivity`; the simulators' panoramas come from `source` (read by imagination,
    /// not by the reality-only loop; `None` for features-only runs). Unknown scans or start viewpoints are typed
    /// errors naming the episode.
    pub fn new(
        connectivity: &Connectivity,
        source: Option<Arc<dyn ObservationSource>>,
        episodes: &[Episode],
    ) -> Result<Self> {
        let mut slots = Vec::with_capacity(episodes.len());
        for ep in episodes {
            let graph = connectivity
                .graph(&ep.scan)
                .map_err(|_| AgentError::UnknownScan { instr_id: ep.instr_id.clone(), scan: ep.scan.clone() })?
                .clone();
            if graph.index_of(&ep.start).is_none() {
                return Err(AgentError::UnknownViewpoint {
                    instr_id: ep.instr_id.clone(),
                    scan: ep.scan.clone(),
                    viewpoint: ep.start.clone(),
                });
            }
            if !ep.heading.is_finite() {
                return Err(AgentError::NonFinite { what: "start heading", item: ep.instr_id.clone() });
            }
            let mut sim = Simulator::new(Connectivity::from_graphs([graph.clone()]), SharedSource(source.clone()));
            let state = sim.new_episode(&ep.scan, &ep.start, ep.heading)?;
            let heading = state.heading;
            slots.push(Slot { sim, graph, view_index: nearest_view(heading, 0.0), heading, elevation: 0.0 });
        }
        Ok(Self { slots })
    }

    /// The scan graph of sample `i`.
    pub fn graph(&self, i: usize) -> Option<&ScanGraph> {
        self.slots.get(i).map(|s| &s.graph)
    }

    fn slot(&mut self, i: usize) -> Result<&mut Slot> {
        let n = self.slots.len();
        self.slots.get_mut(i).ok_or_else(|| AgentError::Config(format!("sample {i} of a batch of {n}")))
    }
}

impl EpisodeWorld for SimWorld {
    fn batch(&self) -> usize {
        self.slots.len()
    }

    fn observe(&mut self, _t: usize, i: usize) -> Result<StepObservation> {
        let slot = self.slot(i)?;
        let state = slot.sim.state()?.clone();
        let here = slot.graph.index_of(&state.viewpoint).ok_or_else(|| AgentError::UnknownViewpoint {
            instr_id: String::new(),
            scan: state.scan.clone(),
            viewpoint: state.viewpoint.clone(),
        })?;
        let mut candidates = Vec::new();
        let mut candidate_views = Vec::new();
        for c in slot.sim.candidates()? {
            let node = slot.graph.index_of(&c.viewpoint).ok_or_else(|| AgentError::UnknownViewpoint {
                instr_id: String::new(),
                scan: state.scan.clone(),
                viewpoint: c.viewpoint.clone(),
            })?;
            candidates.push(Candidate { viewpoint_id: c.viewpoint, position_in_world: slot.graph.position(node) });
            candidate_views.push(CandidateView {
                view_index: c.view_index,
                heading: c.heading,
                elevation: c.elevation,
            });
        }
        Ok(StepObservation {
            scan: state.scan,
            view_index: slot.view_index,
            observation: Observation {
                viewpoint: state.viewpoint,
                position_in_world: slot.graph.position(here),
                heading: slot.heading,
                elevation: slot.elevation,
                candidates,
            },
            candidate_views,
        })
    }

    fn advance(&mut self, _t: usize, i: usize, path: &[String]) -> Result<()> {
        let slot = self.slot(i)?;
        for hop in path {
            let seen_in = slot.sim.candidates()?.into_iter().find(|c| &c.viewpoint == hop).map(|c| c.view_index);
            // `step` refuses a hop that is not a graph edge (NotAdjacent / UnknownViewpoint).
            slot.sim.step(hop)?;
            if let Some(view) = seen_in {
                let (heading, elevation) = view_angles(view);
                (slot.view_index, slot.heading, slot.elevation) = (view, heading, elevation);
            }
        }
        Ok(())
    }
}

//! The discrete simulator: an agent on a scan's navigation graph (procedural or real Matterport connectivity) that
//! starts an episode at (scan, viewpoint, heading), steps only to adjacent viewpoints, and observes a panorama, the
//! 36 views and its navigable candidates.

use std::sync::Arc;

use sali_eval::Connectivity;

use crate::episodes::{heading_between, wrap_angle};
use crate::error::{EnvError, Result};
use crate::observe::ObservationSource;
use crate::render::{Frame, nearest_view};

/// Where the agent is.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentState {
    /// Scan id.
    pub scan: String,
    /// Current viewpoint.
    pub viewpoint: String,
    /// Heading, radians in [0, 2π) (from +y, turning right).
    pub heading: f64,
    /// Elevation, radians.
    pub elevation: f64,
    /// Steps taken in this episode.
    pub steps: usize,
}

/// A viewpoint the agent can step to.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Its id.
    pub viewpoint: String,
    /// Absolute heading of the direction to it, radians in [0, 2π).
    pub heading: f64,
    /// That heading relative to the agent's, in (−π, π] (positive = to the right).
    pub relative_heading: f64,
    /// Elevation of the direction (camera to camera), radians.
    pub elevation: f64,
    /// 3-D distance, metres.
    pub distance: f64,
    /// The discrete view (`12·e + h`, absolute headings) nearest to its direction.
    pub view_index: usize,
}

/// What to include in an observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ObservationConfig {
    /// Also return the 36 views (rendered or resampled on demand).
    pub views: bool,
}

/// One observation.
#[derive(Debug, Clone)]
pub struct Observation {
    /// The agent's state.
    pub state: AgentState,
    /// The panorama at the current viewpoint.
    pub panorama: Arc<Frame>,
    /// The 36 views, when asked for.
    pub views: Option<Arc<Vec<Frame>>>,
    /// Navigable neighbours, in the graph's neighbour order.
    pub candidates: Vec<Candidate>,
}

/// A discrete VLN simulator over scan graphs and an observation source.
#[derive(Debug)]
pub struct Simulator<S: ObservationSource> {
    connectivity: Connectivity,
    source: S,
    state: Option<AgentState>,
}

impl<S: ObservationSource> Simulator<S> {
    /// A simulator over `connectivity` (load it with `sali_eval::Connectivity::load`) and `source`.
    pub fn new(connectivity: Connectivity, source: S) -> Self {
        Self { connectivity, source, state: None }
    }

    /// The observation source.
    pub fn source(&self) -> &S {
        &self.source
    }

    /// Start an episode.
    pub fn new_episode(&mut self, scan: &str, viewpoint: &str, heading: f64) -> Result<&AgentState> {
        let graph = self.connectivity.graph(scan).map_err(|_| EnvError::UnknownScan { scan: scan.into() })?;
        if graph.index_of(viewpoint).is_none() {
            return Err(EnvError::UnknownViewpoint { scan: scan.into(), viewpoint: viewpoint.into() });
        }
        if !heading.is_finite() {
            return Err(EnvError::config(format!("start heading {heading} is not finite")));
        }
        let state = AgentState {
            scan: scan.into(),
            viewpoint: viewpoint.into(),
            heading: heading.rem_euclid(std::f64::consts::TAU),
            elevation: 0.0,
            steps: 0,
        };
        Ok(self.state.insert(state))
    }

    /// The current state.
    pub fn state(&self) -> Result<&AgentState> {
        self.state.as_ref().ok_or(EnvError::NoEpisode)
    }

    /// The navigable candidates from the current viewpoint.
    pub fn candidates(&self) -> Result<Vec<Candidate>> {
        let state = self.state()?;
        let graph = self.connectivity.graph(&state.scan)?;
        let here = graph.index_of(&state.viewpoint).ok_or_else(|| EnvError::UnknownViewpoint {
            scan: state.scan.clone(),
            viewpoint: state.viewpoint.clone(),
        })?;
        let from = graph.position(here);
        Ok(graph
            .neighbors(here)
            .iter()
            .map(|&(n, _)| {
                let to = graph.position(n);
                let heading = heading_between(from, to);
                let horizontal = (to[0] - from[0]).hypot(to[1] - from[1]);
                let elevation = (to[2] - from[2]).atan2(horizontal);
                Candidate {
                    viewpoint: graph.id(n).to_owned(),
                    heading,
                    relative_heading: wrap_angle(heading - state.heading),
                    elevation,
                    distance: horizontal.hypot(to[2] - from[2]),
                    view_index: nearest_view(heading, elevation),
                }
            })
            .collect())
    }

    /// Move to an adjacent viewpoint; the agent then faces the direction it moved in.
    pub fn step(&mut self, to_viewpoint: &str) -> Result<&AgentState> {
        let candidate = self.candidates()?.into_iter().find(|c| c.viewpoint == to_viewpoint);
        let state = self.state.as_mut().ok_or(EnvError::NoEpisode)?;
        let Some(candidate) = candidate else {
            let graph = self.connectivity.graph(&state.scan)?;
            if graph.index_of(to_viewpoint).is_none() {
                return Err(EnvError::UnknownViewpoint { scan: state.scan.clone(), viewpoint: to_viewpoint.into() });
            }
            return Err(EnvError::NotAdjacent {
                scan: state.scan.clone(),
                from: state.viewpoint.clone(),
                to: to_viewpoint.into(),
            });
        };
        state.viewpoint = candidate.viewpoint;
        state.heading = candidate.heading;
        state.elevation = 0.0;
        state.steps += 1;
        Ok(state)
    }

    /// Observe the current viewpoint.
    pub fn observation(&self, config: &ObservationConfig) -> Result<Observation> {
        let state = self.state()?.clone();
        let panorama = self.source.panorama(&state.scan, &state.viewpoint)?;
        let views = if config.views { Some(self.source.views(&state.scan, &state.viewpoint)?) } else { None };
        let candidates = self.candidates()?;
        Ok(Observation { state, panorama, views, candidates })
    }
}

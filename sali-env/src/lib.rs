//! Discrete VLN simulator and a procedural Matterport-format world (houses, renderer, episodes, writer).
//!
//! Matterport3D images are licensed, so `sali-env` builds its own houses in the official formats: seeded floor plans
//! of typed rooms furnished by room-type priors ([`House`], [`priors`]), navigation graphs written as Matterport
//! connectivity ([`NavGraph`]), ray-cast panoramas and the 36 DUET views with RGB, depth, mpcat40 semantics and
//! instance ids ([`Scene`], [`semantics`]), R2R / REVERIE episodes with generated instructions and `BBoxes.json`
//! ([`house_episodes`], [`language`], [`viewpoint_bboxes`]), and the dataset writer ([`World`]). Floor plans follow
//! room-adjacency priors ([`adjacency`]; measured by [`plan_stats`], datasets by [`stats`]). The [`Simulator`] runs
//! episodes over any scan graph (procedural or real) with observations from the renderer or from panoramas on disk
//! ([`ObservationSource`]); on real Matterport connectivity, [`MatterSimScan`] gives the Matterport3D Simulator's and
//! DUET's candidates bit for bit; [`WorldData`] and [`ImaginationSamples`] render training data (panoramas, views,
//! imagination samples) on demand, deterministically by seed. It trains nothing and scores nothing: metrics live in
//! `sali-eval`, whose types it reads and writes.
//!
//! The modules are private and their types re-exported here; the data tables and tools that are read as a group
//! stay namespaces: [`adjacency`], [`priors`], [`semantics`], [`language`], [`stats`], [`plan_stats`].
//!
//! ```
//! use sali_env::{GraphConfig, House, HouseConfig, NavGraph, PanoramaConfig, Scene};
//!
//! let house = House::generate("DocScan0001", 1, &HouseConfig::default())?;
//! let graph = NavGraph::build(&house, 1, &GraphConfig::default())?;
//! let panorama = Scene::new(&house).render_panorama(graph.viewpoints[0].position, &PanoramaConfig { height: 32 })?;
//! assert_eq!((panorama.height, panorama.width), (32, 64));
//! assert!(panorama.semantic.contains(&sali_env::semantics::class::FLOOR));
//! # Ok::<(), sali_env::EnvError>(())
//! ```

pub mod adjacency;
mod bboxes;
mod episodes;
mod error;
mod floorplan;
mod furnish;
mod house;
pub mod language;
mod mattersim;
mod navgraph;
mod observe;
pub mod plan_stats;
pub mod priors;
mod render;
pub mod semantics;
mod simulator;
pub mod stats;
mod stream;
mod world;

pub use bboxes::{BBoxConfig, viewpoint_bboxes};
pub use episodes::{
    EpisodeConfig, EpisodeCounts, HouseEpisodes, PathSampler, SampledPath, heading_between, house_episodes, wrap_angle,
};
pub use error::{EnvError, Result, write_atomically};
pub use house::{Door, House, HouseConfig, Object, Rect, Room, Shape, Wall, WallAxis, object_names};
pub use language::{InstructionWriter, Style};
pub use mattersim::{
    CachedDuetCandidate, DuetCandidate, ELEVATION_INCREMENT, HEADING_INCREMENT, MatterSimCamera, MatterSimScan,
    MatterSimState, NavigableLocation,
};
pub use navgraph::{GraphConfig, NavGraph, Viewpoint};
pub use observe::{
    DEPTH_UNITS_PER_METRE, DiskSource, ObservationSource, RenderSource, panorama_from_png_bytes, panorama_pixel,
    read_panorama_pngs, views_from_panorama, write_panorama_pngs,
};
pub use render::{
    Frame, NUM_VIEWS, PanoramaConfig, RaySample, Scene, ViewCamera, ViewConfig, direction_in_world, nearest_view,
    view_angles,
};
pub use simulator::{AgentState, Candidate, Observation, ObservationConfig, Simulator};
pub use stream::{
    DataPath, ImaginationConfig, ImaginationSample, ImaginationSamples, ImaginationTarget, PathSource, Pose,
    PosedFrame, ScanData, WorldData,
};
pub use world::{Preset, Split, TEST_GOALS_DIR, World, WorldConfig, WorldHouse, WorldManifest, owned_files};

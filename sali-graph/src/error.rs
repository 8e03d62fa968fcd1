//! The one error type of this crate.

/// Everything that can go wrong while building or querying the memory.
///
/// Each variant names the offending item so a caller can report it without extra context.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GraphError {
    /// A viewpoint id was asked for that the map has never observed.
    #[error("unknown viewpoint `{viewpoint}`: it was never observed by this graph map")]
    UnknownViewpoint {
        /// The viewpoint id that was asked for.
        viewpoint: String,
    },
    /// An imagination node id that is not (or no longer) in the memory.
    #[error("unknown imagination node {id}: never created, merged away or evicted")]
    UnknownImagined {
        /// The id that was asked for.
        id: u64,
    },
    /// A real node index outside the map.
    #[error("real node index {index} is out of range (the map has {len} nodes)")]
    NodeIndexOutOfRange {
        /// The index that was asked for.
        index: usize,
        /// Number of real nodes in the map.
        len: usize,
    },
    /// An observation lists the current viewpoint among its own candidates.
    #[error("viewpoint `{viewpoint}` lists itself as a navigable candidate")]
    SelfCandidate {
        /// The viewpoint id.
        viewpoint: String,
    },
    /// An observation lists the same candidate viewpoint twice (DUET's env keeps one entry per viewpoint).
    #[error("candidate `{candidate}` appears twice in the observation at `{viewpoint}`")]
    DuplicateCandidate {
        /// The observed viewpoint.
        viewpoint: String,
        /// The repeated candidate id.
        candidate: String,
    },
    /// A NaN or infinite number where a finite one is required.
    #[error("non-finite value in {what} of `{item}`")]
    NonFinite {
        /// Which quantity (position, heading, embedding, feature, ...).
        what: &'static str,
        /// The node or viewpoint it belongs to.
        item: String,
    },
    /// A feature or embedding vector whose length differs from the memory's embedding size.
    #[error("{what} of `{item}` has {got} values, expected {expected}")]
    DimensionMismatch {
        /// Which vector.
        what: &'static str,
        /// The node or viewpoint it belongs to.
        item: String,
        /// The size the memory uses.
        expected: usize,
        /// The size that was given.
        got: usize,
    },
    /// Panorama tokens that do not fit together (row count, valid lengths, candidate count).
    #[error("bad panorama tokens at `{viewpoint}`: {reason}")]
    BadPanorama {
        /// The viewpoint the panorama belongs to.
        viewpoint: String,
        /// What is inconsistent.
        reason: String,
    },
    /// A node's embedding was requested before any panorama gave it one.
    #[error("node `{viewpoint}` has no embedding yet: record a panorama step before building inputs")]
    MissingEmbedding {
        /// The viewpoint id.
        viewpoint: String,
    },
    /// Following FloydGraph's `point` table did not terminate (only possible with corrupted state).
    #[error("the stored shortest path from `{from}` to `{to}` does not terminate")]
    PathCycle {
        /// Start viewpoint.
        from: String,
        /// End viewpoint.
        to: String,
    },
    /// An imagination node's parent must be a navigable (unvisited real) node or an imagination node.
    #[error("`{parent}` cannot parent an imagination node: it is {kind}, not navigable or imagined")]
    InvalidParent {
        /// The parent node as text.
        parent: String,
        /// Its kind.
        kind: &'static str,
    },
    /// A configuration value outside its domain.
    #[error("invalid configuration: {reason}")]
    InvalidConfig {
        /// What is wrong.
        reason: String,
    },
    /// A deserialised memory whose parts do not fit together.
    #[error("corrupt memory: {reason}")]
    CorruptMemory {
        /// What does not fit.
        reason: String,
    },
    /// JSON (de)serialisation of the memory failed.
    #[error("memory JSON: {reason}")]
    Serialization {
        /// serde_json's message.
        reason: String,
    },
    /// A DUET reference scene (`scene.json`) that is malformed or contradicts the agent's rollout.
    #[error("scene `{item}`: {reason}")]
    Scene {
        /// The offending item as a JSON path (`episode.steps[1].obs[0].heading`) or the file.
        item: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Input building was called with no samples.
    #[error("cannot build policy inputs for an empty batch")]
    EmptyBatch,
}

/// Result alias of this crate.
pub type Result<T, E = GraphError> = std::result::Result<T, E>;

//! The last K frames, real and imagined, rendered into guidance at any pose.

use super::*;

/// Whether a history frame was observed or imagined.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameKind {
    /// An observation; always wins over imagined content.
    Real,
    /// A predicted frame; its points only fill pixels where no real point landed.
    Imagined,
}

/// The last K frames (real and imagined): Pathdreamer's memory, bounded.
///
/// Frames added with [`Self::push_frame`] are kept as pixels (shared, not copied) and unprojected on the fly by
/// each render (the same points as [`PanoFrame::unproject`], bit for bit, without writing and re-reading a
/// world-frame cloud); clouds added with [`Self::push`] are kept as they are.
#[derive(Debug, Clone)]
pub struct History {
    pub(super) max_frames: usize,
    pub(super) frames: VecDeque<(FrameKind, Memory)>,
    pub(super) columns: ColumnTable,
}

/// One remembered frame.
#[derive(Debug, Clone)]
pub(super) enum Memory {
    Cloud(PointCloud),
    /// A frame and its [`PanoFrame::column_directions`].
    Frame {
        frame: Arc<PanoFrame>,
        columns: Vec<[f64; 2]>,
    },
}

impl Memory {
    pub(super) fn layout(&self) -> String {
        self.source().layout()
    }

    pub(super) fn source(&self) -> Source<'_> {
        match self {
            Self::Cloud(cloud) => Source::Cloud(cloud),
            Self::Frame { frame, columns } => Source::Frame(frame, columns),
        }
    }
}

impl History {
    /// An empty history keeping at most `max_frames` frames (the oldest is dropped first).
    pub fn new(max_frames: usize) -> Self {
        Self { max_frames, frames: VecDeque::with_capacity(max_frames + 1), columns: ColumnTable::default() }
    }

    pub(super) fn check_layout(&self, layout: String) -> Result<()> {
        match self.frames.front() {
            Some((_, first)) if first.layout() != layout => {
                Err(ProjectorError::ChannelMismatch { expected: first.layout(), found: layout })
            }
            _ => Ok(()),
        }
    }

    pub(super) fn push_memory(&mut self, kind: FrameKind, memory: Memory) {
        self.frames.push_back((kind, memory));
        while self.frames.len() > self.max_frames {
            self.frames.pop_front();
        }
    }

    /// Adds a cloud; errors (keeping every frame) if its channels differ from the frames already held.
    pub fn push(&mut self, kind: FrameKind, cloud: PointCloud) -> Result<()> {
        self.check_layout(cloud.layout())?;
        self.push_memory(kind, Memory::Cloud(cloud));
        Ok(())
    }

    /// Adds a frame (moved in, or shared through an [`Arc`]: it is not copied); errors (keeping every frame) if
    /// its channels differ from the frames already held.
    pub fn push_frame(&mut self, kind: FrameKind, frame: impl Into<Arc<PanoFrame>>) -> Result<()> {
        let frame = frame.into();
        self.check_layout(frame.layout())?;
        // The evicted frame's column buffer is reused.
        let evicted = if self.frames.len() >= self.max_frames { self.frames.pop_front() } else { None };
        let mut columns = match evicted {
            Some((_, Memory::Frame { columns, .. })) => columns,
            _ => Vec::new(),
        };
        frame.column_directions(&mut self.columns, &mut columns);
        self.push_memory(kind, Memory::Frame { frame, columns });
        Ok(())
    }

    /// Number of frames held.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// True if no frame is held.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    pub(super) fn sources(&self, kind: FrameKind) -> Vec<Source<'_>> {
        self.frames.iter().filter(|(k, _)| *k == kind).map(|(_, m)| m.source()).collect()
    }

    /// The guidance panorama at `target`.
    pub fn render(&self, target: &PanoPose, splatter: &mut Splatter, threads: Threads) -> Result<Guidance> {
        let mut out = Guidance::empty(splatter.size());
        self.render_into(target, splatter, threads, &mut out)?;
        Ok(out)
    }

    /// [`Self::render`] into an existing bundle, reusing its buffers.
    pub fn render_into(
        &self,
        target: &PanoPose,
        splatter: &mut Splatter,
        threads: Threads,
        out: &mut Guidance,
    ) -> Result<()> {
        let (real, imagined) = (self.sources(FrameKind::Real), self.sources(FrameKind::Imagined));
        splatter.splat_sources(&real, &imagined, target, threads, out)
    }
}

//! Panorama frames (depth + semantics + any attribute channels) and their unprojection into world-frame point
//! clouds.

use nalgebra::Point3;
use rayon::prelude::*;

use crate::Threads;
use crate::error::{ProjectorError, Result};
use crate::geometry::{PanoPose, PanoSize, is_valid_range};

/// Name of the RGB channel (`U8`, 3 components) that readers and the guidance writer use.
pub const RGB: &str = "rgb";
/// Name of the instance-id channel (`U32`, 1 component).
pub const INSTANCE: &str = "instance";

/// Values of one attribute channel, row-major, `components` values per pixel or point.
#[derive(Debug, Clone, PartialEq)]
pub enum ChannelData {
    /// 8-bit values (RGB, masks).
    U8(Vec<u8>),
    /// 16-bit values.
    U16(Vec<u16>),
    /// 32-bit ids (instances).
    U32(Vec<u32>),
    /// Floats (features, confidences).
    F32(Vec<f32>),
}

impl ChannelData {
    fn len(&self) -> usize {
        match self {
            Self::U8(v) => v.len(),
            Self::U16(v) => v.len(),
            Self::U32(v) => v.len(),
            Self::F32(v) => v.len(),
        }
    }

    fn type_name(&self) -> &'static str {
        match self {
            Self::U8(_) => "u8",
            Self::U16(_) => "u16",
            Self::U32(_) => "u32",
            Self::F32(_) => "f32",
        }
    }

    /// An empty buffer of the same type.
    pub(crate) fn empty_like(&self, capacity: usize) -> Self {
        match self {
            Self::U8(_) => Self::U8(Vec::with_capacity(capacity)),
            Self::U16(_) => Self::U16(Vec::with_capacity(capacity)),
            Self::U32(_) => Self::U32(Vec::with_capacity(capacity)),
            Self::F32(_) => Self::F32(Vec::with_capacity(capacity)),
        }
    }

    /// Appends `components` values of element `index` of `src` (same variant) to `self`.
    pub(crate) fn push_from(&mut self, src: &Self, index: usize, components: usize) {
        let range = index * components..(index + 1) * components;
        match (self, src) {
            (Self::U8(d), Self::U8(s)) => d.extend_from_slice(&s[range]),
            (Self::U16(d), Self::U16(s)) => d.extend_from_slice(&s[range]),
            (Self::U32(d), Self::U32(s)) => d.extend_from_slice(&s[range]),
            (Self::F32(d), Self::F32(s)) => d.extend_from_slice(&s[range]),
            // Layouts are checked before any gather, so variants always agree here.
            _ => {}
        }
    }

    /// Appends `components` zeros (the value of an empty pixel).
    pub(crate) fn push_zeros(&mut self, components: usize) {
        match self {
            Self::U8(d) => d.extend(std::iter::repeat_n(0, components)),
            Self::U16(d) => d.extend(std::iter::repeat_n(0, components)),
            Self::U32(d) => d.extend(std::iter::repeat_n(0, components)),
            Self::F32(d) => d.extend(std::iter::repeat_n(0.0, components)),
        }
    }
}

/// A named attribute channel (RGB, instance ids, features, …) carried from pixels to points to guidance pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    /// Name, e.g. [`RGB`] or [`INSTANCE`].
    pub name: String,
    /// Values per pixel or point (3 for RGB).
    pub components: usize,
    /// The values.
    pub data: ChannelData,
}

impl Channel {
    /// A channel; its length is checked when it is attached to a frame or cloud.
    pub fn new(name: impl Into<String>, components: usize, data: ChannelData) -> Self {
        Self { name: name.into(), components, data }
    }

    /// An RGB channel from interleaved `r, g, b` bytes.
    pub fn rgb(data: Vec<u8>) -> Self {
        Self::new(RGB, 3, ChannelData::U8(data))
    }

    /// An instance-id channel.
    pub fn instance(data: Vec<u32>) -> Self {
        Self::new(INSTANCE, 1, ChannelData::U32(data))
    }

    /// `name:type×components`, used to compare layouts.
    pub(crate) fn layout(&self) -> String {
        format!("{}:{}×{}", self.name, self.data.type_name(), self.components)
    }

    fn check_len(&self, elements: usize) -> Result<()> {
        let expected = elements * self.components;
        if self.data.len() == expected && self.components > 0 {
            Ok(())
        } else {
            Err(ProjectorError::LengthMismatch {
                what: format!("channel \"{}\" ({} components)", self.name, self.components),
                expected,
                found: self.data.len(),
            })
        }
    }
}

fn push_checked_channel(channels: &mut Vec<Channel>, channel: Channel, elements: usize) -> Result<()> {
    channel.check_len(elements)?;
    if channels.iter().any(|c| c.name == channel.name) {
        return Err(ProjectorError::DuplicateChannel { name: channel.name });
    }
    channels.push(channel);
    Ok(())
}

/// One observed or imagined panorama: Euclidean depth in metres, mpcat40 semantics and attribute channels.
#[derive(Debug, Clone, PartialEq)]
pub struct PanoFrame {
    size: PanoSize,
    pose: PanoPose,
    depth_m: Vec<f32>,
    semantic: Vec<u8>,
    channels: Vec<Channel>,
}

impl PanoFrame {
    /// A frame; `depth_m` and `semantic` are row-major H·W buffers. Depth that is not finite, ≤ 0 or ≥ 10 m
    /// is "no return" and is never unprojected.
    pub fn new(size: PanoSize, pose: PanoPose, depth_m: Vec<f32>, semantic: Vec<u8>) -> Result<Self> {
        for (what, found) in [("depth", depth_m.len()), ("semantic", semantic.len())] {
            if found != size.pixels() {
                return Err(ProjectorError::LengthMismatch { what: what.to_owned(), expected: size.pixels(), found });
            }
        }
        Ok(Self { size, pose, depth_m, semantic, channels: Vec::new() })
    }

    /// Adds an attribute channel with `components` values per pixel.
    pub fn with_channel(mut self, channel: Channel) -> Result<Self> {
        push_checked_channel(&mut self.channels, channel, self.size.pixels())?;
        Ok(self)
    }

    /// Panorama size.
    pub fn size(&self) -> PanoSize {
        self.size
    }

    /// Pose.
    pub fn pose(&self) -> &PanoPose {
        &self.pose
    }

    /// Depth (m), row-major.
    pub fn depth_m(&self) -> &[f32] {
        &self.depth_m
    }

    /// Semantic class ids, row-major.
    pub fn semantic(&self) -> &[u8] {
        &self.semantic
    }

    /// Attribute channels.
    pub fn channels(&self) -> &[Channel] {
        &self.channels
    }

    /// Unprojects every valid pixel to a world-frame point, carrying its class and channels.
    ///
    /// A pixel becomes a point iff its depth is a valid return and its class is not void (0): Pathdreamer
    /// drops void points from its semantic memory, and here one point set serves every channel.
    pub fn unproject(&self, threads: Threads) -> PointCloud {
        let (w, h) = (self.size.width(), self.size.height());
        // Per-column world-frame horizontal direction (cos, sin of φ(u) − ψ) and per-row (sin ε, cos ε):
        // p_world = t + r·(sin ε·cos(φ−ψ), sin ε·sin(φ−ψ), cos ε) = t + R_z(−ψ)·p_pano.
        let (cos_psi, sin_psi) = self.pose.heading_cos_sin();
        let columns: Vec<[f64; 2]> = (0..w)
            .map(|u| {
                let phi = self.size.column_phi(u);
                let (c, s) = (phi.cos(), phi.sin());
                [cos_psi * c + sin_psi * s, -sin_psi * c + cos_psi * s]
            })
            .collect();
        let t = self.pose.position;
        let row_points = |v: usize, out: &mut Vec<(Point3<f64>, u32)>| {
            let eps = self.size.row_polar(v);
            let (sin_eps, cos_eps) = (eps.sin(), eps.cos());
            let base = v * w;
            for (u, col) in columns.iter().enumerate() {
                let i = base + u;
                let r = f64::from(self.depth_m[i]);
                if !is_valid_range(r) || self.semantic[i] == 0 {
                    continue;
                }
                let horizontal = r * sin_eps;
                out.push((
                    Point3::new(t.x + horizontal * col[0], t.y + horizontal * col[1], t.z + r * cos_eps),
                    i as u32,
                ));
            }
        };
        let points: Vec<(Point3<f64>, u32)> = match threads {
            Threads::Single => {
                let mut out = Vec::with_capacity(self.size.pixels());
                (0..h).for_each(|v| row_points(v, &mut out));
                out
            }
            Threads::Rayon => {
                let rows: Vec<Vec<(Point3<f64>, u32)>> = (0..h)
                    .into_par_iter()
                    .map(|v| {
                        let mut out = Vec::with_capacity(w);
                        row_points(v, &mut out);
                        out
                    })
                    .collect();
                rows.concat()
            }
        };
        let semantic = points.iter().map(|(_, i)| self.semantic[*i as usize]).collect();
        let channels = self
            .channels
            .iter()
            .map(|c| {
                let mut data = c.data.empty_like(points.len() * c.components);
                for (_, i) in &points {
                    data.push_from(&c.data, *i as usize, c.components);
                }
                Channel::new(c.name.clone(), c.components, data)
            })
            .collect();
        PointCloud { points_in_world: points.into_iter().map(|(p, _)| p).collect(), semantic, channels }
    }
}

/// World-frame points with a semantic class and attribute channels per point.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PointCloud {
    points_in_world: Vec<Point3<f64>>,
    semantic: Vec<u8>,
    channels: Vec<Channel>,
}

impl PointCloud {
    /// A cloud from explicit points; errors on length mismatch or a non-finite point.
    pub fn from_points(points_in_world: Vec<Point3<f64>>, semantic: Vec<u8>) -> Result<Self> {
        if semantic.len() != points_in_world.len() {
            return Err(ProjectorError::LengthMismatch {
                what: "semantic (one class per point)".to_owned(),
                expected: points_in_world.len(),
                found: semantic.len(),
            });
        }
        if let Some(index) = points_in_world.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(ProjectorError::NonFinitePoint { index });
        }
        Ok(Self { points_in_world, semantic, channels: Vec::new() })
    }

    /// Adds an attribute channel with `components` values per point.
    pub fn with_channel(mut self, channel: Channel) -> Result<Self> {
        push_checked_channel(&mut self.channels, channel, self.points_in_world.len())?;
        Ok(self)
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points_in_world.len()
    }

    /// True if there are no points.
    pub fn is_empty(&self) -> bool {
        self.points_in_world.is_empty()
    }

    /// Points in the world frame.
    pub fn points_in_world(&self) -> &[Point3<f64>] {
        &self.points_in_world
    }

    /// Class per point.
    pub fn semantic(&self) -> &[u8] {
        &self.semantic
    }

    /// Attribute channels.
    pub fn channels(&self) -> &[Channel] {
        &self.channels
    }

    /// `name:type×components,…` of the channels, in order.
    pub(crate) fn layout(&self) -> String {
        self.channels.iter().map(Channel::layout).collect::<Vec<_>>().join(",")
    }
}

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

    /// Appends elements `indices` (each `components` values wide) of `src` (same variant) to `self`.
    pub(crate) fn extend_gather(&mut self, src: &Self, indices: &[u32], components: usize) {
        fn pick<T: Copy>(dst: &mut Vec<T>, src: &[T], indices: &[u32], components: usize) {
            // Fixed-size copies for the common widths: a runtime-length copy is a memcpy call per element.
            match components {
                1 => dst.extend(indices.iter().map(|&i| src[i as usize])),
                3 => {
                    for &i in indices {
                        let s = 3 * i as usize;
                        dst.extend_from_slice(&[src[s], src[s + 1], src[s + 2]]);
                    }
                }
                _ => {
                    for &i in indices {
                        let start = i as usize * components;
                        dst.extend_from_slice(&src[start..start + components]);
                    }
                }
            }
        }
        match (self, src) {
            (Self::U8(d), Self::U8(s)) => pick(d, s, indices, components),
            (Self::U16(d), Self::U16(s)) => pick(d, s, indices, components),
            (Self::U32(d), Self::U32(s)) => pick(d, s, indices, components),
            (Self::F32(d), Self::F32(s)) => pick(d, s, indices, components),
            // Layouts are checked before any gather, so variants always agree here.
            _ => {}
        }
    }

    /// Empties the buffer, keeping its allocation.
    pub(crate) fn clear(&mut self) {
        match self {
            Self::U8(v) => v.clear(),
            Self::U16(v) => v.clear(),
            Self::U32(v) => v.clear(),
            Self::F32(v) => v.clear(),
        }
    }

    /// Sets `self` to `winners.len() · components` values: element i is element `local` of `sources[slot]` for
    /// `winners[i] = (slot, local)`, or zeros for `slot = u32::MAX`. Keeps the allocation.
    pub(crate) fn fill_winners(&mut self, sources: &[&Self], winners: &[(u32, u32)], components: usize) {
        fn fill<T: Copy + Default>(dst: &mut Vec<T>, srcs: &[&[T]], winners: &[(u32, u32)], components: usize) {
            dst.clear();
            dst.resize(winners.len() * components, T::default());
            for (i, &(slot, local)) in winners.iter().enumerate() {
                if let Some(src) = srcs.get(slot as usize) {
                    let (d, s) = (i * components, local as usize * components);
                    // Fixed-size copies for the common widths (see `extend_gather`).
                    match components {
                        1 => dst[d] = src[s],
                        3 => {
                            let [a, b, c] = [src[s], src[s + 1], src[s + 2]];
                            dst[d..d + 3].copy_from_slice(&[a, b, c]);
                        }
                        _ => dst[d..d + components].copy_from_slice(&src[s..s + components]),
                    }
                }
            }
        }
        macro_rules! typed {
            ($variant:ident, $dst:expr) => {{
                let srcs: Vec<&[_]> = sources
                    .iter()
                    .map(|s| match s {
                        Self::$variant(v) => v.as_slice(),
                        // Layouts are checked before any gather, so variants always agree here.
                        _ => &[],
                    })
                    .collect();
                fill($dst, &srcs, winners, components)
            }};
        }
        match self {
            Self::U8(d) => typed!(U8, d),
            Self::U16(d) => typed!(U16, d),
            Self::U32(d) => typed!(U32, d),
            Self::F32(d) => typed!(F32, d),
        }
    }

    /// `len` zeros of the same type.
    pub(crate) fn zeros_like(&self, len: usize) -> Self {
        match self {
            Self::U8(_) => Self::U8(vec![0; len]),
            Self::U16(_) => Self::U16(vec![0; len]),
            Self::U32(_) => Self::U32(vec![0; len]),
            Self::F32(_) => Self::F32(vec![0.0; len]),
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

    /// `name:type×components,…` of the channels, in order (the layout its points will carry).
    pub(crate) fn layout(&self) -> String {
        self.channels.iter().map(Channel::layout).collect::<Vec<_>>().join(",")
    }

    /// Unprojects every valid pixel to a world-frame point, carrying its class and channels.
    ///
    /// A pixel becomes a point iff its depth is a valid return and its class is not void (0): Pathdreamer
    /// drops void points from its semantic memory, and here one point set serves every channel.
    pub fn unproject(&self, threads: Threads) -> PointCloud {
        let mut cloud = PointCloud::default();
        self.unproject_into(threads, &mut cloud);
        cloud
    }

    /// [`Self::unproject`] into an existing cloud, reusing its buffers (fresh pages cost about as much as the
    /// projection itself).
    pub fn unproject_into(&self, threads: Threads, cloud: &mut PointCloud) {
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
        // One row's valid points and their source pixel indices (for the class and channel gather).
        let row_points = |v: usize, points: &mut Vec<Point3<f64>>, pixels: &mut Vec<u32>| {
            let eps = self.size.row_polar(v);
            let (sin_eps, cos_eps) = (eps.sin(), eps.cos());
            let base = v * w;
            let depth = &self.depth_m[base..base + w];
            let semantic = &self.semantic[base..base + w];
            for (u, ((col, &d), &class)) in columns.iter().zip(depth).zip(semantic).enumerate() {
                let r = f64::from(d);
                if !is_valid_range(r) || class == 0 {
                    continue;
                }
                let horizontal = r * sin_eps;
                points.push(Point3::new(t.x + horizontal * col[0], t.y + horizontal * col[1], t.z + r * cos_eps));
                pixels.push((base + u) as u32);
            }
        };
        cloud.points_in_world.clear();
        cloud.semantic.clear();
        if cloud.layout() == self.layout() {
            cloud.channels.iter_mut().for_each(|c| c.data.clear());
        } else {
            cloud.channels = self
                .channels
                .iter()
                .map(|c| Channel::new(c.name.clone(), c.components, c.data.zeros_like(0)))
                .collect();
        }
        let append = |cloud: &mut PointCloud, pixels: &[u32]| {
            cloud.semantic.extend(pixels.iter().map(|&i| self.semantic[i as usize]));
            for (dst, src) in cloud.channels.iter_mut().zip(&self.channels) {
                dst.data.extend_gather(&src.data, pixels, src.components);
            }
        };
        match threads {
            Threads::Single => {
                let mut pixels = Vec::with_capacity(w);
                for v in 0..h {
                    pixels.clear();
                    row_points(v, &mut cloud.points_in_world, &mut pixels);
                    append(cloud, &pixels);
                }
            }
            Threads::Rayon => {
                let rows: Vec<(Vec<Point3<f64>>, Vec<u32>)> = (0..h)
                    .into_par_iter()
                    .map(|v| {
                        let (mut points, mut pixels) = (Vec::with_capacity(w), Vec::with_capacity(w));
                        row_points(v, &mut points, &mut pixels);
                        (points, pixels)
                    })
                    .collect();
                for (points, pixels) in rows {
                    cloud.points_in_world.extend_from_slice(&points);
                    append(cloud, &pixels);
                }
            }
        }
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

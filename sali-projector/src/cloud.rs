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

    /// Appends elements `start..start + len` (each `components` values wide) of `src` (same variant) to `self`.
    pub(crate) fn extend_range(&mut self, src: &Self, start: usize, len: usize, components: usize) {
        let range = start * components..(start + len) * components;
        match (self, src) {
            (Self::U8(d), Self::U8(s)) => d.extend_from_slice(&s[range]),
            (Self::U16(d), Self::U16(s)) => d.extend_from_slice(&s[range]),
            (Self::U32(d), Self::U32(s)) => d.extend_from_slice(&s[range]),
            (Self::F32(d), Self::F32(s)) => d.extend_from_slice(&s[range]),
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
        self.unproject_with(threads, cloud, pulp::Arch::new());
    }

    /// [`Self::unproject_into`] on a given instruction set (tests force pulp's scalar fallback).
    pub(crate) fn unproject_with(&self, threads: Threads, cloud: &mut PointCloud, arch: pulp::Arch) {
        let h = self.size.height();
        let mut columns = Vec::new();
        self.column_directions(&mut ColumnTable::default(), &mut columns);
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
        match threads {
            Threads::Single => arch.dispatch(UnprojectRows { frame: self, columns: &columns, cloud }),
            Threads::Rayon => {
                let rows: Vec<RowPoints> = (0..h)
                    .into_par_iter()
                    .map(|v| {
                        let mut row = RowPoints::default();
                        arch.dispatch(UnprojectRow { frame: self, columns: &columns, v, row: &mut row });
                        row
                    })
                    .collect();
                for (v, row) in rows.iter().enumerate() {
                    cloud.points_in_world.extend_from_slice(&row.points);
                    self.append_attributes(cloud, v, row);
                }
            }
        }
    }

    /// Sets `columns` to each column's world-frame horizontal direction (cos, sin of φ(u) − ψ), the per-column
    /// factor of [`PixelRow::point_in_world`]; `table` caches the heading-free (cos φ, sin φ).
    pub(crate) fn column_directions(&self, table: &mut ColumnTable, columns: &mut Vec<[f64; 2]>) {
        let (cos_psi, sin_psi) = self.pose.heading_cos_sin();
        columns.clear();
        columns.extend(
            table.cos_sin_phi(self.size).iter().map(|&[c, s]| [cos_psi * c + sin_psi * s, -sin_psi * c + cos_psi * s]),
        );
    }

    /// The per-row factors of row `v`'s unprojection.
    #[inline(always)]
    pub(crate) fn pixel_row(&self, v: usize) -> PixelRow {
        let eps = self.size.row_polar(v);
        PixelRow { position: self.pose.position, sin_eps: eps.sin(), cos_eps: eps.cos() }
    }

    /// Appends row `v`'s classes and channels for the points of `row` (a plain copy when every pixel is valid).
    fn append_attributes(&self, cloud: &mut PointCloud, v: usize, row: &RowPoints) {
        let w = self.size.width();
        if row.all_valid {
            cloud.semantic.extend_from_slice(&self.semantic[v * w..(v + 1) * w]);
            for (dst, src) in cloud.channels.iter_mut().zip(&self.channels) {
                dst.data.extend_range(&src.data, v * w, w, src.components);
            }
        } else {
            cloud.semantic.extend(row.pixels.iter().map(|&i| self.semantic[i as usize]));
            for (dst, src) in cloud.channels.iter_mut().zip(&self.channels) {
                dst.data.extend_gather(&src.data, &row.pixels, src.components);
            }
        }
    }
}

/// One row's unprojection: every pixel's point (computed branch-free, so it vectorises), then the valid ones.
#[derive(Debug, Default)]
struct RowPoints {
    /// Every pixel's point, valid or not (scratch).
    all: Vec<Point3<f64>>,
    /// Whether each pixel is a valid, non-void return (scratch).
    valid: Vec<bool>,
    /// The row's valid points, in column order.
    points: Vec<Point3<f64>>,
    /// Their pixel indices; left empty when every pixel of the row is valid.
    pixels: Vec<u32>,
    all_valid: bool,
}

/// (cos φ(u), sin φ(u)) of every column of the last panorama width asked for: the trigonometry of
/// [`PanoFrame::column_directions`], which only the heading's rotation changes from frame to frame.
#[derive(Debug, Clone, Default)]
pub(crate) struct ColumnTable {
    size: Option<PanoSize>,
    cos_sin_phi: Vec<[f64; 2]>,
}

impl ColumnTable {
    fn cos_sin_phi(&mut self, size: PanoSize) -> &[[f64; 2]] {
        if self.size != Some(size) {
            self.cos_sin_phi.clear();
            self.cos_sin_phi.extend((0..size.width()).map(|u| {
                let phi = size.column_phi(u);
                [phi.cos(), phi.sin()]
            }));
            self.size = Some(size);
        }
        &self.cos_sin_phi
    }
}

/// The per-row factors of a frame's unprojection: p_world = t + r·(sin ε·cos(φ−ψ), sin ε·sin(φ−ψ), cos ε)
/// = t + R_z(−ψ)·p_pano. Unprojection and the splat's on-the-fly path both use it, so their points agree bit
/// for bit.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PixelRow {
    position: Point3<f64>,
    sin_eps: f64,
    cos_eps: f64,
}

impl PixelRow {
    /// The world point of the pixel in column direction `column` at `depth_m`.
    #[inline(always)]
    pub(crate) fn point_in_world(&self, column: [f64; 2], depth_m: f32) -> Point3<f64> {
        let (t, r) = (self.position, f64::from(depth_m));
        let horizontal = r * self.sin_eps;
        Point3::new(t.x + horizontal * column[0], t.y + horizontal * column[1], t.z + r * self.cos_eps)
    }
}

/// Whether a pixel becomes a point: a valid return of a non-void class.
#[inline(always)]
pub(crate) fn is_point(depth_m: f32, class: u8) -> bool {
    is_valid_range(f64::from(depth_m)) & (class != 0)
}

/// Unprojects row `v` into `row` (clearing its `points` and `pixels` first).
#[inline(always)]
fn unproject_row(frame: &PanoFrame, columns: &[[f64; 2]], v: usize, row: &mut RowPoints) {
    let w = frame.size.width();
    let pixel_row = frame.pixel_row(v);
    let base = v * w;
    let (depth, semantic, columns) = (&frame.depth_m[base..base + w], &frame.semantic[base..base + w], &columns[..w]);
    row.all.resize(w, Point3::origin());
    row.valid.resize(w, false);
    let (all, valid) = (&mut row.all[..w], &mut row.valid[..w]);
    for u in 0..w {
        all[u] = pixel_row.point_in_world(columns[u], depth[u]);
        valid[u] = is_point(depth[u], semantic[u]);
    }
    row.points.clear();
    row.pixels.clear();
    row.all_valid = valid.iter().all(|&ok| ok);
    if row.all_valid {
        row.points.extend_from_slice(all);
    } else {
        for (u, (p, &ok)) in all.iter().zip(valid.iter()).enumerate() {
            if ok {
                row.points.push(*p);
                row.pixels.push((base + u) as u32);
            }
        }
    }
}

// Dispatched kernels are `WithSimd` types (see `splat.rs`): pulp inlines `with_simd` into its target-feature
// function, so the row loop is compiled for AVX-512 / AVX2 where the CPU has them.

struct UnprojectRows<'a> {
    frame: &'a PanoFrame,
    columns: &'a [[f64; 2]],
    cloud: &'a mut PointCloud,
}

impl pulp::WithSimd for UnprojectRows<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let mut row = RowPoints::default();
        for v in 0..self.frame.size.height() {
            unproject_row(self.frame, self.columns, v, &mut row);
            self.cloud.points_in_world.extend_from_slice(&row.points);
            self.frame.append_attributes(self.cloud, v, &row);
        }
    }
}

struct UnprojectRow<'a> {
    frame: &'a PanoFrame,
    columns: &'a [[f64; 2]],
    v: usize,
    row: &'a mut RowPoints,
}

impl pulp::WithSimd for UnprojectRow<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        unproject_row(self.frame, self.columns, self.v, self.row)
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

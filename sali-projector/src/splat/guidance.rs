//! The guidance bundle: the projected panorama at a target pose that the imagination models take.

use super::*;

/// The projected panorama at a target pose: what the inpainting and SPADE models are conditioned on.
#[derive(Debug, Clone, PartialEq)]
pub struct Guidance {
    pub(super) size: PanoSize,
    pub(super) depth_m: Vec<f32>,
    pub(super) semantic: Vec<u8>,
    pub(super) valid: Vec<bool>,
    pub(super) imagined: Vec<bool>,
    pub(super) channels: Vec<Channel>,
}

impl Guidance {
    /// Panorama size.
    pub fn size(&self) -> PanoSize {
        self.size
    }

    /// Depth (m) of the nearest point per pixel, clipped to 10 m; 0 where no point landed.
    pub fn depth_m(&self) -> &[f32] {
        &self.depth_m
    }

    /// Class of the winning point (largest class among points within 0.1 m of the front); 0 where empty.
    pub fn semantic(&self) -> &[u8] {
        &self.semantic
    }

    /// True where a point won the pixel.
    pub fn valid(&self) -> &[bool] {
        &self.valid
    }

    /// True where the winning point came from an imagined frame.
    pub fn imagined(&self) -> &[bool] {
        &self.imagined
    }

    /// Attribute channels of the winning points (zeros where empty), in the clouds' channel order.
    pub fn channels(&self) -> &[Channel] {
        &self.channels
    }

    /// The channel called `name`.
    pub fn channel(&self, name: &str) -> Option<&Channel> {
        self.channels.iter().find(|c| c.name == name)
    }

    /// Interleaved RGB of the winning points, if the clouds carried an [`RGB`] `U8×3` channel.
    pub fn rgb(&self) -> Option<&[u8]> {
        match self.channel(RGB) {
            Some(Channel { components: 3, data: ChannelData::U8(data), .. }) => Some(data),
            _ => None,
        }
    }

    /// Depth normalised by 10 m with empty pixels at 1.0, as Pathdreamer's `proj_depth`.
    pub fn depth_normalised(&self) -> Vec<f32> {
        let scale = DEPTH_SCALE_M as f32;
        self.depth_m.iter().zip(&self.valid).map(|(&d, &ok)| if ok { d / scale } else { 1.0 }).collect()
    }

    /// The structure generator's input: `num_classes` one-hot semantic planes then the normalised depth plane,
    /// channel-first `[(num_classes + 1), H, W]`. Empty pixels are one-hot class 0 (void) with depth 1.0, as in
    /// Pathdreamer (`NUM_MP3D_CLASSES` = 42).
    pub fn structural_map(&self, num_classes: usize) -> Result<Vec<f32>> {
        let (w, n) = (self.size.width(), self.size.pixels());
        let mut map = vec![0.0f32; (num_classes + 1) * n];
        for (i, &class) in self.semantic.iter().enumerate() {
            if usize::from(class) >= num_classes {
                return Err(ProjectorError::ClassOutOfRange { class, u: i % w, v: i / w, num_classes });
            }
            map[usize::from(class) * n + i] = 1.0;
        }
        map[num_classes * n..].copy_from_slice(&self.depth_normalised());
        Ok(map)
    }
}

impl Guidance {
    /// An all-empty bundle (every pixel invalid).
    pub fn empty(size: PanoSize) -> Self {
        let n = size.pixels();
        Self {
            size,
            depth_m: vec![0.0; n],
            semantic: vec![0; n],
            valid: vec![false; n],
            imagined: vec![false; n],
            channels: Vec::new(),
        }
    }
}

//! The 36 discrete (DUET) views: their angles, pinhole cameras and rays, and the checks of view settings.

use super::*;

/// Number of discrete views.
pub const NUM_VIEWS: usize = 36;

/// Heading and elevation (radians) of discrete view `index` (`12·e + h`).
pub fn view_angles(index: usize) -> (f64, f64) {
    let heading = (index % 12) as f64 * 30f64.to_radians();
    let elevation = ((index / 12) as f64 - 1.0) * 30f64.to_radians();
    (heading, elevation)
}

/// The discrete view whose direction is nearest to (heading, elevation): nearest 30° heading step and nearest of
/// the three elevations.
pub fn nearest_view(heading: f64, elevation: f64) -> usize {
    let step = 30f64.to_radians();
    let h = ((heading.rem_euclid(std::f64::consts::TAU) / step).round() as usize) % 12;
    let e = ((elevation / step).round().clamp(-1.0, 1.0) + 1.0) as usize;
    12 * e + h
}

/// Unit direction of (heading, elevation) in the world frame.
pub fn direction_in_world(heading: f64, elevation: f64) -> [f64; 3] {
    [elevation.cos() * heading.sin(), elevation.cos() * heading.cos(), elevation.sin()]
}

/// A pinhole camera of a discrete view: orthonormal basis and focal length in pixels.
#[derive(Debug, Clone, Copy)]
pub struct ViewCamera {
    /// Viewing direction.
    pub forward: [f64; 3],
    /// Image x axis.
    pub right: [f64; 3],
    /// Image up axis (rows grow downwards).
    pub up: [f64; 3],
    /// Focal length, pixels.
    pub focal: f64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

impl ViewCamera {
    /// The camera looking at (heading, elevation) with `config`'s size and field of view.
    pub fn new(heading: f64, elevation: f64, config: &ViewConfig) -> Self {
        let h = config.height;
        Self {
            forward: direction_in_world(heading, elevation),
            right: [heading.cos(), -heading.sin(), 0.0],
            up: [-heading.sin() * elevation.sin(), -heading.cos() * elevation.sin(), elevation.cos()],
            focal: (h as f64 / 2.0) / (config.vfov_degrees.to_radians() / 2.0).tan(),
            width: config.width,
            height: h,
        }
    }

    /// Unit direction (world frame) of the ray through the centre of pixel (column `x`, row `y`).
    pub fn ray(&self, x: usize, y: usize) -> [f32; 3] {
        let b = (y as f64 + 0.5 - self.height as f64 / 2.0) / self.focal;
        let a = (x as f64 + 0.5 - self.width as f64 / 2.0) / self.focal;
        let d: [f64; 3] = std::array::from_fn(|k| self.forward[k] + a * self.right[k] - b * self.up[k]);
        let norm = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        to_f32_3(d.map(|c| c / norm))
    }

    /// The rays of every pixel, row-major.
    pub fn rays(&self) -> Vec<[f32; 3]> {
        (0..self.height).flat_map(|y| (0..self.width).map(move |x| self.ray(x, y))).collect()
    }

    /// Continuous pixel coordinates (column, row; pixel centres at `k + ½`) of a point given relative to the camera,
    /// and its depth along `forward`.
    pub fn project(&self, p: [f64; 3]) -> ([f64; 2], f64) {
        let dot = |v: [f64; 3]| p[0] * v[0] + p[1] * v[1] + p[2] * v[2];
        let z = dot(self.forward);
        let (a, b) = (dot(self.right) / z, -dot(self.up) / z);
        ([a * self.focal + self.width as f64 / 2.0, b * self.focal + self.height as f64 / 2.0], z)
    }
}

pub(super) fn check_camera(camera: [f64; 3]) -> Result<()> {
    if camera.iter().all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(EnvError::config(format!("camera position {camera:?} is not finite")))
    }
}

pub(crate) fn check_view_config(config: &ViewConfig) -> Result<()> {
    if config.width == 0 || config.height == 0 || config.width > 8192 || config.height > 8192 {
        return Err(EnvError::config(format!("view size {}x{} is not in 1..=8192", config.width, config.height)));
    }
    if !(config.vfov_degrees > 1.0 && config.vfov_degrees < 179.0) {
        return Err(EnvError::config(format!(
            "vertical field of view {} is not in (1, 179) degrees",
            config.vfov_degrees
        )));
    }
    Ok(())
}

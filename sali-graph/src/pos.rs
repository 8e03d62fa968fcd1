//! DUET's relative position features (`pos7`) of a node seen from the agent's current pose.
//!
//! Mirrors `calculate_vp_rel_pos_fts` / `get_pos_fts` of `map_nav_src/models/graph_utils.py`
//! (cshizhe/VLN-DUET 93e8b23): angles in f64, cast to f32, then sin/cos; no heading wrapping.

/// DUET's `MAX_DIST`: metres that normalise the Euclidean and graph distances.
pub const MAX_DIST: f64 = 30.0;
/// DUET's `MAX_STEP`: edges that normalise the path length.
pub const MAX_STEP: f64 = 10.0;

/// Number of position features per node.
pub const POS_DIM: usize = 7;

/// The stop token's row: angles 0, so the cosines are 1, and no distance.
pub const STOP_POS_FTS: [f32; POS_DIM] = [0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0];

/// Heading and elevation of `point_in_world` seen from `origin_in_world`, relative to the agent's
/// camera (`base_heading`, `base_elevation`), and their Euclidean distance.
///
/// Heading follows Matterport (from +y, turning towards +x), through DUET's `arcsin` form:
/// `asin(dx / xy)`, mirrored to `pi - asin(..)` when the target lies at smaller y.
pub fn relative_heading_elevation(
    origin_in_world: [f64; 3],
    point_in_world: [f64; 3],
    base_heading: f64,
    base_elevation: f64,
) -> (f64, f64, f64) {
    let dx = point_in_world[0] - origin_in_world[0];
    let dy = point_in_world[1] - origin_in_world[1];
    let dz = point_in_world[2] - origin_in_world[2];
    let xy_dist = (dx * dx + dy * dy).sqrt().max(1e-8);
    let xyz_dist = (dx * dx + dy * dy + dz * dz).sqrt().max(1e-8);
    let mut heading = (dx / xy_dist).asin();
    if point_in_world[1] < origin_in_world[1] {
        heading = std::f64::consts::PI - heading;
    }
    heading -= base_heading;
    let elevation = (dz / xyz_dist).asin() - base_elevation;
    (heading, elevation, xyz_dist)
}

/// Sine of an f32 angle rounded to f32 (numpy evaluates `np.sin` on the f32 array).
fn sin32(angle: f32) -> f32 {
    (angle as f64).sin() as f32
}

fn cos32(angle: f32) -> f32 {
    (angle as f64).cos() as f32
}

/// One `pos7` row: `[sin h, cos h, sin e, cos e, euclid/30, graph_dist/30, path_steps/10]`.
pub fn pos_fts_row(
    origin_in_world: [f64; 3],
    point_in_world: [f64; 3],
    base_heading: f64,
    base_elevation: f64,
    graph_distance: f64,
    path_steps: usize,
) -> [f32; POS_DIM] {
    let (heading, elevation, xyz_dist) =
        relative_heading_elevation(origin_in_world, point_in_world, base_heading, base_elevation);
    let (h, e) = (heading as f32, elevation as f32);
    [
        sin32(h),
        cos32(h),
        sin32(e),
        cos32(e),
        (xyz_dist / MAX_DIST) as f32,
        (graph_distance / MAX_DIST) as f32,
        (path_steps as f64 / MAX_STEP) as f32,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The arcsin form agrees with `atan2(dx, dy) - heading` on sin and cos in every quadrant.
    #[test]
    fn arcsin_form_matches_atan2() {
        for &(x, y) in &[(1.0, 2.0), (-1.0, 2.0), (1.0, -2.0), (-1.0, -2.0), (0.0, -1.0)] {
            let (h, _, _) = relative_heading_elevation([0.0; 3], [x, y, 0.0], 0.3, 0.0);
            let expect = f64::atan2(x, y) - 0.3;
            assert!((h.sin() - expect.sin()).abs() < 1e-12, "({x}, {y})");
            assert!((h.cos() - expect.cos()).abs() < 1e-12, "({x}, {y})");
        }
    }

    /// A node seen from itself gives DUET's `[sin(-h), cos(-h), sin(-e), cos(-e), 3.3e-10, 0, 0]`.
    #[test]
    fn self_row() {
        let row = pos_fts_row([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], 0.5, 0.1, 0.0, 0);
        assert!((row[0] - (-0.5f32).sin()).abs() < 1e-7);
        assert!((row[3] - (-0.1f32).cos()).abs() < 1e-7);
        assert!((row[4] - 1e-8 / 30.0).abs() < 1e-12);
        assert_eq!(&row[5..], &[0.0, 0.0]);
    }
}

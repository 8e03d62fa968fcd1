//! `projection_cases.json` (made by the numpy restatement `pd_projection.py`, itself checked against
//! Pathdreamer's TF code): integer target pixel exact, range to 1e-5 m, intermediate values to 1e-6.

use std::error::Error;
use std::path::PathBuf;

use nalgebra::Point3;
use sali_projector::{PanoFrame, PanoPose, PanoSize, PixelLocator, PointCloud, Threads, splat};
use serde_json::Value;

use crate::common;

const POINT_TOL: f64 = 1e-6;
const RANGE_TOL: f64 = 1e-5;

type TestResult = Result<(), Box<dyn Error>>;

fn cases_path() -> Option<PathBuf> {
    match std::env::var_os("SALI_PROJECTION_CASES") {
        // An explicit file must exist: a typo should fail, not skip.
        Some(path) => Some(PathBuf::from(path)),
        None => common::existing_or_skip(common::shared_dir().join("reference/projection/projection_cases.json")),
    }
}

fn num(case: &Value, key: &str) -> Result<f64, Box<dyn Error>> {
    case[key].as_f64().ok_or_else(|| format!("case field \"{key}\" missing or not a number").into())
}

fn point(case: &Value, key: &str) -> Result<Point3<f64>, Box<dyn Error>> {
    let v = case[key].as_array().ok_or_else(|| format!("case field \"{key}\" is not an array"))?;
    let c = |i: usize| v.get(i).and_then(Value::as_f64).ok_or_else(|| format!("\"{key}\"[{i}] is not a number"));
    Ok(Point3::new(c(0)?, c(1)?, c(2)?))
}

/// Largest deviation seen per quantity, printed at the end (`--nocapture`) for the README.
#[derive(Default)]
struct Worst {
    point_m: f64,
    pixel_cont: f64,
    angle_deg: f64,
    range_m: f64,
    bulk_point_m: f64,
    bulk_range_m: f64,
}

fn update(worst: &mut f64, what: &str, name: &str, got: f64, want: f64, tol: f64) {
    let diff = (got - want).abs();
    assert!(diff <= tol, "{name}: {what} = {got}, reference {want} (|Δ| = {diff:e} > {tol:e})");
    *worst = worst.max(diff);
}

#[test]
fn reference_cases() -> TestResult {
    let Some(path) = cases_path() else { return Ok(()) };
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let cases: Vec<Value> = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    assert!(!cases.is_empty(), "{} holds no cases", path.display());
    let mut worst = Worst::default();
    for case in &cases {
        let name = case["name"].as_str().unwrap_or("<unnamed>");
        let height = num(case, "H")? as usize;
        let size = PanoSize::new(height)?;
        assert_eq!(size.width() as f64, num(case, "W")?, "{name}: W ≠ 2H");
        let (u, v) = (num(case, "u")? as usize, num(case, "v")? as usize);
        let depth_norm = num(case, "depth_norm")?;
        let src = PanoPose::new(point(case, "src_pos")?, num(case, "src_heading_deg")?.to_radians())?;
        let tgt = PanoPose::new(point(case, "tgt_pos")?, num(case, "tgt_heading_deg")?.to_radians())?;

        // Source pixel → pano frame → world (f64 scalar path).
        update(
            &mut worst.angle_deg,
            "pixel heading",
            name,
            size.column_heading(u).to_degrees(),
            num(case, "src_pixel_heading_deg")?,
            POINT_TOL,
        );
        update(
            &mut worst.angle_deg,
            "pixel elevation",
            name,
            90.0 - size.row_polar(v).to_degrees(),
            num(case, "src_pixel_elev_deg")?,
            POINT_TOL,
        );
        let range_m = 10.0 * depth_norm;
        let p_pano = size.point_in_pano(u, v, range_m).ok_or_else(|| format!("{name}: depth judged invalid"))?;
        let p_world = src.world_from_pano() * p_pano;
        for i in 0..3 {
            update(&mut worst.point_m, "p_cam", name, p_pano[i], point(case, "p_cam")?[i], POINT_TOL);
            update(&mut worst.point_m, "p_world", name, p_world[i], point(case, "p_world")?[i], POINT_TOL);
        }

        // World → target pano: continuous pixel (atan2/acos), exact integer pixel (fast locator), range.
        let q = tgt.pano_from_world() * p_world;
        let cont = size.continuous_pixel(&q).ok_or_else(|| format!("{name}: point at the target camera"))?;
        update(&mut worst.pixel_cont, "u*", name, cont.u, num(case, "tgt_u_cont")?, POINT_TOL);
        update(&mut worst.pixel_cont, "v*", name, cont.v, num(case, "tgt_v_cont")?, POINT_TOL);
        update(&mut worst.range_m, "range", name, cont.range_m, num(case, "tgt_rad_m")?, RANGE_TOL);
        update(
            &mut worst.angle_deg,
            "ray heading",
            name,
            q.x.atan2(q.y).to_degrees(),
            num(case, "tgt_ray_heading_deg")?,
            POINT_TOL,
        );
        update(
            &mut worst.angle_deg,
            "ray elevation",
            name,
            90.0 - (q.z / cont.range_m).acos().to_degrees(),
            num(case, "tgt_ray_elev_deg")?,
            POINT_TOL,
        );
        let want_valid = case["tgt_valid"].as_bool().ok_or("tgt_valid is not a bool")?;
        let (want_u, want_v) = (num(case, "tgt_u")? as usize, num(case, "tgt_v")? as usize);
        let px = PixelLocator::new(size).locate(&q).ok_or_else(|| format!("{name}: not located"))?;
        if want_valid {
            assert_eq!((px.u, px.v), (want_u, want_v), "{name}: integer target pixel");
        }

        // The bulk path users run: a frame with one valid pixel (f32 depth), unproject, splat.
        let mut depth = vec![0.0f32; size.pixels()];
        let mut semantic = vec![0u8; size.pixels()];
        depth[v * size.width() + u] = range_m as f32;
        semantic[v * size.width() + u] = 5;
        let frame = PanoFrame::new(size, src, depth, semantic)?;
        for threads in [Threads::Single, Threads::Rayon] {
            let cloud: PointCloud = frame.unproject(threads);
            assert_eq!(cloud.len(), 1, "{name}: one valid pixel, one point");
            for i in 0..3 {
                update(
                    &mut worst.bulk_point_m,
                    "bulk p_world",
                    name,
                    cloud.points_in_world()[0][i],
                    point(case, "p_world")?[i],
                    POINT_TOL,
                );
            }
            let g = splat(&[&cloud], &[], &tgt, &PixelLocator::new(size), threads)?;
            let hits: Vec<usize> = (0..size.pixels()).filter(|&i| g.valid()[i]).collect();
            if !want_valid {
                assert!(hits.is_empty(), "{name}: reference says invalid, got {hits:?}");
                continue;
            }
            assert_eq!(hits, vec![want_v * size.width() + want_u], "{name}: bulk target pixel ({threads:?})");
            let i = hits[0];
            update(
                &mut worst.bulk_range_m,
                "bulk depth",
                name,
                f64::from(g.depth_m()[i]),
                num(case, "tgt_rad_m")?.min(10.0),
                RANGE_TOL,
            );
            update(
                &mut worst.bulk_range_m,
                "bulk depth_norm ×10",
                name,
                10.0 * f64::from(g.depth_normalised()[i]),
                10.0 * num(case, "tgt_depth_norm")?,
                RANGE_TOL,
            );
            assert_eq!(g.semantic()[i], 5, "{name}: class carried");
        }
    }
    // Snapshots of the measured maxima (the assertions above keep the reference's tolerances): a change that moves
    // a value further from Pathdreamer's, though still within tolerance, shows here. The scalar path is exact to
    // an f64 rounding; the bulk path carries depth as f32 (Pathdreamer's precision).
    let snapshots = [
        ("points", worst.point_m, 8.9e-16),
        ("u*/v*", worst.pixel_cont, 0.0),
        ("angles", worst.angle_deg, 0.0),
        ("range", worst.range_m, 0.0),
        ("bulk points", worst.bulk_point_m, 1.9e-7),
        ("bulk depth", worst.bulk_range_m, 3.1e-7),
    ];
    for (what, measured, snapshot) in snapshots {
        assert!(
            measured <= snapshot,
            "{what}: max |Δ| {measured:e} is above its snapshot {snapshot:e} (within tolerance)"
        );
    }
    eprintln!(
        "reference_cases: {} cases from {}; max |Δ|: points {:.2e} m, u*/v* {:.2e} px, angles {:.2e}°, \
         range {:.2e} m; bulk f32-depth path: points {:.2e} m, depth {:.2e} m",
        cases.len(),
        path.display(),
        worst.point_m,
        worst.pixel_cont,
        worst.angle_deg,
        worst.range_m,
        worst.bulk_point_m,
        worst.bulk_range_m
    );
    Ok(())
}
